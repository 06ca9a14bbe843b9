"""Numba kernels for the derivative of the rendered depth w.r.t. people's ground
positions, and the Gauss-Newton normal equations built from it.

A z-buffer is piecewise smooth: inside a person's silhouette the depth moves smoothly
with the person, but at silhouette edges it jumps, so its true derivative is zero almost
everywhere and a Dirac at the edge.  Following OpenDR (Loper & Black 2014) the
derivative used here has two parts, for pixel ``i`` and person ``k``:

- *interior*: where ``k`` is seen, the analytic derivative of the ray-intersection depth
  ``t`` under a ground translation of ``k``, by implicit differentiation of the surface
  equation ``F(c + t d - p) = 0``: ``dt/dp = q_xy / (q . d)`` with ``q`` the hit point
  relative to the axis (cylinder side: horizontal components only; head sphere: relative
  to its centre); the top disc does not move in depth;
- *boundary*: across each 4-neighbour pair ``(a, b = a + e)`` whose ids differ, the
  image gradient ``S_b - S_a`` times the projected motion (along ``e``) of the surface
  point of the person whose edge it is (the nearer side, from the id buffer), split
  half to each pixel of the pair, as central differences do:
  ``dS/dp += -1/2 (S_b - S_a) d(u_e)/dp``.

With ``heights`` each person has a third column, its height ``h`` (the shape rows
being :func:`~bayestrack.models.shape.shapes_for_heights` of it, with the constant
slopes ``dhb = d body_height/dh``, ``drh = d head_radius/dh`` and ``drb = d
body_radius/dh``).  A height change is the deformation that stretches the body
vertically (``z -> z hb'/hb``) and scales it radially about its axis (``q_xy -> q_xy
r'/r``), and moves and scales the head sphere, so the interior terms are ``dt/dh =
(q_z dzc + rh drh) / (q . d)`` on the head (``zc = hb + rh`` its centre's height,
``q`` relative to the centre), ``dhb / d_z`` on the top disc and ``r drb / (q_xy .
d_xy)`` on the side, and the edge term projects the surface point's motion under that
deformation as it does the ground translation's.

Splitting the edge term half and half has a useful property: for the Gaussian loss the
Gauss-Newton gradient ``J^T r`` of the pair equals the mean change of cost when the edge
moves by a pixel either way (the squared jump terms cancel), so the gradient agrees
with finite differences of the objective rather than only its linearisation.

Residuals are ``e = sqrt(w) (obs - S)`` for the Gaussian loss; for the robust loss
they are ``r(e) = sign(e) sqrt(2 rho(e))`` (see :meth:`SceneModel.residuals`), whose
derivative is ``psi(e) / r`` times ``de/dp`` in the interior.  An edge term stands for
a jump of the pixel's depth to its neighbour's, and across a jump of a person's
depth against the room ``e`` saturates on both sides, where ``psi`` is about 0: the
local slope would hide every misplaced silhouette (a MAP stalled 15 cm off the
mode).  So an edge term's slope is the residual's secant over that jump, ``(r(e') -
r(e)) / (e' - e)`` with ``e'`` the raw residual at the neighbour's depth (1 for the
Gaussian loss, so nothing changes there), and the Gauss-Newton model prices the
pixel's flip as the Gaussian's does.  The kernels take the renderer's
committed buffers (``depth``, ``ids``, ``bboxes``) and the flat arrays of
:mod:`bayestrack.render.kernels`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from bayestrack.render.kernels import LOSS_GAUSSIAN, PREFETCH_ROWS, prefetch, row_span

# Implicit differentiation blows up at grazing rays (q . d -> 0); the depth of such a
# pixel really does move fast, but on a single sample it is noise, so it is capped.
MAX_DEPTH_SLOPE = 4.0


@njit(cache=True, inline="always")
def residual_scale(e, loss, kappa):
    """The residual ``r`` of a pixel with raw residual ``e`` and ``dr/de``."""
    if loss == LOSS_GAUSSIAN:
        return e, 1.0
    g = math.exp(-0.5 * e * e)
    rho = -math.log(g + kappa) + math.log1p(kappa)
    if rho < 0.0:
        rho = 0.0
    r = math.sqrt(2.0 * rho)
    if e < 0.0:
        r = -r
    if abs(e) < 1e-6:
        return r, 1.0 / math.sqrt(1.0 + kappa)
    psi = e * g / (g + kappa)
    return r, psi / r


@njit(cache=True, inline="always")
def _price(weight, obs, depth, loss, kappa):
    """A pixel's ``sqrt(weight)``, raw residual ``e``, residual ``r`` and ``dr/de``."""
    sw = math.sqrt(weight)
    e = sw * (obs - depth)
    r, s = residual_scale(e, loss, kappa)
    return sw, e, r, s


