"""The reversible-jump chain's hot loop in one GIL-free kernel (issue 17).

A chain of :class:`~bayestrack.inference.rjmcmc.RJMCMC` spends most proposals near
the mode on moves that are rejected after a part of their region is priced, and the
Python around each proposal (choosing the move, drawing it, the prior, the
Metropolis-Hastings test, the renderer's wrappers) held the GIL for about 40 % of a
chain's time, which capped the chains' speed-up on threads near 1.25x.
:func:`chain_steps` runs that loop in numba: it chooses each step's move, draws and
prices the moves it knows (:data:`WALK`, a Gaussian step of one person's position,
:data:`HEIGHT`, one of one person's height, :data:`SPLIT`, a split or merge by a
disc, :data:`BIRTH_DEATH`, a birth or death, and :data:`RELOCATE`, a jump of one
person to a point of the birth proposal: the last two drawn and priced with the birth
proposal's own grid kernels, :mod:`~bayestrack.inference.birth_kernels`, on the frame's
arrays), and the Metropolis-Hastings test and commit of every move whose proposal
Python drew (custom moves and proposals).  Python is entered once per such move and at
every recorded draw.

The acceptance test is :meth:`~bayestrack.inference.moves.Move.propose`'s, operation
for operation (the same prior kernel, the same early-rejection limit, the same
comparison), so the chain is the same Markov chain; its random numbers come from
blocks of uniforms and normals that the caller draws from the chain's generator
(:class:`RandomBlock`), so the kernels stay deterministic (STYLE item 6) and a seed
reproduces a chain whatever the threads.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from bayestrack.inference.birth_kernels import given_log_density, given_point, unexplained_cdf
from bayestrack.inference.moves.base import changed_state
from bayestrack.inference.moves.birth_death import BirthDeath
from bayestrack.inference.moves.height import (HeightWalk, height_components, height_log_density,
                                               height_slots, proposal_heights)
from bayestrack.inference.moves.relocate import Relocate
from bayestrack.inference.moves.random_walk import GaussianStep, RandomWalk
from bayestrack.inference.moves.split_merge import DiscSplit, SplitMerge
from bayestrack.models.priors import prior_height, scene_prior_energy
from bayestrack.models.shape import HEAD_SCALING, PersonShape, shape_rows
from bayestrack.render import kernels

__all__ = ["PYTHON", "WALK", "HEIGHT", "SPLIT", "BIRTH_DEATH", "RELOCATE", "RandomBlock",
           "chain_steps", "move_code", "shape_params", "fast_log_prior", "birth_draw",
           "relocate_draw", "death_log_ratio"]

#: move codes of :func:`chain_steps`: drawn by Python, a position step, a height step,
#: a split or merge by a disc, a birth or death, a relocation
PYTHON, WALK, HEIGHT, SPLIT, BIRTH_DEATH, RELOCATE = 0, 1, 2, 3, 4, 5

#: :func:`chain_steps`'s return codes besides a move's index: the step budget is spent,
#: the random block needs refilling
DONE, REFILL = -1, -2

# uniforms and normals a kernel step may need at most: a birth's are the move's choice,
# birth or death, the point's eight, the height's three and the acceptance; its two
# normals for the point and two for the height, and one per adult height drawn again
# outside the prior's range (1e-5 of them; a step that finds fewer than it needs, after
# the eight spares here, is drawn again from a new block, a bias below 1e-40)
_STEP_U, _STEP_Z = 14, 12


class RandomBlock:
    """Uniforms and normals for :func:`chain_steps`, drawn from a chain's generator a
    block at a time (a ``numpy.random.Generator`` argument costs numba ~11 us of
    unboxing per call, more than a rejected proposal's Python): ``cursor`` holds the
    next unused uniform and normal.  A refill discards what is left, independent
    draws nobody has looked at, so the chain stays exact; it happens at points the
    chain's own history fixes, so the stream is the same at every thread count.

    Parameters
    ----------
    rng : numpy.random.Generator
        The chain's generator.
    size : int, optional
        Draws of each kind per block.
    """

    def __init__(self, rng: np.random.Generator, size: int = 512):
        self.rng = rng
        self.uniforms = np.empty(size)
        self.normals = np.empty(size)
        self.cursor = np.zeros(2, dtype=np.int64)
        self.refill()

    def refill(self) -> None:
        """Draw a new block of each kind (discarding what is left)."""
        self.uniforms[:] = self.rng.random(len(self.uniforms))
        self.normals[:] = self.rng.standard_normal(len(self.normals))
        self.cursor[:] = 0


def move_code(move, heights: bool, births: bool = False) -> tuple[int, tuple[float, ...]]:
    """The code and settings :func:`chain_steps` draws ``move`` with: :data:`WALK`
    (step, metres) for a :class:`~bayestrack.inference.moves.RandomWalk` of a
    :class:`~bayestrack.inference.moves.GaussianStep`, :data:`HEIGHT` (step) for a
    :class:`~bayestrack.inference.moves.HeightWalk` in a chain with heights,
    :data:`SPLIT` (disc radius, split probability, heights' spread, log Jacobian) for a
    :class:`~bayestrack.inference.moves.SplitMerge` of a
    :class:`~bayestrack.inference.moves.DiscSplit` (the kernel's draws and ratios are
    theirs, see :func:`_split_merge`), :data:`BIRTH_DEATH` (birth probability, log odds
    of a death) for a :class:`~bayestrack.inference.moves.BirthDeath` and
    :data:`RELOCATE` for a :class:`~bayestrack.inference.moves.Relocate` where the
    frame's proposals have kernel forms (``births``, see :func:`birth_draw`,
    :func:`death_log_ratio`, :func:`relocate_draw`), :data:`PYTHON` for anything else,
    subclasses included (a subclass may change the draw).

    Parameters
    ----------
    move : bayestrack.inference.moves.Move
        The move.
    heights : bool
        Whether the chain's state holds heights.
    births : bool, optional
        Whether the frame's birth and height proposals have kernel forms.

    Returns
    -------
    tuple of (int, tuple of float)
        The code and the move's settings.
    """
    if type(move) is RandomWalk and type(move.step) is GaussianStep:
        return WALK, (float(move.step.sd),)
    if type(move) is HeightWalk and heights:
        return HEIGHT, (float(move.sd),)
    if type(move) is SplitMerge and type(move.kernel) is DiscSplit:
        return SPLIT, (float(move.kernel.radius), float(move.split_probability),
                       float(move.height_sd), float(move.kernel.log_jacobian))
    if type(move) is BirthDeath and births:
        p = move.birth_probability
        # the move's own log odds (numpy's log1p and log), for the same bits
        return BIRTH_DEATH, (float(p), float(np.log1p(-p) - np.log(p)))
    if type(move) is Relocate and births:
        return RELOCATE, ()
    return PYTHON, ()


def shape_params(shape: PersonShape) -> np.ndarray:
    """The body family's numbers :func:`shape_rows` takes, as one array.

    Parameters
    ----------
    shape : bayestrack.models.PersonShape
        The body family.

    Returns
    -------
    numpy.ndarray, shape (7,)
        Body radius, body height, head radius, height, girth scaling, girth for
        shorter people only (0 or 1) and the head's scaling.
    """
    return np.array([shape.body_radius, shape.body_height, shape.head_radius, shape.height,
                     shape.girth_scaling, float(shape.girth_shorter_only), HEAD_SCALING])


@njit(cache=True, nogil=True)
def fast_log_prior(after, n, per_count, params, height_params):
    """:class:`~bayestrack.inference.rjmcmc.FastLogPrior` of ``after[:n]`` (which calls
    this): its per-count term less the scene prior's energy, ``-inf`` past the count's
    support.

    Parameters
    ----------
    after : numpy.ndarray
        (>= n, 2) positions or (>= n, 3) states with heights.
    n : int
        The people of ``after`` priced.
    per_count : numpy.ndarray
        Log count prior less the positions' normaliser, per count.
    params, height_params : numpy.ndarray
        :func:`~bayestrack.models.priors.scene_prior_energy`'s parameters.

    Returns
    -------
    float
        The log prior.
    """
    if n >= per_count.shape[0] or not per_count[n] > -np.inf:
        return -np.inf
    return per_count[n] - scene_prior_energy(after[:n], params, height_params)


@njit(cache=True, nogil=True)
def _shapes_of(shapes, slots, new_h, sp, out):
    """Shape rows (k, 3) of ``slots`` after a change: of the heights ``new_h`` (from
    the body family ``sp``, :func:`shape_params`), or the slots' own (``new_h``
    empty), as :meth:`SceneRenderer.propose` takes them."""
    k = slots.shape[0]
    rows = out[:k]
    if new_h.shape[0] > 0:
        shape_rows(new_h, sp[0], sp[1], sp[2], sp[3], sp[4], sp[5] != 0.0, sp[6], rows)
    else:
        for j in range(k):
            for q in range(3):
                rows[j, q] = shapes[slots[j], q]
    return rows


@njit(cache=True, nogil=True)
def _metropolis(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, active,
                bboxes, obs, empty, weight, loss, kappa, depth, ids, pcost, row_sums,
                new_bboxes, regions, row_ranges, scratch_depth, scratch_ids, scratch_pcost,
                drawn_rows, slots, new_xy, new_active, new_h, log_ratio, sp, per_count,
                params, height_params, u, after, row_buf, state_f):
    """:meth:`Move.propose` after ``get_proposal``: the changed state's prior, the
    uniform ``u``'s early-rejection limit, the incremental price and, if accepted, the
    commit; ``state_f`` [cost, log prior] updated.  Returns whether it was accepted."""
    n = changed_state(positions, shapes, active, slots, new_xy, new_h, new_active, after)
    if n < 0:  # a non-finite position or height: rejected, never rendered
        return False
    lp = fast_log_prior(after, n, per_count, params, height_params)
    if not lp > -np.inf:
        return False
    log_u = math.log(u) if u > 0.0 else -np.inf
    limit = lp - state_f[1] + log_ratio - log_u
    new_shapes = _shapes_of(shapes, slots, new_h, sp, row_buf)
    delta = kernels.propose(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes,
                            active, bboxes, slots, new_xy, new_active, new_shapes, obs, empty,
                            weight, loss, kappa, depth, ids, pcost, row_sums, new_bboxes,
                            regions, row_ranges, scratch_depth, scratch_ids, scratch_pcost,
                            limit)
    if log_u < lp - state_f[1] + -delta + log_ratio:
        kernels.commit(dims, positions, shapes, active, bboxes, slots, new_xy, new_active,
                       new_shapes, new_bboxes, regions, row_ranges, loss, depth, ids, pcost,
                       row_sums, scratch_depth, scratch_ids, scratch_pcost, drawn_rows)
        state_f[0] += delta
        state_f[1] = lp
        return True
    return False


@njit(cache=True, nogil=True)
def _keep_best(positions, shapes, active, state_f, best, state_i):
    """After an acceptance: the state as the chain's best (``best`` rows, ``state_i[0]``
    their number, ``state_f[2]`` its log posterior) if it is above it; marks the state
    changed (``state_i[1]``)."""
    state_i[1] = 1
    current = state_f[1] - state_f[0] - state_f[3]
    if current > state_f[2]:
        state_f[2] = current
        n = 0
        for i in range(positions.shape[0]):
            if active[i]:
                best[n, 0] = positions[i, 0]
                best[n, 1] = positions[i, 1]
                if best.shape[1] == 3:
                    best[n, 2] = kernels.shape_height(shapes[i, 1], shapes[i, 2])
                n += 1
        state_i[0] = n


@njit(cache=True, inline="always")
def _close_pairs(positions, people, n, limit2, pick, slots):
    """The number of pairs of ``people[:n]`` closer than ``sqrt(limit2)`` on the
    ground, in the order ``(a, b)``, ``a < b``; the ``pick``-th of them (from 0; -1:
    none) into ``slots``."""
    count = 0
    for a in range(n):
        for b in range(a + 1, n):
            i, j = people[a], people[b]
            if (positions[i, 0] - positions[j, 0]) ** 2 \
                    + (positions[i, 1] - positions[j, 1]) ** 2 < limit2:
                if count == pick:
                    slots[0], slots[1] = i, j
                count += 1
    return count


@njit(cache=True, nogil=True)
def _split_merge(positions, shapes, active, settings, uniforms, u_at, z, heights, people, n,
                 slots, xy, on, h):
    """:meth:`SplitMerge.get_proposal` of a :class:`DiscSplit` (``settings``: radius,
    split probability, heights' spread, log Jacobian) on the ``n`` occupied slots
    ``people``, from the uniforms at ``u_at`` (four) and the normal ``z``: fills
    ``slots``, ``xy``, ``on``, ``h`` (2,) and returns ``(kind, log ratio)``, kind 0 a
    split and 1 a merge, the ratio ``-inf`` where impossible.  The same ratio terms
    as the move's (see its docstring)."""
    radius, p_split, h_sd, log_jac = settings[0], settings[1], settings[2], settings[3]
    log_q = -math.log(math.pi * radius * radius)
    log_odds = math.log1p(-p_split) - math.log(p_split)
    if uniforms[u_at] < p_split:
        free = -1
        for i in range(positions.shape[0]):
            if not active[i]:
                free = i
                break
        if n == 0 or free < 0:
            return 0, -np.inf
        k = people[min(int(uniforms[u_at + 1] * n), n - 1)]
        rho = radius * math.sqrt(uniforms[u_at + 2])
        theta = 2.0 * math.pi * uniforms[u_at + 3]
        ux = rho * math.cos(theta)
        uy = rho * math.sin(theta)
        slots[0], slots[1] = k, free
        xy[0, 0], xy[0, 1] = positions[k, 0] + ux, positions[k, 1] + uy
        xy[1, 0], xy[1, 1] = positions[k, 0] - ux, positions[k, 1] - uy
        on[0], on[1] = True, True
        # mergeable pairs of the state after the split: among the others, the others
        # with the new two, and the new two
        limit2 = (2.0 * radius) ** 2
        pairs = 0
        for a in range(n):
            i = people[a]
            if i == k:
                continue
            for b in range(a + 1, n):
                j = people[b]
                if j != k and (positions[i, 0] - positions[j, 0]) ** 2 \
                        + (positions[i, 1] - positions[j, 1]) ** 2 < limit2:
                    pairs += 1
            for c in range(2):
                if (positions[i, 0] - xy[c, 0]) ** 2 + (positions[i, 1] - xy[c, 1]) ** 2 \
                        < limit2:
                    pairs += 1
        if (xy[0, 0] - xy[1, 0]) ** 2 + (xy[0, 1] - xy[1, 1]) ** 2 < limit2:
            pairs += 1
        if heights:
            v = h_sd * z
            hk = kernels.shape_height(shapes[k, 1], shapes[k, 2])
            h[0], h[1] = hk + v, hk - v
            log_q += _height_log_q(v, h_sd)
        if pairs == 0:  # the pair itself is always mergeable; kept for safety
            return 0, -np.inf
        return 0, (log_odds + math.log((n + 1) * n / 2) - math.log(pairs) + log_jac
                   - log_q)
    if n < 2:
        return 1, -np.inf
    limit2 = (2.0 * radius) ** 2
    pairs = _close_pairs(positions, people, n, limit2, -1, slots)
    if pairs == 0:
        return 1, -np.inf
    _close_pairs(positions, people, n, limit2,
                 min(int(uniforms[u_at + 1] * pairs), pairs - 1), slots)
    i, j = slots[0], slots[1]
    for d in range(2):
        mid = 0.5 * (positions[i, d] + positions[j, d])
        xy[0, d] = mid
        xy[1, d] = mid
    on[0], on[1] = True, False
    if heights:
        hi = kernels.shape_height(shapes[i, 1], shapes[i, 2])
        hj = kernels.shape_height(shapes[j, 1], shapes[j, 2])
        h[0] = h[1] = 0.5 * (hi + hj)
        log_q += _height_log_q(0.5 * (hi - hj), h_sd)
    # the reverse split's ratio from n - 1 people, negated
    return 1, -(log_odds + math.log(n * (n - 1) / 2) - math.log(pairs) + log_jac - log_q)


@njit(cache=True)
def _height_log_q(v, sd):
    """:meth:`SplitMerge._height_log_q`: log N(v; 0, sd) and the log of the heights'
    Jacobian, 2."""
    return -0.5 * (v / sd) ** 2 - math.log(sd * math.sqrt(2.0 * math.pi)) - math.log(2.0)


@njit(cache=True, nogil=True)
def _given(positions, people, n, leaving_out, birth, others, cdf, unit):
    """The birth proposal given ``people[:n]`` but the slot ``leaving_out`` (-1: all):
    its grid pass into ``cdf`` (and ``unit``, the CDF over its total, where the
    unexplained part has weight); returns ``(total, weight)``, as
    :class:`~bayestrack.inference.rjmcmc.UnexplainedBirth`'s ``given`` computes them."""
    m = 0
    for a in range(n):
        i = people[a]
        if i != leaving_out:
            others[m, 0] = positions[i, 0]
            others[m, 1] = positions[i, 1]
            m += 1
    weight = birth[5]
    total = unexplained_cdf(birth[0], birth[1], birth[2], birth[3], others[:m], birth[4],
                            cdf) if weight > 0 else 0.0
    if not total > 0:
        return total, 0.0
    for c in range(cdf.shape[0]):
        unit[c] = cdf[c] / total
    return total, weight


@njit(cache=True, nogil=True)
def _log_q(xy, cdf, total, weight, birth):
    """:func:`~bayestrack.inference.birth_kernels.given_log_density` at ``xy`` on the
    pass :func:`_given` left."""
    return given_log_density(xy, cdf, total, weight, birth[6], birth[7], birth[8], birth[9],
                             birth[1], birth[2], birth[3], birth[10], birth[11], birth[12],
                             birth[13], birth[14], birth[15], birth[16], birth[17],
                             birth[18], birth[19], birth[20])


@njit(cache=True, nogil=True)
def _new_point(uniforms, u_at, normals, z_at, unit, cdf, weight, birth, out):
    """:meth:`~bayestrack.inference.rjmcmc.UnexplainedBirth` given the people of
    :func:`_given`'s pass: a point into ``out`` (2,) from eight uniforms at ``u_at``
    and two normals at ``z_at`` (:func:`~bayestrack.inference.birth_kernels.
    given_point`, as the Python proposal draws)."""
    point_cdf = unit if weight > 0 else cdf
    given_point(uniforms[u_at:u_at + 8], normals[z_at:z_at + 2], point_cdf, weight, birth[1],
                birth[2], birth[3], birth[8], birth[21], birth[22], birth[23], birth[14],
                birth[16], birth[17], birth[18], out)


@njit(cache=True, nogil=True)
def _height_at(height, xy):
    """The height proposal's components (1, k) at ``xy`` (1, 2), as
    :meth:`~bayestrack.inference.moves.HeightProposal.log_density` finds them
    (:func:`~bayestrack.inference.moves.height.height_components`): centres, spreads
    and weights."""
    k = height_slots(height)
    centre, sd, weight = np.empty((1, k)), np.empty((1, k)), np.empty((1, k))
    height_components(height, xy, centre, sd, weight)
    return centre, sd, weight


@njit(cache=True, nogil=True)
def _person_height_log_q(height, shapes, k, xy):
    """The height proposal's log density at ``xy`` (1, 2) of the height slot ``k``
    has (the reverse draw of a death or a relocation)."""
    h, out = np.empty(1), np.empty(1)
    h[0] = kernels.shape_height(shapes[k, 1], shapes[k, 2])
    centre, sd, weight = _height_at(height, xy)
    height_log_density(h, centre, sd, weight, height[6], height[7], out)
    return out[0]


@njit(cache=True, nogil=True)
def _new_height(height, xy, uniforms, u_at, normals, z_at, h):
    """A new person's height at ``xy`` (1, 2) into ``h`` (1,), as
    :meth:`~bayestrack.inference.moves.HeightProposal.draw` draws it, from three
    uniforms at ``u_at`` and normals from ``z_at`` on (two, and one per adult drawn
    again outside the prior's range, as ``HeightPrior.redraw_rejected`` draws them);
    returns ``(log density, normals used)``, ``(nan, -1)`` when the block ran out."""
    hu, hz, out = np.empty((3, 1)), np.empty((2, 1)), np.empty(1)
    centre, sd, weight = _height_at(height, xy)
    for q in range(3):
        hu[q, 0] = uniforms[u_at + q]
    hz[0, 0], hz[1, 0] = normals[z_at], normals[z_at + 1]
    used = 2
    proposal_heights(centre, sd, weight, hu, hz, height[7], h)
    while math.isnan(h[0]):  # an adult outside the range: the adult drawn again
        if z_at + used >= normals.shape[0]:
            return np.nan, -1
        h[0] = prior_height(1.0, 0.0, normals[z_at + used], height[7])
        used += 1
    height_log_density(h, centre, sd, weight, height[6], height[7], out)
    return out[0], used


@njit(cache=True, nogil=True)
def birth_draw(positions, active, people, n, log_odds, birth, height, uniforms, u_at, normals,
               z_at, others, cdf, unit, slot, xy, h):
    """:meth:`BirthDeath.birth_proposal` in the kernel: a free slot into ``slot`` (1,),
    the new person's point into ``xy`` (1, 2) (eleven uniforms from ``u_at``: the
    point's eight, the height's three) and, with heights (``height[0]`` not empty), its
    height into ``h`` (1,) (normals from ``z_at``); returns ``(log ratio, normals
    used)``: ``-inf`` when no slot is free, ``used`` -1 when the block ran out.  The
    same draws and operations as the move's, so the same bits.

    Parameters
    ----------
    positions, active : numpy.ndarray
        The renderer's slots.
    people : numpy.ndarray
        The occupied slots (their first ``n``).
    n : int
        Their number.
    log_odds : float
        log of the death's over the birth's probability.
    birth, height : tuple
        The proposals' kernel arguments (``height[0]`` empty: no heights).
    uniforms, normals : numpy.ndarray
        The random block.
    u_at, z_at : int
        The first uniform and normal to use.
    others, cdf, unit : numpy.ndarray
        Scratch: (>= n, 2), (cells,), (cells,).
    slot, xy, h : numpy.ndarray
        Receive the proposal.

    Returns
    -------
    tuple of (float, int)
        The log ratio and the normals used.
    """
    free = -1
    for i in range(active.shape[0]):
        if not active[i]:
            free = i
            break
    if free < 0:
        return -np.inf, 0
    slot[0] = free
    total, weight = _given(positions, people, n, -1, birth, others, cdf, unit)
    _new_point(uniforms, u_at, normals, z_at, unit, cdf, weight, birth, xy[0])
    log_q = _log_q(xy, cdf, total, weight, birth)[0]
    used = 2
    if height[0].size > 0:
        log_qh, used_h = _new_height(height, xy, uniforms, u_at + 8, normals, z_at + 2, h)
        if used_h < 0:
            return -np.inf, -1
        log_q += log_qh
        used += used_h
    return log_odds - log_q, used


@njit(cache=True, nogil=True)
def relocate_draw(positions, shapes, people, n, k, birth, height, uniforms, u_at, normals,
                  z_at, others, cdf, unit, xy, h):
    """:meth:`Relocate.get_proposal` in the kernel for the person in slot ``k``: the
    new point into ``xy`` (1, 2) and, with heights, the new height into ``h`` (1,), from
    the birth proposal given everyone else (draws as :func:`birth_draw`); returns
    ``(log ratio, normals used)``, ``used`` -1 when the block ran out.

    Parameters
    ----------
    positions, shapes : numpy.ndarray
        The renderer's slots.
    people : numpy.ndarray
        The occupied slots (their first ``n``).
    n : int
        Their number.
    k : int
        The slot that moves.
    birth, height : tuple
        The proposals' kernel arguments (``height[0]`` empty: no heights).
    uniforms, normals : numpy.ndarray
        The random block.
    u_at, z_at : int
        The first uniform and normal to use.
    others, cdf, unit : numpy.ndarray
        Scratch: (>= n, 2), (cells,), (cells,).
    xy, h : numpy.ndarray
        Receive the proposal.

    Returns
    -------
    tuple of (float, int)
        The log ratio and the normals used.
    """
    total, weight = _given(positions, people, n, k, birth, others, cdf, unit)
    pts = np.empty((2, 2))
    pts[0, 0], pts[0, 1] = positions[k, 0], positions[k, 1]
    _new_point(uniforms, u_at, normals, z_at, unit, cdf, weight, birth, pts[1])
    xy[0, 0], xy[0, 1] = pts[1, 0], pts[1, 1]
    log_q = _log_q(pts, cdf, total, weight, birth)
    used = 2
    if height[0].size > 0:
        log_qh, used_h = _new_height(height, xy, uniforms, u_at + 8, normals, z_at + 2, h)
        if used_h < 0:
            return -np.inf, -1
        used += used_h
        log_q[0] += _person_height_log_q(height, shapes, k, pts[:1])
        log_q[1] += log_qh
    return log_q[0] - log_q[1], used


@njit(cache=True, nogil=True)
def death_log_ratio(positions, shapes, active, people, n, k, log_odds, birth, height,
                    others, cdf, unit):
    """:meth:`BirthDeath.death_proposal`'s log ratio for the death of slot ``k`` among
    the ``n`` occupied slots ``people``: the reverse birth's density given everyone
    else (:func:`~bayestrack.inference.birth_kernels.unexplained_cdf` and
    :func:`~bayestrack.inference.birth_kernels.given_log_density`, the functions
    :class:`~bayestrack.inference.rjmcmc.UnexplainedBirth` prices with, on its
    :meth:`~bayestrack.inference.rjmcmc.UnexplainedBirth.kernel_args` ``birth``), with
    the height's (:func:`~bayestrack.inference.moves.height.height_log_density` on
    :meth:`~bayestrack.inference.moves.HeightProposal.kernel_args` ``height``) in a
    chain with heights (``height[0]`` not empty); ``-inf`` where the reverse birth
    could not have placed the person.  The same operations as the move's, so the same
    bits.

    Parameters
    ----------
    positions, shapes, active : numpy.ndarray
        The renderer's slots.
    people : numpy.ndarray
        The occupied slots (their first ``n``).
    n : int
        Their number.
    k : int
        The slot that dies.
    log_odds : float
        log of the death's over the birth's probability.
    birth, height : tuple
        The proposals' kernel arguments (``height[0]`` empty: no heights).
    others, cdf, unit : numpy.ndarray
        Scratch: (>= n, 2), (cells,), (cells,).

    Returns
    -------
    float
        The log proposal ratio.
    """
    total, weight = _given(positions, people, n, k, birth, others, cdf, unit)
    xy = positions[k:k + 1]
    log_q = _log_q(xy, cdf, total, weight, birth)[0]
    if height[0].size > 0:
        log_q += _person_height_log_q(height, shapes, k, xy)
    return -(log_odds - log_q) if log_q > -np.inf else -np.inf


@njit(cache=True, nogil=True)
def chain_steps(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, active,
                bboxes, obs, empty, weight, loss, kappa, depth, ids, pcost, row_sums,
                new_bboxes, regions, row_ranges, scratch_depth, scratch_ids, scratch_pcost,
                drawn_rows, p_slots, p_xy, p_active, p_h, p_log_ratio, cumulative, codes,
                settings, sp, per_count, params, height_params, birth, height, uniforms,
                normals, cursor, steps, tried, taken, state_f, state_i, best, after):
    """Up to ``steps`` steps of a chain on its renderer's arrays (see
    :class:`~bayestrack.render.pack.SceneRenderer`).

    A pending proposal that Python drew (``p_slots`` not empty: the slots, positions,
    activity, heights (empty: unchanged) and log proposal ratio of a
    :class:`~bayestrack.inference.moves.Proposal`) is tested and committed first, as
    the step it belongs to (its kind's counts are the caller's: ``state_i[2]`` says
    whether it was accepted).  Each further step draws its move from ``cumulative``;
    a move of code :data:`WALK`, :data:`HEIGHT`, :data:`SPLIT`, :data:`BIRTH_DEATH` or
    :data:`RELOCATE` (``codes``, with the rows of ``settings`` of :func:`move_code`; the
    last two on the frame's proposals ``birth`` and ``height``, see :func:`birth_draw`)
    is drawn, tested and counted here (``tried``, ``taken`` per move and sub-move:
    column 0 the move's first kind, 1 its second), any other ends the call with the
    move's index, for Python to draw it.  ``state_f`` holds the cost, log
    prior, best log posterior and empty cost, ``state_i`` the best state's size, a
    changed flag and the pending proposal's outcome; ``best`` the best state's rows.

    Returns ``(code, steps done)``: a move index for Python, :data:`DONE`, or
    :data:`REFILL` when the random block is short (a step is never begun without its
    draws)."""
    row_buf = np.empty((max(p_slots.shape[0], 1), 3))
    u_at, z_at = cursor[0], cursor[1]
    nu, nz = uniforms.shape[0], normals.shape[0]
    if p_slots.shape[0] > 0:
        if u_at >= nu:
            return REFILL, 0
        state_i[2] = 0
        if _metropolis(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes,
                       active, bboxes, obs, empty, weight, loss, kappa, depth, ids, pcost,
                       row_sums, new_bboxes, regions, row_ranges, scratch_depth, scratch_ids,
                       scratch_pcost, drawn_rows, p_slots, p_xy, p_active, p_h, p_log_ratio,
                       sp, per_count, params, height_params, uniforms[u_at], after, row_buf,
                       state_f):
            state_i[2] = 1
            _keep_best(positions, shapes, active, state_f, best, state_i)
        u_at += 1
        cursor[0] = u_at
        done = 1
    else:
        done = 0
    slot = np.zeros(1, dtype=np.int64)
    xy = np.empty((1, 2))
    on = np.ones(1, dtype=np.bool_)
    h = np.empty(1)
    no_h = np.empty(0)
    row1 = np.empty((1, 3))
    pair = np.zeros(2, dtype=np.int64)
    pair_xy = np.empty((2, 2))
    pair_on = np.ones(2, dtype=np.bool_)
    pair_h = np.empty(2)
    row2 = np.empty((2, 3))
    heights = after.shape[1] == 3
    m = positions.shape[0]
    people = np.empty(m, dtype=np.int64)
    off = np.zeros(1, dtype=np.bool_)
    others = np.empty((m, 2))
    cdf = np.empty(birth[0].size)
    unit = np.empty(birth[0].size)
    born_h = h if heights else no_h  # a new person's height (births, relocations)
    while done < steps:
        if u_at + _STEP_U > nu or z_at + _STEP_Z > nz:
            cursor[0], cursor[1] = u_at, z_at
            return REFILL, done
        step_u, step_z = u_at, z_at
        u = uniforms[u_at]
        u_at += 1
        move = 0  # bisect_right: the first cumulative weight above u
        while move < cumulative.shape[0] - 1 and cumulative[move] <= u:
            move += 1
        code = codes[move]
        if code == PYTHON:
            cursor[0], cursor[1] = u_at, z_at
            return move, done
        done += 1
        n = 0
        for i in range(m):
            if active[i]:
                people[n] = i
                n += 1
        # Each branch draws its proposal into (moved, moved_xy, moved_on, moved_h) and
        # its log proposal ratio; the test, the counts and the uniform it consumes are
        # the same for every move, below.
        sub = 0
        moved, moved_xy, moved_on, moved_h, moved_rows = slot, xy, on, no_h, row1
        if code == BIRTH_DEATH and uniforms[u_at] < settings[move, 0]:  # a birth
            tried[move, 0] += 1
            ratio, used = birth_draw(positions, active, people, n, settings[move, 1], birth,
                                     height, uniforms, u_at + 1, normals, z_at, others, cdf,
                                     unit, slot, xy, h)
            if used < 0:  # the block ran out of normals: the step again, from a new one
                tried[move, 0] -= 1
                cursor[0], cursor[1] = step_u, step_z
                return REFILL, done - 1
            u_at += 12
            z_at += used
            moved_h = born_h
        elif code == BIRTH_DEATH:
            u_at += 1  # the birth or death
            sub = 1
            tried[move, 1] += 1
            if n == 0:  # nobody to die: impossible, a rejection
                continue
            k = people[min(int(uniforms[u_at] * n), n - 1)]
            u_at += 1
            ratio = death_log_ratio(positions, shapes, active, people, n, k, settings[move, 1],
                                    birth, height, others, cdf, unit)
            slot[0] = k
            xy[0, 0] = positions[k, 0]
            xy[0, 1] = positions[k, 1]
            moved_on = off
        elif code == RELOCATE:
            tried[move, 0] += 1
            if n == 0:  # nobody to move: impossible, a rejection
                continue
            k = people[min(int(uniforms[u_at] * n), n - 1)]
            ratio, used = relocate_draw(positions, shapes, people, n, k, birth, height, uniforms,
                                        u_at + 1, normals, z_at, others, cdf, unit, xy, h)
            if used < 0:  # as a birth's
                tried[move, 0] -= 1
                cursor[0], cursor[1] = step_u, step_z
                return REFILL, done - 1
            u_at += 12
            z_at += used
            slot[0] = k
            moved_h = born_h
        elif code == SPLIT:
            sub, ratio = _split_merge(positions, shapes, active, settings[move], uniforms,
                                      u_at, normals[z_at], heights, people, n, pair, pair_xy,
                                      pair_on, pair_h)
            u_at += 4
            z_at += 1
            tried[move, sub] += 1
            moved, moved_xy, moved_on, moved_rows = pair, pair_xy, pair_on, row2
            moved_h = pair_h if heights else no_h
        else:  # a walk or a height step: symmetric
            tried[move, 0] += 1
            if n == 0:  # nobody to move: impossible, a rejection
                continue
            k = people[min(int(uniforms[u_at] * n), n - 1)]
            u_at += 1
            slot[0] = k
            ratio = 0.0
            if code == WALK:
                xy[0, 0] = positions[k, 0] + settings[move, 0] * normals[z_at]
                xy[0, 1] = positions[k, 1] + settings[move, 0] * normals[z_at + 1]
                z_at += 2
            else:
                xy[0, 0] = positions[k, 0]
                xy[0, 1] = positions[k, 1]
                h[0] = kernels.shape_height(shapes[k, 1], shapes[k, 2]) \
                    + settings[move, 0] * normals[z_at]
                z_at += 1
                moved_h = h
        if ratio > -np.inf:
            if _metropolis(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes,
                           active, bboxes, obs, empty, weight, loss, kappa, depth, ids, pcost,
                           row_sums, new_bboxes, regions, row_ranges, scratch_depth, scratch_ids,
                           scratch_pcost, drawn_rows, moved, moved_xy, moved_on, moved_h, ratio,
                           sp, per_count, params, height_params, uniforms[u_at], after,
                           moved_rows, state_f):
                taken[move, sub] += 1
                _keep_best(positions, shapes, active, state_f, best, state_i)
            u_at += 1
    cursor[0], cursor[1] = u_at, z_at
    return DONE, done
