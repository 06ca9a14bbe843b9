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

Speed (issue 17): per row of a candidate's box, the ray tests of its band of pixels
run branch-free in a vector loop (:func:`_hit_lanes`, the scalar
:func:`~bayestrack.render.kernels.ray_hit`'s operations), and the pixels it is the
nearest surface on are priced per camera in one vector loop; no fast-math flags and
the sums in pixel order, so every figure is the scalar kernel's bit for bit (1.7-2x
faster on the reference scene).  The candidates run on numba's threads, one whole
candidate per thread, so the figures are the same whatever the number of threads.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bayestrack.render.kernels import (LOSS_GAUSSIAN, NO_REFCOUNT, boxes_meeting, grow_region,
                                       person_bbox, pixel_cost, ray_hit, robust_cost, row_parts,
                                       row_span)

__all__ = ["price_candidates", "tempering_exponent"]


@njit(cache=True, inline="always", error_model="numpy")
def _hit_lanes(cx, cy, cz, dx, dy, dz, ox, oy, so, sr, sh, r2, hb, rh, head, disc):
    """:func:`~bayestrack.render.kernels.ray_hit` of the ray ``c + t d`` and the person
    whose axis foot is at ``c - (ox, oy)``, branch-free: every part is computed and the
    answer selected, with the same operations in the same order, so that it is the
    same number bit for bit and a loop of it vectorises.  ``so = oo - r^2``, ``sr = oo
    - max(r, rh)^2``, ``sh = oo + sz^2 - rh^2`` (``oo = ox^2 + oy^2``, ``sz = cz - hb -
    rh``), ``r2 = r^2``: per person, computed by the caller as ``ray_hit`` does.
    ``head``/``disc`` False (literal, per loop) leave out a part the ray cannot meet
    (``ray_hit`` finds no hit on it either)."""
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    reject = (a > 1e-18) & (b * b - a * sr < 0.0)
    from_above = (dz < 0.0) & (cz > hb + 2.0 * rh)
    best = np.inf
    th = np.inf
    on_head = False
    if head:
        sz = cz - (hb + rh)
        a3 = a + dz * dz
        b3 = b + sz * dz
        e3 = b3 * b3 - a3 * sh
        th = (-b3 - math.sqrt(e3)) / a3
        on_head = (e3 >= 0.0) & (th > 0.0)
        best = th if on_head else np.inf
    td = np.inf
    on_top = False
    if disc:
        td = (hb - cz) / dz
        qx = ox + td * dx
        qy = oy + td * dy
        on_top = (dz != 0.0) & (0.0 < td) & (td < best) & (qx * qx + qy * qy <= r2)
        best = td if on_top else best
    es = b * b - a * so
    ts = (-b - math.sqrt(es)) / a
    z = cz + ts * dz
    side = (a > 1e-18) & (es >= 0.0) & (0.0 < ts) & (ts < best) & (0.0 <= z) & (z <= hb)
    best = ts if side else best
    # from above, ray_hit returns the first part met in the order head, disc, side
    best = td if from_above & on_top else best
    best = th if from_above & on_head else best
    return np.inf if reject else best


