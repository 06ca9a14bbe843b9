"""Numba kernels of the particle filter: pricing many candidate positions of one
person against the current z-buffer, and the adaptive tempering exponent.

:func:`price_candidates` is the hot loop.  ``SceneRenderer.propose`` prices one change
by re-rendering the union of the old and new boxes; a particle filter asks the same
question for N positions of the *same* person with everyone else fixed, so the part
that does not depend on the candidate is done once: the depth and pixel cost of the
scene *without* that person over the union of all candidate boxes.  Each candidate
then only casts the rays of its own silhouette, and its cost relative to "person
absent" is a sum over the pixels it is nearer than that depth.  Deterministic, no
random numbers (STYLE.md, rule 6).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from bayestrack.render.kernels import (boxes_meeting, grow_region, person_bbox, pixel_cost,
                                       ray_hit, row_span)

__all__ = ["price_candidates", "tempering_exponent"]


@njit(cache=True)
def price_candidates(rays, basis, centers, proj, dims, positions, shapes, active, bboxes,
                     ids, depth, obs, empty, weight, loss, kappa, slot, cand_xy, cand_shapes,
                     without, base_cost, out_cost, out_visible, out_seeable):
    """Negative log-likelihood of the scene with person ``slot`` at each row of
    ``cand_xy`` (N, 2), with shape rows ``cand_shapes`` (N, 3) (each particle's
    height, issue 19), relative to the scene without that person, everyone else
    where the renderer has them (``positions``/``active``/``bboxes``, committed
    ``depth``/``ids``).

    Fills ``out_cost`` (N,), ``out_visible`` (N,) (the number of measured pixels
    where the candidate is the nearest surface) and ``out_seeable`` (N,) (those where
    it is nearer than the empty scene: zero for a candidate inside or behind
    furniture in every view, whom no camera could see whoever else is there), and
    returns the cost of the current
    configuration relative to the one without ``slot`` (0 when the slot is inactive).
    ``without`` and ``base_cost`` (P,) are scratch arrays: on return they hold, over
    the region visited, the depth and pixel cost of the scene without ``slot``.
    """
    n = cand_xy.shape[0]
    C = dims.shape[0]
    m = positions.shape[0]
    for j in range(n):
        out_cost[j] = 0.0
        out_visible[j] = 0
        out_seeable[j] = 0
    current = 0.0
    cb = np.empty((n, 4), dtype=np.int64)
    reg = np.empty(4, dtype=np.int64)
    others = np.empty(m, dtype=np.int64)
    skip = np.zeros(m, dtype=np.bool_)
    skip[slot] = True
    for ci in range(C):
        off = dims[ci, 0]
        width = dims[ci, 1]
        cx = centers[ci, 0]
        cy = centers[ci, 1]
        cz = centers[ci, 2]
        reg[0] = width
        reg[1] = -1
        reg[2] = dims[ci, 2]
        reg[3] = -1
        for j in range(n):
            person_bbox(proj, dims, ci, cand_xy[j, 0], cand_xy[j, 1], cand_shapes[j, 0],
                        cand_shapes[j, 1], cand_shapes[j, 2], cb[j])
            grow_region(reg, cb[j])
        own = active[slot] and bboxes[ci, slot, 0] <= bboxes[ci, slot, 1]
        if own:
            grow_region(reg, bboxes[ci, slot])
        if reg[0] > reg[1]:
            continue
        # The people who can show through where ``slot`` is taken away.
        n_others = boxes_meeting(bboxes, ci, active, skip, reg, others)
        for v in range(reg[2], reg[3] + 1):
            row = off + v * width
            for u in range(reg[0], reg[1] + 1):
                i = row + u
                d = depth[i]
                if own and ids[i] == slot:
                    d = empty[i]
                    for q in range(n_others):
                        k = others[q]
                        if (u < bboxes[ci, k, 0] or u > bboxes[ci, k, 1]
                                or v < bboxes[ci, k, 2] or v > bboxes[ci, k, 3]):
                            continue
                        t = ray_hit(cx, cy, cz, rays[i, 0], rays[i, 1], rays[i, 2],
                                    positions[k, 0], positions[k, 1], shapes[k, 0],
                                    shapes[k, 1], shapes[k, 2])
                        if t < d:
                            d = t
                without[i] = d
                if weight[i] > 0.0:
                    c = pixel_cost(obs[i] - d, weight[i], loss, kappa)
                    base_cost[i] = c
                    if own and ids[i] == slot:
                        current += pixel_cost(obs[i] - depth[i], weight[i], loss, kappa) - c
                else:
                    base_cost[i] = 0.0
        for j in range(n):
            if cb[j, 0] > cb[j, 1]:
                continue
            px = cand_xy[j, 0]
            py = cand_xy[j, 1]
            r = cand_shapes[j, 0]
            hb = cand_shapes[j, 1]
            rh = cand_shapes[j, 2]
            rr = max(r, rh)
            acc = 0.0
            vis = 0
            seeable = 0
            for v in range(cb[j, 2], cb[j, 3] + 1):
                row = off + v * width
                lo, hi = row_span(basis, dims, ci, v, cx, cy, px, py, rr, cb[j, 0], cb[j, 1])
                for u in range(lo, hi + 1):
                    i = row + u
                    if weight[i] <= 0.0:
                        continue
                    t = ray_hit(cx, cy, cz, rays[i, 0], rays[i, 1], rays[i, 2], px, py, r,
                                hb, rh)
                    if t < empty[i]:
                        seeable += 1
                    if t < without[i]:
                        acc += pixel_cost(obs[i] - t, weight[i], loss, kappa) - base_cost[i]
                        vis += 1
            out_cost[j] += acc
            out_visible[j] += vis
            out_seeable[j] += seeable
    return current


@njit(cache=True)
def _ess_at(logw, logl, beta):
    m = -np.inf
    for i in range(logw.shape[0]):
        a = logw[i] + beta * logl[i]
        if a > m:
            m = a
    if not np.isfinite(m):
        return 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(logw.shape[0]):
        e = math.exp(logw[i] + beta * logl[i] - m)
        s1 += e
        s2 += e * e
    return s1 * s1 / s2


@njit(cache=True)
def tempering_exponent(logw, logl, target):
    """The largest exponent ``beta`` in (0, 1] for which the effective sample size of
    the weights ``logw + beta * logl`` is at least ``target`` times that of ``logw``
    (Deutscher & Reid's particle survival rate), by bisection on ``log beta``.
    Entries of ``logl`` must be finite."""
    ess0 = _ess_at(logw, logl, 0.0)
    goal = target * ess0
    if _ess_at(logw, logl, 1.0) >= goal:
        return 1.0
    lo = -60.0  # log beta: exp(-60) ~ 1e-26, far below any useful exponent
    hi = 0.0
    if _ess_at(logw, logl, math.exp(lo)) < goal:
        return math.exp(lo)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _ess_at(logw, logl, math.exp(mid)) >= goal:
            lo = mid
        else:
            hi = mid
    return math.exp(lo)