@njit(cache=True, inline="always")
def residual_secant(r, s, e, e_to, loss, kappa):
    """``dr/de`` of a pixel whose residual ``r`` (slope ``s``) at raw residual ``e``
    would become the one at ``e_to`` when an edge crosses it: the secant of the
    residual over that jump, so that the edge term prices the jump itself (see the
    module docstring); 1 for the Gaussian loss."""
    if loss == LOSS_GAUSSIAN:
        return 1.0
    de = e_to - e
    if abs(de) < 1e-6:
        return s
    return (residual_scale(e_to, loss, kappa)[0] - r) / de


@njit(cache=True)
def _accumulate(rays, basis, centers, proj, dims, positions, shapes, active, visit, bboxes, obs,
                weight, depth, ids, loss, kappa, edge_scale, stamp, gen, JtJ, Jtr, views, pix,
                col, val, entries, heights, dhb, drh, drb):
    """Visit once each pixel that sees, or is next to a pixel that sees, one of the
    active people with ``visit`` set; add its Jacobian row to the normal equations, or
    with ``entries`` write it as COO triplets.  Returns the number of rows (normal
    equations) or triplets written.

    A person's pixels lie within its box and, per row, within the span of columns
    whose rays pass within its radius of its axis (``kernels.row_span``); a pixel
    with a Jacobian entry for the person is one of those or next to one, so each
    row's span is grown by the spans of the rows above and below and by a pixel
    either side.  ``stamp`` (P,) marks visited pixels with ``gen``, which must differ
    from every value ``stamp`` holds (a counter kept with the array), so it need not
    be cleared.  With ``heights`` every person has three columns ``x, y, h`` (at
    ``3k .. 3k + 2``) instead of two (see the module docstring).  A non-empty
    ``views`` (C, m, d, d) receives each camera's part of each visited person's
    diagonal block of ``J^T J``: what the camera's pixels added to the block (the
    block after the camera less the block before it; the pixel loop keeps its
    speed, where summing each product twice cost 20 %)."""
    by_camera = views.shape[0] > 0
    ks = np.empty(5, dtype=np.int64)  # at most the interior term and four edges
    dx = np.empty(5)
    dy = np.empty(5)
    dh = np.zeros(5)
    npar = 3 if heights else 2
    dzc = dhb + drh
    hs = np.empty(5)  # scale of each entry in J^T J: 1 interior, edge_scale on edges
    m = positions.shape[0]
    count = 0
    for ci in range(dims.shape[0]):
        if by_camera and ci > 0:
            _camera_blocks(JtJ, visit, npar, ci - 1, views)
        off = dims[ci, 0]
        width = dims[ci, 1]
        height = dims[ci, 2]
        cx = centers[ci, 0]
        cy = centers[ci, 1]
        cz = centers[ci, 2]
        for k in range(m):
            if not (active[k] and visit[k]) or bboxes[ci, k, 0] > bboxes[ci, k, 1]:
                continue
            bu0 = bboxes[ci, k, 0]
            bu1 = bboxes[ci, k, 1]
            bv0 = bboxes[ci, k, 2]
            bv1 = bboxes[ci, k, 3]
            rr = max(shapes[k, 0], shapes[k, 2])
            for v in range(max(0, bv0 - 1), min(height, bv1 + 2)):
                span_lo = width
                span_hi = -1
                for vv in range(max(bv0, v - 1), min(bv1, v + 1) + 1):
                    lo, hi = row_span(basis, dims, ci, vv, cx, cy, positions[k, 0],
                                      positions[k, 1], rr, bu0, bu1)
                    if lo <= hi:
                        span_lo = min(span_lo, lo)
                        span_hi = max(span_hi, hi)
                # the pixels of the row PREFETCH_ROWS below, about this row's span,
                # asked for now: the loop is bound by memory latency (see
                # kernels.prefetch; normal equations 1.1-1.2x faster)
                if v + PREFETCH_ROWS < height:
                    ahead = off + (v + PREFETCH_ROWS) * width
                    for u in range(max(0, span_lo - 1), min(width, span_hi + 2), 8):
                        prefetch(weight, ahead + u)
                        prefetch(depth, ahead + u)
                        prefetch(obs, ahead + u)
                        for q in range(3):  # rays (P, 3): three lines per 8 pixels
                            prefetch(rays, 3 * (ahead + u) + 8 * q)
                    for u in range(max(0, span_lo - 1), min(width, span_hi + 2), 16):
                        prefetch(ids, ahead + u)
                        prefetch(stamp, ahead + u)
                for u in range(max(0, span_lo - 1), min(width, span_hi + 2)):
                    i = off + v * width + u
                    if stamp[i] == gen:
                        continue
                    stamp[i] = gen
                    if weight[i] <= 0.0:
                        continue
                    # dS_i/dp_k as (ks, dx, dy) entries; a person may appear twice
                    # (entries add up).  Written out here rather than in helpers:
                    # passing arrays to a function per pixel costs more than the maths.
                    cnt = 0
                    kk = ids[i]
                    # each entry is dr_i/dp: the residual's slope is folded in, and the
                    # pixel priced once, when it has an entry (seen, or on an edge)
                    priced = False
                    sw = r = s = e = 0.0
                    if kk >= 0:
                        t = depth[i]
                        rx = rays[i, 0]
                        ry = rays[i, 1]
                        rz = rays[i, 2]
                        qx = cx + t * rx - positions[kk, 0]
                        qy = cy + t * ry - positions[kk, 1]
                        z = cz + t * rz
                        hb = shapes[kk, 1]
                        qd = 0.0
                        gh = 0.0
                        if z > hb + 1e-6:  # head sphere
                            qz = z - hb - shapes[kk, 2]
                            qd = qx * rx + qy * ry + qz * rz
                            if heights and qd < 0.0:
                                gh = (qz * dzc + shapes[kk, 2] * drh) / qd
                        elif z < hb - 1e-6:  # cylinder side; the top disc keeps its depth
                            qd = qx * rx + qy * ry
                            if heights and qd < 0.0:
                                gh = shapes[kk, 0] * drb / qd
                        elif heights and rz < 0.0:  # the top disc rises with the body
                            gh = dhb / rz
                        if heights:
                            gh = max(-MAX_DEPTH_SLOPE, min(MAX_DEPTH_SLOPE, gh))
                        if qd < 0.0 or gh != 0.0:
                            sw, e, r, s = _price(weight[i], obs[i], depth[i], loss, kappa)
                            priced = True
                        if qd < 0.0:
                            inv = 1.0 / qd
                            gx = qx * inv
                            gy = qy * inv
                            g2 = gx * gx + gy * gy
                            c = -sw * s
                            if g2 > MAX_DEPTH_SLOPE * MAX_DEPTH_SLOPE:
                                c *= MAX_DEPTH_SLOPE / math.sqrt(g2)
                            gx *= c
                            gy *= c
                            ks[cnt] = kk
                            dx[cnt] = gx
                            dy[cnt] = gy
                            dh[cnt] = -sw * s * gh
                            hs[cnt] = 1.0
                            cnt += 1
                        elif gh != 0.0:
                            ks[cnt] = kk
                            dx[cnt] = 0.0
                            dy[cnt] = 0.0
                            dh[cnt] = -sw * s * gh
                            hs[cnt] = 1.0
                            cnt += 1
                    for nb in range(4):  # right, left (axis 0: u), down, up (axis 1: v)
                        axis = nb // 2
                        step = 1 - 2 * (nb % 2)
                        if axis == 0:
                            if u + step < 0 or u + step >= width:
                                continue
                            n = i + step
                        else:
                            if v + step < 0 or v + step >= height:
                                continue
                            n = i + step * width
                        kn = ids[n]
                        if kn == kk:
                            continue
                        if depth[i] <= depth[n]:
                            owner = kk
                            o = i
                        else:
                            owner = kn
                            o = n
                        if owner < 0:  # the empty scene is nearer: a room edge occludes
                            continue
                        t = depth[o]
                        X = cx + t * rays[o, 0]
                        Y = cy + t * rays[o, 1]
                        Z = cz + t * rays[o, 2]
                        w = proj[ci, 2, 0] * X + proj[ci, 2, 1] * Y + proj[ci, 2, 2] * Z \
                            + proj[ci, 2, 3]
                        pu = (proj[ci, axis, 0] * X + proj[ci, axis, 1] * Y
                              + proj[ci, axis, 2] * Z + proj[ci, axis, 3]) / w
                        # image gradient along the axis (towards higher coordinates)
                        # times the projected motion of the owner's surface point
                        grad = -0.5 * (depth[n] - depth[i]) * step / w
                        if not priced:
                            sw, e, r, s = _price(weight[i], obs[i], depth[i], loss, kappa)
                            priced = True
                        grad *= -sw * residual_secant(r, s, e, sw * (obs[i] - depth[n]),
                                                      loss, kappa)
                        ks[cnt] = owner
                        dx[cnt] = grad * (proj[ci, axis, 0] - pu * proj[ci, 2, 0])
                        dy[cnt] = grad * (proj[ci, axis, 1] - pu * proj[ci, 2, 1])
                        if heights:
                            # the surface point's motion under the height deformation
                            ohb = shapes[owner, 1]
                            orh = shapes[owner, 2]
                            if Z > ohb + 1e-6:
                                f_r = drh / orh
                                mx = f_r * (X - positions[owner, 0])
                                my = f_r * (Y - positions[owner, 1])
                                mz = dzc + f_r * (Z - ohb - orh)
                            else:
                                f_b = drb / shapes[owner, 0]
                                mx = f_b * (X - positions[owner, 0])
                                my = f_b * (Y - positions[owner, 1])
                                mz = dhb * Z / ohb
                            dh[cnt] = grad * ((proj[ci, axis, 0] - pu * proj[ci, 2, 0]) * mx
                                              + (proj[ci, axis, 1] - pu * proj[ci, 2, 1]) * my
                                              + (proj[ci, axis, 2] - pu * proj[ci, 2, 2]) * mz)
                        hs[cnt] = edge_scale
                        cnt += 1
                    if cnt == 0:
                        continue
                    if heights:
                        if entries:
                            for a in range(cnt):
                                for c3 in range(3):
                                    pix[count] = i
                                    col[count] = 3 * ks[a] + c3
                                    val[count] = dx[a] if c3 == 0 else \
                                        (dy[a] if c3 == 1 else dh[a])
                                    count += 1
                            continue
                        count += 1
                        for a in range(cnt):
                            pa = 3 * ks[a]
                            ja = (dx[a], dy[a], dh[a])
                            for c3 in range(3):
                                Jtr[pa + c3] += ja[c3] * r
                            for b in range(cnt):
                                pb = 3 * ks[b]
                                jb = (dx[b] * hs[b], dy[b] * hs[b], dh[b] * hs[b])
                                for c3 in range(3):
                                    for d3 in range(3):
                                        JtJ[pa + c3, pb + d3] += ja[c3] * hs[a] * jb[d3]
                        continue
                    if entries:
                        for a in range(cnt):
                            pix[count] = i
                            col[count] = 2 * ks[a]
                            val[count] = dx[a]
                            pix[count + 1] = i
                            col[count + 1] = 2 * ks[a] + 1
                            val[count + 1] = dy[a]
                            count += 2
                        continue
                    count += 1
                    if cnt == 1:  # the common case: one person's interior or edge
                        ja_x = dx[0]
                        ja_y = dy[0]
                        pa = 2 * ks[0]
                        Jtr[pa] += ja_x * r
                        Jtr[pa + 1] += ja_y * r
                        hx = ja_x * hs[0]
                        hy = ja_y * hs[0]
                        JtJ[pa, pa] += hx * hx
                        JtJ[pa, pa + 1] += hx * hy
                        JtJ[pa + 1, pa] += hx * hy
                        JtJ[pa + 1, pa + 1] += hy * hy
                        continue
                    for a in range(cnt):
                        ja_x = dx[a]
                        ja_y = dy[a]
                        pa = 2 * ks[a]
                        Jtr[pa] += ja_x * r
                        Jtr[pa + 1] += ja_y * r
                        ja_x *= hs[a]
                        ja_y *= hs[a]
                        for b in range(cnt):
                            jb_x = dx[b] * hs[b]
                            jb_y = dy[b] * hs[b]
                            pb = 2 * ks[b]
                            JtJ[pa, pb] += ja_x * jb_x
                            JtJ[pa, pb + 1] += ja_x * jb_y
                            JtJ[pa + 1, pb] += ja_y * jb_x
                            JtJ[pa + 1, pb + 1] += ja_y * jb_y
    if by_camera and dims.shape[0] > 0:
        _camera_blocks(JtJ, visit, npar, dims.shape[0] - 1, views)
    return count


