"""The reversible-jump chain's hot loop in one GIL-free kernel (issue 17).

A chain of :class:`~bayestrack.inference.rjmcmc.RJMCMC` spends most proposals near
the mode on moves that are rejected after a part of their region is priced, and the
Python around each proposal (choosing the move, drawing it, the prior, the
Metropolis-Hastings test, the renderer's wrappers) held the GIL for about 40 % of a
chain's time, which capped the chains' speed-up on threads near 1.25x.
:func:`chain_steps` runs that loop in numba: it chooses each step's move, draws and
prices the moves it knows (:data:`WALK`, a Gaussian step of one person's position,
and :data:`HEIGHT`, one of one person's height: the random-walk moves, the most
frequent ones, whose proposal needs no Python), and the Metropolis-Hastings test and
commit of every move whose proposal Python drew (births, deaths, splits, merges,
relocations: their proposals depend on the frame's Python-side proposal objects).
Python is entered once per such move and at every recorded draw.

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

from bayestrack.inference.moves.base import _changed_state
from bayestrack.inference.moves.height import HeightWalk
from bayestrack.inference.moves.random_walk import GaussianStep, RandomWalk
from bayestrack.models.priors import scene_prior_energy
from bayestrack.models.shape import HEAD_SCALING, PersonShape, _shape_rows
from bayestrack.render import kernels

__all__ = ["PYTHON", "WALK", "HEIGHT", "RandomBlock", "chain_steps", "move_code",
           "shape_params"]

#: move codes of :func:`chain_steps`: drawn by Python, a position step, a height step
PYTHON, WALK, HEIGHT = 0, 1, 2

#: :func:`chain_steps`'s return codes besides a move's index: the step budget is spent,
#: the random block needs refilling
DONE, REFILL = -1, -2

# uniforms and normals a kernel step may need: the move's choice, the person's, the
# acceptance; two normals for a position step
_STEP_U, _STEP_Z = 3, 2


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
        self.uniforms[:] = self.rng.random(len(self.uniforms))
        self.normals[:] = self.rng.standard_normal(len(self.normals))
        self.cursor[:] = 0


def move_code(move, heights: bool) -> tuple[int, float]:
    """The code and step (metres) :func:`chain_steps` draws ``move`` with: :data:`WALK`
    for a :class:`~bayestrack.inference.moves.RandomWalk` of a
    :class:`~bayestrack.inference.moves.GaussianStep`, :data:`HEIGHT` for a
    :class:`~bayestrack.inference.moves.HeightWalk` in a chain with heights (the
    kernel's draws are theirs: one uniformly chosen person, an isotropic Gaussian
    step), :data:`PYTHON` for anything else, subclasses included (a subclass may
    change the draw)."""
    if type(move) is RandomWalk and type(move.step) is GaussianStep:
        return WALK, float(move.step.sd)
    if type(move) is HeightWalk and heights:
        return HEIGHT, float(move.sd)
    return PYTHON, 0.0


def shape_params(shape: PersonShape) -> np.ndarray:
    """The body family's numbers :func:`_shape_rows` takes, as one array."""
    return np.array([shape.body_radius, shape.body_height, shape.head_radius, shape.height,
                     shape.girth_scaling, float(shape.girth_shorter_only), HEAD_SCALING])


@njit(cache=True, nogil=True)
def _log_prior(after, n, per_count, params, height_params):
    """:class:`~bayestrack.inference.rjmcmc.FastLogPrior` of ``after[:n]``."""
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
        _shape_rows(new_h, sp[0], sp[1], sp[2], sp[3], sp[4], sp[5] != 0.0, sp[6], rows)
    else:
        for j in range(k):
            for q in range(3):
                rows[j, q] = shapes[slots[j], q]
    return rows