@njit(cache=True, inline="always", error_model="numpy")
def _span_hits(ray_xyz, i0, n, cx, cy, cz, px, py, r, hb, rh, head, disc, obs, empty, weight,
               without, base_cost, span_q, flags, q, base, m):
    """The ``n`` pixels from flat index ``i0`` for the candidate at (px, py), whose
    parts ``head`` and ``disc`` the pixels' rays may meet: appends to ``q`` and
    ``base``, from entry ``m`` and in pixel order, the Gaussian cost ``w r^2 / 2`` of
    the candidate's depth and the pixel cost without the candidate of every measured
    pixel where the candidate is the nearest surface.  Returns ``(new m, pixels where
    it is nearer than the empty scene)``.

    The ray tests are branch-free (:func:`_hit_lanes`, one loop per set of parts) so
    that they vectorise, into ``span_q`` and ``flags`` (scratch of ``n + 4``); no
    fast-math flags, so every number is the scalar formula's bit for bit.  Spans are a
    dozen pixels, so that loop runs to a multiple of 4 pixels (the vector width) when
    the arrays go that far, every lane its own pixel and the extra ones ignored, to
    keep short spans out of the slow scalar remainder.  Inlined into
    :func:`_price_candidate` (compiled with ``_nrt=False``): a call per row cost
    more than a dozen pixels' tests."""
    ox = cx - px
    oy = cy - py
    oo = ox * ox + oy * oy
    rr = max(r, rh)
    sr = oo - rr * rr
    so = oo - r * r
    sz = cz - (hb + rh)
    sh = oo + sz * sz - rh * rh
    r2 = r * r
    npad = (n + 3) // 4 * 4
    if i0 + npad > weight.shape[0]:
        npad = n
    s = np.uint64(i0)
    if head:
        for j in range(np.uint64(npad)):
            i = s + j
            t = _hit_lanes(cx, cy, cz, ray_xyz[0, i], ray_xyz[1, i], ray_xyz[2, i], ox, oy, so,
                           sr, sh, r2, hb, rh, True, True)
            w = weight[i]
            res = obs[i] - t
            span_q[j] = 0.5 * w * res * res
            flags[j] = ((1 if (w > 0.0) & (t < without[i]) else 0)
                        + (2 if (w > 0.0) & (t < empty[i]) else 0))
    elif disc:
        for j in range(np.uint64(npad)):
            i = s + j
            t = _hit_lanes(cx, cy, cz, ray_xyz[0, i], ray_xyz[1, i], ray_xyz[2, i], ox, oy, so,
                           sr, sh, r2, hb, rh, False, True)
            w = weight[i]
            res = obs[i] - t
            span_q[j] = 0.5 * w * res * res
            flags[j] = ((1 if (w > 0.0) & (t < without[i]) else 0)
                        + (2 if (w > 0.0) & (t < empty[i]) else 0))
    else:
        for j in range(np.uint64(npad)):
            i = s + j
            t = _hit_lanes(cx, cy, cz, ray_xyz[0, i], ray_xyz[1, i], ray_xyz[2, i], ox, oy, so,
                           sr, sh, r2, hb, rh, False, False)
            w = weight[i]
            res = obs[i] - t
            span_q[j] = 0.5 * w * res * res
            flags[j] = ((1 if (w > 0.0) & (t < without[i]) else 0)
                        + (2 if (w > 0.0) & (t < empty[i]) else 0))
    seeable = 0
    for j in range(n):
        f = flags[j]
        q[m] = span_q[j]
        base[m] = base_cost[i0 + j]
        m += f & 1
        seeable += f >> 1
    return m, seeable


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def _robust_costs(q, base, n, log_kappa, out):
    """``out[k] = robust_cost(q[k]) - base[k]`` for ``k < n``, vectorised (see
    :func:`~bayestrack.render.kernels.robust_cost`; no fast-math flags, so the scalar
    formula's numbers)."""
    for k in range(np.uint64(n)):
        out[k] = robust_cost(q[k], log_kappa) - base[k]


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def _price_candidate(ray_xyz, basis, row_planes, centers, dims, cb, px, py, r, hb, rh, obs, empty,
                     weight, without, base_cost, robust, log_kappa, span_q, flags, q, base,
                     cost):
    """One candidate of :func:`price_candidates` (its boxes ``cb`` (C, 4)) over every
    camera: its ``(cost, visible pixels, seeable pixels)``.  Scratch: ``span_q`` and
    ``flags`` of the widest row plus 4, ``q``, ``base`` and ``cost`` of the largest
    image.

    Per camera the pixels it is the nearest surface on are gathered first and priced
    in one vector loop (the robust cost is a long chain of dependent operations, which
    a loop of a few pixels cannot overlap), then summed in pixel order: the scalar
    loop's sum, bit for bit."""
    total = 0.0
    vis = 0
    seeable = 0
    rr = max(r, rh)
    for ci in range(dims.shape[0]):
        if cb[ci, 0] > cb[ci, 1]:
            continue
        off = dims[ci, 0]
        width = dims[ci, 1]
        cx = centers[ci, 0]
        cy = centers[ci, 1]
        cz = centers[ci, 2]
        m = 0
        for v in range(cb[ci, 2], cb[ci, 3] + 1):
            lo, hi = row_span(basis, dims, ci, v, cx, cy, px, py, rr, cb[ci, 0], cb[ci, 1])
            if lo > hi:
                continue
            head, disc, side = row_parts(row_planes, ci, v, cx, cy, cz, px, py, r, hb, rh)
            if not (head or disc or side):
                continue
            m, ns = _span_hits(ray_xyz, off + v * width + lo, hi - lo + 1, cx, cy, cz, px, py,
                               r, hb, rh, head, disc, obs, empty, weight, without, base_cost,
                               span_q, flags, q, base, m)
            seeable += ns
        # into ``cost``, not in place: LLVM's run-time overlap test would fail and
        # take the scalar loop
        if robust:
            _robust_costs(q, base, m, log_kappa, cost)
        else:
            for k in range(m):
                cost[k] = q[k] - base[k]
        acc = 0.0
        for k in range(m):
            acc += cost[k]
        total += acc
        vis += m
    return total, vis, seeable


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def _base_costs(i0, n, obs, weight, without, robust, log_kappa, out):
    """``out[i] = pixel_cost(obs[i] - without[i])`` on measured pixels, 0 elsewhere, for
    the ``n`` pixels from ``i0``: branch-free, so that it vectorises; no fast-math flags,
    so the scalar formula's numbers."""
    for j in range(np.uint64(n)):
        i = np.uint64(i0) + j
        w = weight[i]
        res = obs[i] - without[i]
        q = 0.5 * w * res * res
        c = robust_cost(q, log_kappa) if robust else q
        out[i] = c if w > 0.0 else 0.0