@njit(cache=True)
def _camera_blocks(JtJ, visit, d, ci, views):
    """``views[ci, k]``: the visited slots' diagonal blocks of ``JtJ`` now less the
    blocks of the cameras before ``ci`` (what camera ``ci`` added)."""
    for k in range(visit.shape[0]):
        if not visit[k]:
            continue
        o = d * k
        for a in range(d):
            for b in range(d):
                acc = JtJ[o + a, o + b]
                for c in range(ci):
                    acc -= views[c, k, a, b]
                views[ci, k, a, b] = acc


@njit(cache=True)
def normal_equations(rays, basis, centers, proj, dims, positions, shapes, active, bboxes, obs,
                     weight, depth, ids, loss, kappa, edge_scale, stamp, gen, JtJ, Jtr,
                     heights=False, dhb=1.0, drh=0.0, drb=0.0):
    """Accumulate the pixel part of ``J^T J`` (2m, 2m) and ``J^T r`` (2m) into ``JtJ``
    and ``Jtr`` (slot k's x, y at 2k, 2k+1), visiting only each active person's
    pixels and their neighbours, each pixel once (``stamp`` (P,) int32 scratch and
    ``gen`` as in :func:`_accumulate`).  ``r`` is the residual vector of
    :meth:`SceneModel.residuals`, ``J = dr/dX``.  Returns the number of pixels with a non-zero row.

    ``edge_scale`` (1 for the plain Gauss-Newton ``J^T J``) scales the boundary
    entries in ``J^T J`` only.  The cost is piecewise linear in an edge's position
    (each pixel crossed adds or removes a fixed amount), so the Gauss-Newton
    curvature of the edge terms, right within a pixel of the optimum, is far too high
    away from it and limits steps to about a pixel; optimisers pass a smaller value
    and let the trust region keep the step honest.  With ``heights``, (3m, 3m) and
    (3m) with slot k's height at 3k + 2 (``dhb``, ``drh``, ``drb``: see the
    module docstring)."""
    none_i = np.empty(0, dtype=np.int64)
    return _accumulate(rays, basis, centers, proj, dims, positions, shapes, active, active,
                       bboxes, obs, weight, depth, ids, loss, kappa, edge_scale, stamp, gen,
                       JtJ, Jtr, np.zeros((0, 0, 0, 0)), none_i, none_i, np.empty(0), False,
                       heights, dhb, drh, drb)