@njit(cache=True, nogil=True)
def _metropolis(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, active,
                bboxes, obs, empty, weight, loss, kappa, depth, ids, pcost, new_bboxes,
                regions, row_ranges, scratch_depth, scratch_ids, scratch_pcost, drawn_rows,
                slots, new_xy, new_active, new_h, log_ratio, sp, per_count, params,
                height_params, u, after, row_buf, state_f):
    """:meth:`Move.propose` after ``get_proposal``: the changed state's prior, the
    uniform ``u``'s early-rejection limit, the incremental price and, if accepted, the
    commit; ``state_f`` [cost, log prior] updated.  Returns whether it was accepted."""
    n = _changed_state(positions, shapes, active, slots, new_xy, new_h, new_active, after)
    if n < 0:  # a non-finite position or height: rejected, never rendered
        return False
    lp = _log_prior(after, n, per_count, params, height_params)
    if not lp > -np.inf:
        return False
    log_u = math.log(u) if u > 0.0 else -np.inf
    limit = lp - state_f[1] + log_ratio - log_u
    new_shapes = _shapes_of(shapes, slots, new_h, sp, row_buf)
    delta = kernels.propose(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes,
                            active, bboxes, slots, new_xy, new_active, new_shapes, obs, empty,
                            weight, loss, kappa, depth, ids, pcost, new_bboxes, regions,
                            row_ranges, scratch_depth, scratch_ids, scratch_pcost, limit)
    if log_u < lp - state_f[1] + -delta + log_ratio:
        kernels.commit(dims, positions, shapes, active, bboxes, slots, new_xy, new_active,
                       new_shapes, new_bboxes, regions, row_ranges, loss, depth, ids, pcost,
                       scratch_depth, scratch_ids, scratch_pcost, drawn_rows)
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


@njit(cache=True, nogil=True)
def chain_steps(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, active,
                bboxes, obs, empty, weight, loss, kappa, depth, ids, pcost, new_bboxes,
                regions, row_ranges, scratch_depth, scratch_ids, scratch_pcost, drawn_rows,
                p_slots, p_xy, p_active, p_h, p_log_ratio, cumulative, codes, sds, sp,
                per_count, params, height_params, uniforms, normals, cursor, steps, tried,
                taken, state_f, state_i, best, after):
    """Up to ``steps`` steps of a chain on its renderer's arrays (see
    :class:`~bayestrack.render.pack.SceneRenderer`).

    A pending proposal that Python drew (``p_slots`` not empty: the slots, positions,
    activity, heights (empty: unchanged) and log proposal ratio of a
    :class:`~bayestrack.inference.moves.Proposal`) is tested and committed first, as
    the step it belongs to (its kind's counts are the caller's: ``state_i[2]`` says
    whether it was accepted).  Each further step draws its move from ``cumulative``;
    a move of code :data:`WALK` or :data:`HEIGHT` (``codes``, step ``sds``) is drawn,
    tested and counted here (``tried``, ``taken`` per move), any other ends the call
    with the move's index, for Python to draw it.  ``state_f`` holds the cost, log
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
                       new_bboxes, regions, row_ranges, scratch_depth, scratch_ids,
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
    m = positions.shape[0]
    people = np.empty(m, dtype=np.int64)
    while done < steps:
        if u_at + _STEP_U > nu or z_at + _STEP_Z > nz:
            cursor[0], cursor[1] = u_at, z_at
            return REFILL, done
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
        tried[move] += 1
        n = 0
        for i in range(m):
            if active[i]:
                people[n] = i
                n += 1
        if n == 0:  # nobody to move: impossible, a rejection
            continue
        k = people[min(int(uniforms[u_at] * n), n - 1)]
        u_at += 1
        slot[0] = k
        if code == WALK:
            xy[0, 0] = positions[k, 0] + sds[move] * normals[z_at]
            xy[0, 1] = positions[k, 1] + sds[move] * normals[z_at + 1]
            z_at += 2
            dh = no_h
        else:
            xy[0, 0] = positions[k, 0]
            xy[0, 1] = positions[k, 1]
            h[0] = kernels.shape_height(shapes[k, 1], shapes[k, 2]) + sds[move] * normals[z_at]
            z_at += 1
            dh = h
        if _metropolis(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes,
                       active, bboxes, obs, empty, weight, loss, kappa, depth, ids, pcost,
                       new_bboxes, regions, row_ranges, scratch_depth, scratch_ids,
                       scratch_pcost, drawn_rows, slot, xy, on, dh, 0.0, sp, per_count, params,
                       height_params, uniforms[u_at], after, row1, state_f):
            taken[move] += 1
            _keep_best(positions, shapes, active, state_f, best, state_i)
        u_at += 1
    cursor[0], cursor[1] = u_at, z_at
    return DONE, done