@njit(cache=True)
def _price_setup(rays, centers, proj, dims, positions, shapes, active, bboxes, ids, depth,
                 obs, empty, weight, loss, kappa, slot, cand_xy, cand_shapes, without,
                 base_cost, cb):
    """The candidate-independent part of :func:`price_candidates`: each candidate's
    boxes into ``cb`` (n, C, 4), and over the union of them (and of ``slot``'s own box)
    the depth ``without`` and pixel cost ``base_cost`` of the scene without ``slot``.
    Returns the cost of the current configuration relative to the one without
    ``slot``."""
    n = cand_xy.shape[0]
    C = dims.shape[0]
    m = positions.shape[0]
    robust = loss != LOSS_GAUSSIAN
    log_kappa = math.log(kappa) if robust else 0.0
    current = 0.0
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
                        cand_shapes[j, 1], cand_shapes[j, 2], cb[j, ci])
            grow_region(reg, cb[j, ci])
        own = active[slot] and bboxes[ci, slot, 0] <= bboxes[ci, slot, 1]
        if own:
            grow_region(reg, bboxes[ci, slot])
        if reg[0] > reg[1]:
            continue
        # The people who can show through where ``slot`` is taken away.
        n_others = boxes_meeting(bboxes, ci, active, skip, reg, others)
        n_cols = reg[1] - reg[0] + 1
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
            _base_costs(row + reg[0], n_cols, obs, weight, without, robust, log_kappa,
                        base_cost)
            if own:
                for u in range(reg[0], reg[1] + 1):
                    i = row + u
                    if ids[i] == slot and weight[i] > 0.0:
                        current += pixel_cost(obs[i] - depth[i], weight[i], loss,
                                              kappa) - base_cost[i]
    return current


@njit(cache=True, parallel=True, nogil=True)
def price_candidates(rays, ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, active,
                     bboxes, ids, depth, obs, empty, weight, loss, kappa, slot, cand_xy,
                     cand_shapes, without, base_cost, span_q, flags, q, base, cost, out_cost,
                     out_visible, out_seeable):
    """Negative log-likelihood of the scene with person ``slot`` at each row of
    ``cand_xy`` (N, 2), with shape rows ``cand_shapes`` (N, 3) (each particle's
    height, issue 19), relative to the scene without that person, everyone else
    where the renderer has them (``positions``/``active``/``bboxes``, committed
    ``depth``/``ids``).  ``rays`` (P, 3) and ``ray_xyz`` (3, P) are the pack's rays
    (the same numbers, by pixel and by component), ``row_planes`` its planes of rows
    (see :mod:`bayestrack.render.kernels`).

    Fills ``out_cost`` (N,), ``out_visible`` (N,) (the number of measured pixels
    where the candidate is the nearest surface) and ``out_seeable`` (N,) (those where
    it is nearer than the empty scene: zero for a candidate inside or behind
    furniture in every view, whom no camera could see whoever else is there), and
    returns the cost of the current
    configuration relative to the one without ``slot`` (0 when the slot is inactive).
    ``without`` and ``base_cost`` (P,) are scratch arrays: on return they hold, over
    the region visited, the depth and pixel cost of the scene without ``slot``.
    ``span_q``, ``flags`` (at least N rows of the widest image's width + 4) and ``q``,
    ``base``, ``cost`` (at least N rows of the largest image's pixels) are each
    candidate's working rows (:func:`candidate_scratch`): the caller keeps them, since
    fresh arrays of that size on every call cost their page faults again (46 MB each
    at 376 x 240 and 200 particles).

    The candidates run on numba's threads (issue 17), each priced whole by one
    thread, so every figure is the same whatever the number of threads.  A parallel
    kernel: call it from Python only (see tests/test_threads.py).
    """
    n = cand_xy.shape[0]
    C = dims.shape[0]
    cb = np.empty((n, C, 4), dtype=np.int64)
    current = _price_setup(rays, centers, proj, dims, positions, shapes, active, bboxes, ids,
                           depth, obs, empty, weight, loss, kappa, slot, cand_xy, cand_shapes,
                           without, base_cost, cb)
    robust = loss != LOSS_GAUSSIAN
    log_kappa = math.log(kappa) if robust else 0.0
    for j in prange(n):
        out_cost[j], out_visible[j], out_seeable[j] = _price_candidate(
            ray_xyz, basis, row_planes, centers, dims, cb[j], cand_xy[j, 0], cand_xy[j, 1],
            cand_shapes[j, 0], cand_shapes[j, 1], cand_shapes[j, 2], obs, empty, weight,
            without, base_cost, robust, log_kappa, span_q[j], flags[j], q[j], base[j],
            cost[j])
    return current


def candidate_scratch(dims: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """Working rows for :func:`price_candidates` of ``n`` candidates on a pack of
    image sizes ``dims`` (C, 3): ``span_q``, ``flags``, ``q``, ``base``, ``cost``.

    Parameters
    ----------
    dims : numpy.ndarray, shape (C, 3)
        The pack's ``(offset, width, height)`` per camera.
    n : int
        Candidates.

    Returns
    -------
    tuple of numpy.ndarray
        The five arrays.
    """
    width = int(dims[:, 1].max())
    pixels = int((dims[:, 1] * dims[:, 2]).max())
    return (np.empty((n, width + 4)), np.empty((n, width + 4), dtype=np.int64),
            np.empty((n, pixels)), np.empty((n, pixels)), np.empty((n, pixels)))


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