@njit(cache=True)
def block_normal_equations(rays, basis, centers, proj, dims, positions, shapes, active, visit,
                           bboxes, obs, weight, depth, ids, loss, kappa, edge_scale, stamp, gen,
                           JtJ, Jtr, views, heights=False, dhb=1.0, drh=0.0, drb=0.0):
    """:func:`normal_equations` over the pixels of the slots with ``visit`` set only.

    Every pixel whose Jacobian row touches a visited person ``k`` is visited, so
    ``k``'s rows and columns of ``J^T J`` (and its entries of ``J^T r``) are exact;
    entries between two unvisited people are incomplete.  An optimiser taking one
    person's step at a time needs only the diagonal blocks of the people still
    moving, at a fraction of the cost of all of them.  A non-empty ``views`` (C, m, d,
    d; else (0, 0, 0, 0)) also receives each camera's part of each visited person's diagonal block
    (exact for the visited, as their rows are)."""
    none_i = np.empty(0, dtype=np.int64)
    return _accumulate(rays, basis, centers, proj, dims, positions, shapes, active, visit,
                       bboxes, obs, weight, depth, ids, loss, kappa, edge_scale, stamp, gen,
                       JtJ, Jtr, views, none_i, none_i, np.empty(0), False, heights, dhb, drh,
                       drb)


@njit(cache=True)
def jacobian_entries(rays, basis, centers, proj, dims, positions, shapes, active, bboxes, obs,
                     weight, depth, ids, loss, kappa, stamp, gen, pix, col, val,
                     heights=False, dhb=1.0, drh=0.0, drb=0.0):
    """The non-zero entries of the pixel Jacobian ``dr/dX`` as COO triplets (flat pixel
    index, column 2k or 2k+1, value) in ``pix, col, val`` (capacity at least 10 per
    visited pixel); returns how many were written.  Same pixels and values as
    :func:`normal_equations`.  With ``heights``, columns 3k, 3k + 1, 3k + 2 (capacity
    15 per visited pixel)."""
    return _accumulate(rays, basis, centers, proj, dims, positions, shapes, active, active,
                       bboxes, obs, weight, depth, ids, loss, kappa, 1.0, stamp, gen,
                       np.empty((0, 0)), np.empty(0), np.zeros((0, 0, 0, 0)), pix, col, val,
                       True, heights, dhb, drh, drb)
