"""Numba z-buffer kernels: the hot path of every generative engine.

All kernels work on plain arrays that pack every camera of a rig into one flat pixel
axis (see :class:`bayestrack.render.pack.CameraPack`), so one call covers all views:

- ``rays``    (P, 3)  world ray of each pixel, camera-z component 1 (t along it = z-depth);
  ``ray_xyz`` (3, P) the same by component (contiguous runs for vectorised loads)
- ``centers`` (C, 3)  optical centres;  ``proj`` (C, 3, 4) ``K [R | t]``;
  ``basis`` (C, 3, 3) ``R^T K^-1``, the ray of an undistorted pixel being ``basis [u, v, 1]``
- ``dims``    (C, 4)  int64 rows ``offset, width, height, margin``: the margin (pixels)
  by which distortion can move a pixel, 0 for an undistorted camera
- ``row_planes`` (C, max height, 3) unit normal of the plane of each undistorted row's
  rays (0 for distorted cameras)
- ``positions`` (m, 2), ``shapes`` (m, 3) rows ``body_radius, body_height, head_radius``,
  ``active`` (m,) bool: a fixed-capacity slot array, so births and deaths never
  reallocate
- ``bboxes`` (C, m, 4) int64 ``u0, u1, v0, v1`` inclusive pixel bounds, u0 > u1 if empty

Observation arrays (one frame): ``obs`` (P,) foreground depth, ``empty`` (P,) depth of the
scene without people, ``weight`` (P,) inverse noise variance, 0 for pixels left out of the
likelihood.  The per-pixel negative log-likelihood is ``pixel_cost(obs - synth)``; kernels
return costs relative to the empty scene, so only pixels some person covers are visited.

The renderer's buffers: ``depth`` (P,), ``ids`` (P,) int32 owner or -1, and for the
robust loss ``pcost`` (P,) each pixel's cost as drawn (``ecost`` the empty scene's).
A pixel with id -1 always holds the empty scene, and ``drawn_rows`` (C, max height, 2)
bounds per row the columns that may not, so a full render resets only what it drew
(see :func:`render`).  ``row_sums`` (:func:`row_sums_size`,) caches each row's prefix
sums of ``pcost`` for :func:`propose`'s bounds (:func:`row_prefix`); whoever writes
``pcost`` other than through :func:`commit` marks them out of date
(:func:`stale_rows`).  Every (person, pixel) depth comes from :func:`row_hits`, whichever
kernel asks, so the incremental update equals a full re-render bit for bit.

Speed (issue 2): per row and person, the hits are computed branch-free on a row buffer
by vectorised loops, with the parts of the person the row's plane misses left out;
helpers that loop over arrays are compiled apart with ``_nrt=False`` (inlined, numba
wraps them in atomic reference counting that costs more than a short span), and
loops index with unsigned integers so that numba adds no wraparound test.

Random numbers are never drawn here: kernels are deterministic.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# ``_nrt=False`` (see above) is a private numba option: where a numba release no
# longer takes it, the kernels compile without it, slower but the same.
try:
    njit(_nrt=False)(lambda: 0)
    NO_REFCOUNT = {"_nrt": False}
except Exception:  # pragma: no cover - depends on the numba release
    NO_REFCOUNT = {}

LOSS_GAUSSIAN = 0
LOSS_ROBUST = 1


def _prefetch_intrinsic():
    """``prefetch(arr, i)``: a hint that ``arr[i]`` will soon be read (LLVM's
    ``llvm.prefetch``, into every cache level).

    The row loops are bound by memory latency, not arithmetic (issue 17, profiled):
    each row reads short runs of five or six pixel arrays, one image row apart, too
    short for the hardware prefetcher to pick up.  A kernel that knows the columns
    of the rows ahead asks for them while it works on the current one.  A hint
    changes no result."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def prefetch(typingctx, arr, idx):
        def codegen(context, builder, sig, args):
            ary = context.make_array(sig.args[0])(context, builder, args[0])
            index = context.cast(builder, args[1], sig.args[1], types.intp)
            i8p = ir.IntType(8).as_pointer()
            ptr = builder.bitcast(builder.gep(ary.data, [index]), i8p)
            i32 = ir.IntType(32)
            fn = builder.module.declare_intrinsic("llvm.prefetch", [i8p],
                                                  ir.FunctionType(ir.VoidType(),
                                                                  [i8p, i32, i32, i32]))
            # read, highest locality, data cache
            builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3),
                              ir.Constant(i32, 1)])
            return context.get_dummy_value()
        return types.void(arr, idx), codegen

    return prefetch


prefetch = _prefetch_intrinsic()


@njit(cache=True, inline="always", fastmath=True)
def ray_hit(cx, cy, cz, dx, dy, dz, px, py, r, hb, rh):
    """Smallest positive t at which the ray ``c + t d`` meets the person at (px, py):
    vertical cylinder of radius r from z = 0 to hb with its top disc, and a sphere of
    radius rh centred at z = hb + rh.  ``inf`` on a miss."""
    ox = cx - px
    oy = cy - py
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    oo = ox * ox + oy * oy
    # Most pixels of a bounding box miss the person: rays whose ground track passes
    # farther than the widest part from the axis are rejected before any root.
    rr = max(r, rh)
    if a > 1e-18 and b * b - a * (oo - rr * rr) < 0.0:
        return np.inf
    # A ray coming down from above the head meets the parts in the order of height
    # (head, top disc, side), so the first hit found in that order is the nearest.
    from_above = dz < 0.0 and cz > hb + 2.0 * rh
    best = np.inf
    sz = cz - (hb + rh)
    a3 = a + dz * dz
    b3 = b + sz * dz
    disc = b3 * b3 - a3 * (oo + sz * sz - rh * rh)
    if disc >= 0.0:
        t = (-b3 - math.sqrt(disc)) / a3
        if t > 0.0:
            if from_above:
                return t
            best = t
    if dz != 0.0:
        t = (hb - cz) / dz
        if 0.0 < t < best:
            qx = ox + t * dx
            qy = oy + t * dy
            if qx * qx + qy * qy <= r * r:
                if from_above:
                    return t
                best = t
    if a > 1e-18:
        disc = b * b - a * (oo - r * r)
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) / a
            if 0.0 < t < best:
                z = cz + t * dz
                if 0.0 <= z <= hb:
                    best = t
    return best


@njit(cache=True, inline="always")
def _exp_neg(a):
    """``exp(-a)`` for ``0 <= a <= 40`` to ~1e-14 relative, in arithmetic only: the
    Taylor series of ``exp(-a / 64)`` (|x| <= 0.625, 15 terms), squared six times.
    A call to libm's exp stops a loop from vectorising (numba has no vector math
    library here); this keeps the robust pixel cost in the vector loops."""
    r = a * (-1.0 / 64.0)
    p = 1.0 / 87178291200.0
    p = p * r + 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r + 1.0
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@njit(cache=True, inline="always")
def _log1p_unit(z):
    """``log(1 + z)`` for ``0 <= z <= 1`` to ~1e-16, in arithmetic only (see
    :func:`_exp_neg`): ``2 atanh(s)`` with ``s = z / (2 + z) <= 1/3``, whose odd
    series gains a factor 9 per term."""
    s = z / (2.0 + z)
    s2 = s * s
    p = 1.0 / 35.0
    p = p * s2 + 1.0 / 33.0
    p = p * s2 + 1.0 / 31.0
    p = p * s2 + 1.0 / 29.0
    p = p * s2 + 1.0 / 27.0
    p = p * s2 + 1.0 / 25.0
    p = p * s2 + 1.0 / 23.0
    p = p * s2 + 1.0 / 21.0
    p = p * s2 + 1.0 / 19.0
    p = p * s2 + 1.0 / 17.0
    p = p * s2 + 1.0 / 15.0
    p = p * s2 + 1.0 / 13.0
    p = p * s2 + 1.0 / 11.0
    p = p * s2 + 1.0 / 9.0
    p = p * s2 + 1.0 / 7.0
    p = p * s2 + 1.0 / 5.0
    p = p * s2 + 1.0 / 3.0
    p = p * s2 + 1.0
    return 2.0 * s * p


@njit(cache=True, inline="always")
def robust_cost(q, log_kappa):
    """The robust pixel cost ``-log(exp(-q) + kappa)`` of a pixel whose Gaussian cost
    is ``q >= 0``, written ``min(q, -log kappa) - log1p(exp(-|q + log kappa|))``
    (a log-sum-exp) and evaluated without libm calls, branch-free, within 4e-15 of
    the direct formula (tested), so the loops that price pixels vectorise.  Beyond
    ``|q + log kappa| = 40`` the correction is below 1e-17 and is clamped there."""
    a = min(abs(q + log_kappa), 40.0)
    return min(q, -log_kappa) - _log1p_unit(_exp_neg(a))


@njit(cache=True, inline="always")
def pixel_cost(residual, weight, loss, kappa):
    """Negative log-likelihood of one pixel's depth residual, up to a constant.

    Gaussian: ``w r^2 / 2``.  Robust: a Gaussian inlier mixed with a uniform outlier,
    ``-log((1 - eps) exp(-w r^2 / 2) + kappa)`` with ``kappa = eps u sqrt(2 pi / w)``
    folded in by the caller, which caps the cost of a pixel the model cannot explain
    (see :func:`robust_cost`).
    """
    q = 0.5 * weight * residual * residual
    if loss == LOSS_GAUSSIAN:
        return q
    return robust_cost(q, math.log(kappa))


# The flags of every loop that prices pixels with the robust cost: contracting its
# polynomials into fused multiply-adds halves their latency, and the same flags
# everywhere give each pixel the same cost whichever kernel prices it.
_COST_MATH = {"contract", "reassoc", "nsz"}


@njit(cache=True)
def shape_height(body_height, head_radius):
    """A person's height (the top of the head) from its shape row's body height and
    head radius, ``hb + 2 rh`` (the head sphere sits on the body): the one place the
    renderer, the samplers and the simulator compute it.  Python code calls
    ``shape_height.py_func``, the same expression without numba's dispatch (which
    costs more than the sum: samplers ask for a height per proposal), on scalars or
    on arrays of rows.

    Parameters
    ----------
    body_height : float or np.ndarray
        Height of the body's top disc, metres.
    head_radius : float or np.ndarray
        Radius of the head sphere, metres.

    Returns
    -------
    float or np.ndarray
        The height, metres.
    """
    return body_height + 2.0 * head_radius


@njit(cache=True)
def person_bbox(proj, dims, ci, px, py, r, hb, rh, out):
    """Inclusive pixel bounds in camera ``ci`` of the person's bounding box; the
    projection of a convex body lies inside the box of its corners' projections."""
    width = dims[ci, 1]
    height = dims[ci, 2]
    margin = dims[ci, 3]
    rr = max(r, rh)
    umin = np.inf
    umax = -np.inf
    vmin = np.inf
    vmax = -np.inf
    behind = False
    for i in range(8):
        X = px + (rr if i & 1 else -rr)
        Y = py + (rr if i & 2 else -rr)
        Z = hb + 2.0 * rh if i & 4 else 0.0
        w = proj[ci, 2, 0] * X + proj[ci, 2, 1] * Y + proj[ci, 2, 2] * Z + proj[ci, 2, 3]
        if w <= 1e-6:
            behind = True
            break
        u = (proj[ci, 0, 0] * X + proj[ci, 0, 1] * Y + proj[ci, 0, 2] * Z + proj[ci, 0, 3]) / w
        v = (proj[ci, 1, 0] * X + proj[ci, 1, 1] * Y + proj[ci, 1, 2] * Z + proj[ci, 1, 3]) / w
        umin = min(umin, u)
        umax = max(umax, u)
        vmin = min(vmin, v)
        vmax = max(vmax, v)
    if behind:
        # Part of the box is behind the camera: its projection is unbounded.
        out[0] = 0
        out[1] = width - 1
        out[2] = 0
        out[3] = height - 1
        return
    out[0] = max(0, int(math.ceil(umin - margin - 1.0)))
    out[1] = min(width - 1, int(math.floor(umax + margin + 1.0)))
    out[2] = max(0, int(math.ceil(vmin - margin - 1.0)))
    out[3] = min(height - 1, int(math.floor(vmax + margin + 1.0)))
    if out[0] > out[1] or out[2] > out[3]:
        out[0] = 1
        out[1] = 0


@njit(cache=True, nogil=True)
def compute_bboxes(proj, dims, positions, shapes, active, bboxes):
    """Fill ``bboxes`` (C, m, 4) for every active slot; inactive slots get empty boxes."""
    for ci in range(dims.shape[0]):
        for k in range(positions.shape[0]):
            if active[k]:
                person_bbox(proj, dims, ci, positions[k, 0], positions[k, 1],
                            shapes[k, 0], shapes[k, 1], shapes[k, 2], bboxes[ci, k])
            else:
                bboxes[ci, k, 0] = 1
                bboxes[ci, k, 1] = 0
                bboxes[ci, k, 2] = 0
                bboxes[ci, k, 3] = 0


@njit(cache=True, inline="always")
def row_span(basis, dims, ci, v, cx, cy, px, py, rr, u0, u1):
    """Columns of row ``v`` between ``u0`` and ``u1`` whose rays pass within ``rr`` of
    the vertical axis through (px, py), padded by a pixel.

    Without distortion a pixel's ray is ``basis @ [u, v, 1]``, linear in u, so the
    condition (distance of the ray's ground track to the axis at most rr) is a
    quadratic inequality in u, solved once per row instead of tested per pixel.
    Cameras with distortion, and rows where the quadratic opens downwards, keep the
    whole box row.  :func:`row_spans` gives every row of a box the same spans in one
    loop (keep the two the same: ``tests/test_render.py`` compares them)."""
    if dims[ci, 3] > 0:
        return u0, u1
    ax = basis[ci, 0, 0]
    ay = basis[ci, 1, 0]
    bx = basis[ci, 0, 1] * v + basis[ci, 0, 2]
    by = basis[ci, 1, 1] * v + basis[ci, 1, 2]
    ex = px - cx
    ey = py - cy
    g = ex * ay - ey * ax
    h = ex * by - ey * bx
    r2 = rr * rr
    qa = g * g - r2 * (ax * ax + ay * ay)
    if qa <= 1e-12:
        return u0, u1
    qb = 2.0 * (g * h - r2 * (ax * bx + ay * by))
    qc = h * h - r2 * (bx * bx + by * by)
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return 1, 0
    root = math.sqrt(disc)
    lo = (-qb - root) / (2.0 * qa)
    hi = (-qb + root) / (2.0 * qa)
    return max(u0, int(math.floor(lo)) - 1), min(u1, int(math.ceil(hi)) + 1)


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def row_spans(basis, dims, ci, v0, v1, cx, cy, px, py, rr, u0, u1, out, q):
    """:func:`row_span` of every row ``v0 <= v <= v1`` into ``out[v, q]`` (lo, hi;
    lo > hi where the row's rays all miss), the same numbers to the bit: the same
    operations in the same order, with what does not depend on the row computed once
    and the rows in one branch-free loop, which LLVM vectorises (a row's square root
    and two divisions were most of the cost of a proposal's first pass, which
    bounds every row of the region while a sampler's rejected proposal prices a few:
    issue 17)."""
    ax = basis[ci, 0, 0]
    ay = basis[ci, 1, 0]
    ex = px - cx
    ey = py - cy
    g = ex * ay - ey * ax
    r2 = rr * rr
    qa = g * g - r2 * (ax * ax + ay * ay)
    if dims[ci, 3] > 0 or qa <= 1e-12:  # row_span's whole-box cases
        for v in range(v0, v1 + 1):
            out[v, q, 0] = u0
            out[v, q, 1] = u1
        return
    bx1 = basis[ci, 0, 1]
    bx2 = basis[ci, 0, 2]
    by1 = basis[ci, 1, 1]
    by2 = basis[ci, 1, 2]
    for v in range(v0, v1 + 1):
        bx = bx1 * v + bx2
        by = by1 * v + by2
        h = ex * by - ey * bx
        qb = 2.0 * (g * h - r2 * (ax * bx + ay * by))
        qc = h * h - r2 * (bx * bx + by * by)
        disc = qb * qb - 4.0 * qa * qc
        # a negative discriminant's NaN roots are selected away
        root = math.sqrt(disc)
        lo = (-qb - root) / (2.0 * qa)
        hi = (-qb + root) / (2.0 * qa)
        hit = disc >= 0.0
        out[v, q, 0] = max(u0, int(math.floor(lo)) - 1) if hit else 1
        out[v, q, 1] = min(u1, int(math.ceil(hi)) + 1) if hit else 0


@njit(cache=True, inline="always", error_model="numpy")
def _nearest(dx, dy, dz, ox, oy, sz, hs, hmc, r2, so, cz, hb, head, disc):
    """Nearest positive hit of the ray ``d`` from the camera (``o`` = centre - axis foot)
    on the cylinder side (between floor and top), and optionally the top disc and the
    head sphere, ``inf`` on a miss; branch-free (see :func:`row_hits`).

    The loops are bound by the divider, so the reciprocals a part needs share one
    division (1/(x y) times y is 1/x); ``a`` and ``dz`` are floored away from 0, where
    the part they divide is missed anyway (vertical rays miss the side, horizontal
    ones the disc), so that the product never vanishes."""
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    t = np.inf
    if head or disc:
        fa = a if a > 1e-150 else 1e-150
        fz = dz if abs(dz) > 1e-150 else 1e-150
        if head:
            a3 = a + dz * dz
            inv = 1.0 / (fa * a3 * fz)
            ia = a3 * fz * inv
            ia3 = fa * fz * inv
            iz = fa * a3 * inv
            # NaN roots of negative discriminants fail every comparison.
            b3 = b + sz * dz
            e3 = b3 * b3 - a3 * hs
            th = (-b3 - math.sqrt(e3)) * ia3
            t = th if (e3 >= 0.0) & (th > 0.0) else np.inf
        else:
            inv = 1.0 / (fa * fz)
            ia = fz * inv
            iz = fa * inv
        td = hmc * iz
        qx = ox + td * dx
        qy = oy + td * dy
        t = td if (td > 0.0) & (td < t) & (qx * qx + qy * qy <= r2) else t
    else:
        ia = 1.0 / a
    es = b * b - a * so
    ts = (-b - math.sqrt(es)) * ia
    z = cz + ts * dz
    return ts if ((a > 1e-18) & (es >= 0.0) & (ts > 0.0) & (ts < t) & (z >= 0.0)
                  & (z <= hb)) else t


#: How many rows ahead the row loops prefetch the pixels they will read (see
#: :func:`prefetch`): two rows cover the latency of the next one's loads.
PREFETCH_ROWS = 2


@njit(cache=True, inline="always")
def _prefetch_run(i0, n, obs, empty, weight, depth, ids, keep, pcost):
    """Prefetch the pixels ``i0 .. i0 + n - 1`` of the arrays a row loop reads (one
    hint per 64-byte line; ``pcost`` only with ``keep``, the robust loss)."""
    for j in range(0, n, 8):
        i = i0 + j
        prefetch(obs, i)
        prefetch(empty, i)
        prefetch(weight, i)
        prefetch(depth, i)
        if keep:
            prefetch(pcost, i)
    for j in range(0, n, 16):
        prefetch(ids, i0 + j)


@njit(cache=True, inline="always")
def _keep_nearer(zd, zid, q, t, k):
    old = zd[q]
    nearer = t < old
    zd[q] = t if nearer else old
    zid[q] = k if nearer else zid[q]


@njit(cache=True, **NO_REFCOUNT)
def _fill_empty(zd, zid, o, n):
    """``zd[o:o + n] = inf``, ``zid[o:o + n] = -1``: a vectorised fill (see
    :func:`row_hits` for the flags; a fill inlined with signed indices costs ten
    times more)."""
    b0 = np.uint64(o)
    for j in range(np.uint64(n)):
        zd[b0 + j] = np.inf
        zid[b0 + j] = -1


@njit(cache=True, inline="always")
def row_parts(row_planes, ci, v, cx, cy, cz, px, py, r, hb, rh):
    """Whether the rays of row ``v`` of undistorted camera ``ci`` (centre (cx, cy, cz))
    can meet the head, the top disc and the side of the person at (px, py) (body
    radius ``r``, body height ``hb``, head radius ``rh``): the row's rays lie in one
    plane through the camera centre (unit normal ``row_planes[ci, v]``), and a part
    whose centre is farther from it than its radius (with a safety margin) is missed
    by the whole row.  All True where the row has no plane (a zero normal).

    Parameters
    ----------
    row_planes : np.ndarray
        (C, H, 3) each row's plane normal, zero where none.
    ci, v : int
        Camera and row.
    cx, cy, cz : float
        The camera's centre.
    px, py, r, hb, rh : float
        The person's position and shape.

    Returns
    -------
    tuple of bool
        ``(head, disc, side)``.
    """
    head = True
    disc = True
    side = True
    nx = row_planes[ci, v, 0]
    ny = row_planes[ci, v, 1]
    sn = row_planes[ci, v, 2]
    if nx != 0.0 or ny != 0.0 or sn != 0.0:
        # signed distances to the plane of the head centre, the disc centre and the
        # foot of the axis
        base = nx * (px - cx) + ny * (py - cy)
        dh = base + sn * (hb + rh - cz)
        dd = base + sn * (hb - cz)
        df = base - sn * cz
        slack = 1e-6 + 1e-6 * (abs(base) + abs(cz))
        head = abs(dh) <= rh + slack
        disc = abs(dd) <= r + slack
        side = (abs(dd) <= r + slack or abs(df) <= r + slack
                or (dd > 0.0) != (df > 0.0))
    return head, disc, side


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def row_hits(ray_xyz, basis, row_planes, dims, ci, v, u0, n, cx, cy, cz, px, py, r, hb, rh, k,
             zd, zid, o, tmp):
    """Z-buffer person ``k`` at (px, py) into ``zd``/``zid`` over the ``n`` pixels of
    row ``v`` of camera ``ci`` from column ``u0``, column ``u0 + j`` going to
    ``zd[o + j]``; ties keep what is already there.  ``tmp``: scratch of at least
    ``n + 8``.

    The same surfaces as :func:`ray_hit`, but every part's intersection is computed
    and the nearest kept with selects instead of branches, so LLVM vectorises the loop
    (4 pixels per instruction with AVX2), several times faster than the early-exit
    scalar test.  An undistorted camera's ray is ``basis [u, v, 1]``, computed rather
    than loaded: the loop then touches no memory but the row buffer, where loading
    three float64 rays per pixel made it memory-bound.  Distorted cameras load
    ``ray_xyz`` (3, P), the rays by component so that loads stay contiguous.

    The rays of an undistorted row all lie in one plane through the camera centre,
    so a part the plane misses (by a safety margin) is skipped for the whole row:
    most rows see no head, whose sphere is the dearest test.

    Compiled apart, with ``error_model="numpy"`` because Python's error model puts a
    zero-division branch on every division, which blocks vectorisation, and with
    ``_nrt=False``: inlined, numba wraps every call in atomic reference-count updates
    of its array arguments (its pruning pass gives up around loops), which cost more
    than the pixels of a typical span; nothing here allocates.  No fastmath: the
    vector body and the scalar remainder must round identically, since a pixel can
    land in either depending on where a span starts, and the incremental update must
    reproduce the full render bit for bit.  float64 throughout: float32 was 5 %
    faster overall but misplaced grazing silhouette pixels by up to 9 cm.  Unsigned
    indices avoid numba's negative-index wraparound, which would turn the loads into
    gathers.
    """
    ox = cx - px
    oy = cy - py
    oo = ox * ox + oy * oy
    sz = cz - (hb + rh)
    hs = oo + sz * sz - rh * rh
    hmc = hb - cz
    r2 = r * r
    so = oo - r2
    computed = dims[ci, 3] == 0
    ax = basis[ci, 0, 0]
    ay = basis[ci, 1, 0]
    az = basis[ci, 2, 0]
    bx = basis[ci, 0, 1] * v + basis[ci, 0, 2]
    by = basis[ci, 1, 1] * v + basis[ci, 1, 2]
    bz = basis[ci, 2, 1] * v + basis[ci, 2, 2]
    head = True
    disc = True
    side = True
    if computed:
        head, disc, side = row_parts(row_planes, ci, v, cx, cy, cz, px, py, r, hb, rh)
    b0 = np.uint64(o)
    if not computed:
        s = np.uint64(dims[ci, 0] + v * dims[ci, 1] + u0)
        for j in range(np.uint64(n)):
            t = _nearest(ray_xyz[0, s + j], ray_xyz[1, s + j], ray_xyz[2, s + j], ox, oy, sz,
                         hs, hmc, r2, so, cz, hb, True, True)
            _keep_nearer(zd, zid, b0 + j, t, k)
        return
    if not (head or disc or side):
        return
    # One loop per combination of parts with literal flags, so that each compiles to
    # its own vector loop (a flag tested inside one loop is if-converted, and every
    # part computed anyway).  The loops run to a multiple of 8 pixels into ``tmp``
    # (extra lanes are discarded) so that no span ends in the slow scalar remainder
    # of a vector loop: spans are only a few dozen pixels long.
    u = np.int64(u0)
    npad = np.uint64((n + 7) // 8 * 8)
    if head:
        for j in range(npad):
            uf = np.float64(u + np.int64(j))
            tmp[j] = _nearest(ax * uf + bx, ay * uf + by, az * uf + bz, ox, oy, sz, hs, hmc, r2,
                              so, cz, hb, True, True)
    elif disc:
        for j in range(npad):
            uf = np.float64(u + np.int64(j))
            tmp[j] = _nearest(ax * uf + bx, ay * uf + by, az * uf + bz, ox, oy, sz, hs, hmc, r2,
                              so, cz, hb, False, True)
    else:
        for j in range(npad):
            uf = np.float64(u + np.int64(j))
            tmp[j] = _nearest(ax * uf + bx, ay * uf + by, az * uf + bz, ox, oy, sz, hs, hmc, r2,
                              so, cz, hb, False, False)
    for j in range(np.uint64(n)):
        _keep_nearer(zd, zid, b0 + j, tmp[j], k)


@njit(cache=True, fastmath=_COST_MATH, error_model="numpy", **NO_REFCOUNT)
def _finish(zd, zid, o, n, i0, obs, empty, weight, keep, log_kappa, ecost, depth, ids, pcost):
    """Write ``n`` pixels from flat index ``i0`` from the row z-buffer ``zd[o:]``, and
    put in ``zd[o:]``, in their place, their costs relative to the empty scene (summed
    by :func:`ordered_sum`); with ``keep`` (robust loss) each pixel's cost also goes to
    ``pcost`` (``ecost`` the empty scene's).  Pixels nobody covers get the empty scene.
    Branch-free (every pixel's cost is computed, then selected; ``keep`` is the same for
    the whole loop, which LLVM splits in two), so it vectorises.

    The sum is not taken here: with reassociation allowed (the pixel costs' flags) LLVM
    vectorises a reduction in an order of its choosing, and the choice changed with
    the kernel this one was inlined into, freshly compiled or loaded from numba's
    cache: the serial and the threaded full render then differed in the last bit of
    the robust cost (issue 17)."""
    s = np.uint64(i0)
    b0 = np.uint64(o)
    for j in range(np.uint64(n)):
        i = s + j
        t = zd[b0 + j]
        e = empty[i]
        hit = t < e
        depth[i] = t if hit else e
        ids[i] = np.int32(zid[b0 + j]) if hit else np.int32(-1)
        w = weight[i]
        y = obs[i]
        if keep:
            c = robust_cost(0.5 * w * (y - t) * (y - t), log_kappa)
            c = c if hit & (w > 0.0) else ecost[i]
            pcost[i] = c
            zd[b0 + j] = c - ecost[i]
        else:
            c = 0.5 * w * ((y - t) * (y - t) - (y - e) * (y - e))
            zd[b0 + j] = c if hit & (w > 0.0) else 0.0


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def ordered_sum(x, o, n):
    """``x[o:o + n].sum()`` in an order fixed by the code, not by the compiler: eight
    running sums, lane ``q`` taking the elements ``o + q + 8 i`` (the leftover ones,
    in order, into lane 0), combined pairwise.  Without fastmath flags LLVM may not
    reassociate, so every kernel, however compiled, adds in this order; the eight
    independent lanes still go into vector adds (SLP).

    Parameters
    ----------
    x : np.ndarray
        (N,) float64 values.
    o, n : int
        The first index and the number of values summed.

    Returns
    -------
    float
        The sum.
    """
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    s6 = 0.0
    s7 = 0.0
    b0 = np.uint64(o)
    full = np.uint64(n // 8)
    for q in range(full):
        j = b0 + np.uint64(8) * q
        s0 += x[j]
        s1 += x[j + np.uint64(1)]
        s2 += x[j + np.uint64(2)]
        s3 += x[j + np.uint64(3)]
        s4 += x[j + np.uint64(4)]
        s5 += x[j + np.uint64(5)]
        s6 += x[j + np.uint64(6)]
        s7 += x[j + np.uint64(7)]
    for j in range(b0 + np.uint64(8) * full, b0 + np.uint64(n)):
        s0 += x[j]
    return ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))


@njit(cache=True, **NO_REFCOUNT)
def _clean(i0, n, empty, ecost, depth, ids, pcost):
    """Put the empty scene back on the pixels of ``i0 .. i0 + n - 1`` that show a person
    (every other pixel already holds it: a pixel with id -1 has the empty depth)."""
    for i in range(i0, i0 + n):
        if ids[i] >= 0:
            depth[i] = empty[i]
            ids[i] = -1
            pcost[i] = ecost[i]


#: Blocks of rows a full render is split into for the threads (see :func:`render`); a
#: constant, so that the work done per block, hence every figure, is independent of
#: the number of threads.
ROW_BLOCKS = 64


@njit(cache=True, error_model="numpy", nogil=True)
def _render_block(first, last, ray_xyz, basis, row_planes, centers, dims, positions, shapes,
                  active, bboxes, obs, empty, weight, keep, log_kappa, ecost, depth, ids, pcost,
                  drawn_rows, seg_cost, seg_n):
    """Render the rows ``first <= g < last`` (numbered over all cameras, see
    :func:`render`): each segment's cost into ``seg_cost[g]``, their number into
    ``seg_n[g]``."""
    m = positions.shape[0]
    zd = np.empty(dims[:, 1].max())
    zid = np.empty(dims[:, 1].max(), dtype=np.int64)
    tmp = np.empty(dims[:, 1].max() + 8)
    spans = np.empty((m, 3), dtype=np.int64)
    order = np.empty(m, dtype=np.int64)
    segs = np.empty((m, 2), dtype=np.int64)
    seen = np.empty(m, dtype=np.int64)
    base = 0
    for ci in range(dims.shape[0]):
        off = dims[ci, 0]
        width = dims[ci, 1]
        cx = centers[ci, 0]
        cy = centers[ci, 1]
        cz = centers[ci, 2]
        n_seen = 0
        for k in range(m):
            if active[k] and bboxes[ci, k, 0] <= bboxes[ci, k, 1]:
                seen[n_seen] = k
                n_seen += 1
        for v in range(max(first - base, 0), min(last - base, dims[ci, 2])):
            g = base + v
            seg_n[g] = 0
            row = off + v * width
            # This row's spans in slot order (the drawing order, so that ties go to the
            # lower slot), and ``order`` sorting them by first column (insertion sort:
            # a handful) to merge them into segments.
            ns = 0
            for q in range(n_seen):
                k = seen[q]
                if bboxes[ci, k, 2] <= v <= bboxes[ci, k, 3]:
                    lo, hi = row_span(basis, dims, ci, v, cx, cy, positions[k, 0],
                                      positions[k, 1], max(shapes[k, 0], shapes[k, 2]),
                                      bboxes[ci, k, 0], bboxes[ci, k, 1])
                    if lo <= hi:
                        spans[ns, 0] = lo
                        spans[ns, 1] = hi
                        spans[ns, 2] = k
                        q2 = ns
                        while q2 > 0 and spans[order[q2 - 1], 0] > lo:
                            order[q2] = order[q2 - 1]
                            q2 -= 1
                        order[q2] = ns
                        ns += 1
            olo = drawn_rows[ci, v, 0]
            ohi = drawn_rows[ci, v, 1]
            if ns == 0:
                if olo <= ohi:
                    _clean(row + olo, ohi - olo + 1, empty, ecost, depth, ids, pcost)
                drawn_rows[ci, v, 0] = 1
                drawn_rows[ci, v, 1] = 0
                continue
            nseg = 0
            for q in range(ns):
                lo = spans[order[q], 0]
                hi = spans[order[q], 1]
                if nseg > 0 and lo <= segs[nseg - 1, 1] + 1:
                    segs[nseg - 1, 1] = max(segs[nseg - 1, 1], hi)
                else:
                    segs[nseg, 0] = lo
                    segs[nseg, 1] = hi
                    nseg += 1
            rlo = segs[0, 0]
            for g_ in range(nseg):
                _fill_empty(zd, zid, segs[g_, 0] - rlo, segs[g_, 1] - segs[g_, 0] + 1)
            for q in range(ns):
                lo = spans[q, 0]
                k = spans[q, 2]
                row_hits(ray_xyz, basis, row_planes, dims, ci, v, lo, spans[q, 1] - lo + 1, cx, cy,
                         cz, positions[k, 0], positions[k, 1], shapes[k, 0], shapes[k, 1],
                         shapes[k, 2], k, zd, zid, lo - rlo, tmp)
            seg_n[g] = nseg
            prev = olo
            for g_ in range(nseg):
                lo = segs[g_, 0]
                hi = segs[g_, 1]
                # the old range's pixels before this segment
                if prev <= min(ohi, lo - 1):
                    _clean(row + prev, min(ohi, lo - 1) - prev + 1, empty, ecost, depth, ids,
                           pcost)
                prev = max(prev, hi + 1)
                _finish(zd, zid, lo - rlo, hi - lo + 1, row + lo, obs, empty, weight, keep,
                        log_kappa, ecost, depth, ids, pcost)
                seg_cost[g, g_] = ordered_sum(zd, lo - rlo, hi - lo + 1)
            if prev <= ohi:
                _clean(row + prev, ohi - prev + 1, empty, ecost, depth, ids, pcost)
            drawn_rows[ci, v, 0] = rlo
            drawn_rows[ci, v, 1] = segs[nseg - 1, 1]
        base += dims[ci, 2]


@njit(cache=True)
def _segment_buffers(dims, positions):
    """Per-row segment costs and counts of a full render, and its number of blocks
    (see :func:`render`)."""
    n_rows = 0
    for ci in range(dims.shape[0]):
        n_rows += dims[ci, 2]
    seg_cost = np.empty((n_rows, max(positions.shape[0], 1)))
    seg_n = np.empty(n_rows, dtype=np.int64)
    return seg_cost, seg_n, min(ROW_BLOCKS, n_rows)


@njit(cache=True)
def _segments_total(seg_cost, seg_n):
    """The segments' costs summed in camera, row, segment order (a serial loop's)."""
    total = 0.0
    for g in range(seg_n.shape[0]):
        for q in range(seg_n[g]):
            total += seg_cost[g, q]
    return total


@njit(cache=True, error_model="numpy", parallel=True, nogil=True)
def render(ray_xyz, basis, row_planes, centers, dims, positions, shapes, active, bboxes, obs,
           empty, weight, loss, kappa, ecost, depth, ids, pcost, drawn_rows):
    """Z-buffer all active people into ``depth``/``ids`` and return the negative
    log-likelihood relative to the empty scene.

    ``drawn_rows`` (C, max height, 2) holds, per row, an inclusive column range outside
    which the buffers hold the empty scene (``empty``, -1; lo > hi: the whole row).
    Each row is redrawn where its people's ray bands are (merged into disjoint
    segments), the pixels of its old range outside those that show a person are
    reset, and the range becomes the segments' hull: nothing is cleared twice and the
    untouched bulk of the image is never visited.  In a segment every person's hits
    on its band go into a row-sized z-buffer (vectorised, :func:`row_hits`), then each
    pixel is finalised once, with one pixel cost, whoever ends up in front: the
    nearest person, the lower slot on a tie, the empty scene unless a person is
    strictly nearer.  ``pcost`` (the cost of each drawn pixel) and ``ecost`` (the
    empty scene's, :func:`empty_costs`) are only kept for the robust loss, whose
    pixel cost is dear; the Gaussian one is recomputed.

    Every core (issue 17): rows are independent (each has its own z-buffer, range and
    pixels), so the rows, numbered over all cameras, are dealt in runs of consecutive
    rows to :data:`ROW_BLOCKS` blocks that run on numba's threads
    (:func:`_render_block`).  Each segment's cost is kept apart and the costs are
    summed afterwards in camera, row, segment order, the order of a serial loop: the
    result is the same bit for bit whatever the number of threads.

    Call it from Python only; a kernel calls :func:`render_serial`.  Numba cannot
    cache a kernel that calls a parallel one: loaded from the cache, the caller
    crashes the process (numba issues 4807 and 8578; a moving-rig pf run died so).
    ``tests/test_threads.py`` checks that no cached kernel of the package does."""
    keep = loss != LOSS_GAUSSIAN
    log_kappa = math.log(kappa) if keep else 0.0
    seg_cost, seg_n, nblocks = _segment_buffers(dims, positions)
    n_rows = seg_n.shape[0]
    for block in prange(nblocks):
        _render_block(block * n_rows // nblocks, (block + 1) * n_rows // nblocks, ray_xyz,
                      basis, row_planes, centers, dims, positions, shapes, active, bboxes, obs,
                      empty, weight, keep, log_kappa, ecost, depth, ids, pcost, drawn_rows,
                      seg_cost, seg_n)
    return _segments_total(seg_cost, seg_n)


@njit(cache=True, error_model="numpy", nogil=True)
def render_serial(ray_xyz, basis, row_planes, centers, dims, positions, shapes, active, bboxes,
                  obs, empty, weight, loss, kappa, ecost, depth, ids, pcost, drawn_rows):
    """:func:`render` on the calling thread, for calls from other kernels (see
    :func:`render`): every row in one block, which gives the same result to the bit
    (a row's pixels and segment costs depend on that row alone, and the costs are
    summed in the same order)."""
    keep = loss != LOSS_GAUSSIAN
    log_kappa = math.log(kappa) if keep else 0.0
    seg_cost, seg_n, _ = _segment_buffers(dims, positions)
    _render_block(0, seg_n.shape[0], ray_xyz, basis, row_planes, centers, dims, positions,
                  shapes, active, bboxes, obs, empty, weight, keep, log_kappa, ecost, depth,
                  ids, pcost, drawn_rows, seg_cost, seg_n)
    return _segments_total(seg_cost, seg_n)


@njit(cache=True, nogil=True)
def owned_pixels(ids, weight, dims, bboxes, active, out):
    """Per camera and slot, the measured pixels (weight > 0) whose nearest surface the
    slot is, into ``out`` (C, m): how much of each person each camera actually sees.
    Only each person's boxes are visited."""
    out[:] = 0
    for ci in range(dims.shape[0]):
        off = dims[ci, 0]
        width = dims[ci, 1]
        for k in range(active.shape[0]):
            if not active[k] or bboxes[ci, k, 0] > bboxes[ci, k, 1]:
                continue
            for v in range(bboxes[ci, k, 2], bboxes[ci, k, 3] + 1):
                row = off + v * width
                for u in range(bboxes[ci, k, 0], bboxes[ci, k, 1] + 1):
                    if ids[row + u] == k and weight[row + u] > 0.0:
                        out[ci, k] += 1


@njit(cache=True)
def _alone_counts(ray_xyz, basis, row_planes, centers, dims, positions, shapes, bboxes, weight,
                  empty, against_empty, k, out, zd, zid, tmp):
    """Per camera, the measured pixels (weight > 0) person ``k`` would cover with
    nobody else there into ``out`` (C,): its hits from :func:`row_hits` over its
    boxes' row spans, as every render draws them; with ``against_empty`` only those
    strictly nearer than the empty scene ``empty``, the pixels :func:`render` would
    give it (the same rule as :func:`_finish`)."""
    px = positions[k, 0]
    py = positions[k, 1]
    for ci in range(dims.shape[0]):
        out[ci] = 0
        if bboxes[ci, k, 0] > bboxes[ci, k, 1]:
            continue
        off = dims[ci, 0]
        width = dims[ci, 1]
        for v in range(bboxes[ci, k, 2], bboxes[ci, k, 3] + 1):
            lo, hi = row_span(basis, dims, ci, v, centers[ci, 0], centers[ci, 1], px, py,
                              max(shapes[k, 0], shapes[k, 2]), bboxes[ci, k, 0],
                              bboxes[ci, k, 1])
            if lo > hi:
                continue
            _fill_empty(zd, zid, 0, hi - lo + 1)
            row_hits(ray_xyz, basis, row_planes, dims, ci, v, lo, hi - lo + 1, centers[ci, 0],
                     centers[ci, 1], centers[ci, 2], px, py, shapes[k, 0], shapes[k, 1],
                     shapes[k, 2], k, zd, zid, 0, tmp)
            row = off + v * width + lo
            for j in range(hi - lo + 1):
                bound = empty[row + j] if against_empty else np.inf
                if zd[j] < bound and weight[row + j] > 0.0:
                    out[ci] += 1


@njit(cache=True, nogil=True)
def silhouette_pixels(ray_xyz, basis, row_planes, centers, dims, positions, shapes, bboxes,
                      weight, k, out):
    """Per camera, the measured pixels (weight > 0) that person ``k`` would cover with
    nobody else there, into ``out`` (C,): what :func:`owned_pixels` would count if no
    one hid them (hits from :func:`row_hits`, as everywhere)."""
    maxw = dims[:, 1].max()
    _alone_counts(ray_xyz, basis, row_planes, centers, dims, positions, shapes, bboxes, weight,
                  weight, False, k, out, np.empty(maxw), np.empty(maxw, dtype=np.int64),
                  np.empty(maxw + 8))


@njit(cache=True)
def drawn_alone_pixels(ray_xyz, basis, row_planes, centers, dims, positions, shapes, active,
                       bboxes, empty, weight, out):
    """Per camera and slot, the measured pixels each active slot would be drawn on were
    it alone in the scene, into ``out`` (C, m): the pixels whose id :func:`render` of
    that slot alone would set, the empty scene hiding what lies behind it (0 for
    inactive slots).  No buffer is touched: the committed scene stays as it is."""
    maxw = dims[:, 1].max()
    zd = np.empty(maxw)
    zid = np.empty(maxw, dtype=np.int64)
    tmp = np.empty(maxw + 8)
    row = np.empty(dims.shape[0], dtype=np.int64)
    for k in range(active.shape[0]):
        if not active[k]:
            out[:, k] = 0
            continue
        _alone_counts(ray_xyz, basis, row_planes, centers, dims, positions, shapes, bboxes,
                      weight, empty, True, k, row, zd, zid, tmp)
        out[:, k] = row


@njit(cache=True, fastmath=_COST_MATH)
def empty_cost(obs, empty, weight, loss, kappa):
    """Negative log-likelihood of the empty scene over all pixels (once per frame)."""
    total = 0.0
    for i in range(obs.shape[0]):
        if weight[i] > 0.0:
            total += pixel_cost(obs[i] - empty[i], weight[i], loss, kappa)
    return total


@njit(cache=True, fastmath=_COST_MATH)
def empty_costs(obs, empty, weight, loss, kappa, out):
    """Per-pixel cost of the empty scene into ``out`` (0 where the weight is 0); returns
    their sum, the same number as :func:`empty_cost`."""
    total = 0.0
    for i in range(obs.shape[0]):
        out[i] = 0.0
        if weight[i] > 0.0:
            out[i] = pixel_cost(obs[i] - empty[i], weight[i], loss, kappa)
            total += out[i]
    return total


@njit(cache=True)
def clear(empty, ecost, depth, ids, pcost, drawn_rows):
    """Every pixel to the empty scene (new buffers, or the empty scene changed)."""
    depth[:] = empty
    ids[:] = -1
    pcost[:] = ecost
    drawn_rows[:, :, 0] = 1
    drawn_rows[:, :, 1] = 0


@njit(cache=True, error_model="numpy")
def render_cost(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, active,
                bboxes, obs, empty, weight, loss, kappa, ecost, depth, ids, pcost, drawn_rows):
    """One full likelihood evaluation: boxes, z-buffer and cost, on the calling thread
    (:func:`render_serial`, so that kernels can call it; from Python,
    :meth:`~bayestrack.render.pack.SceneRenderer.set_people` runs the rows on every
    core)."""
    compute_bboxes(proj, dims, positions, shapes, active, bboxes)
    return render_serial(ray_xyz, basis, row_planes, centers, dims, positions, shapes, active,
                         bboxes, obs, empty, weight, loss, kappa, ecost, depth, ids, pcost,
                         drawn_rows)


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def _lost_pixels(zd, n, i0, depth, ids, c0, c1, changed_flag, moved):
    """First and last ``j < n`` where a changed person owned pixel ``i0 + j`` and its
    new hit ``zd[j]`` is not nearer than the committed depth (``n, -1`` if none):
    the only pixels where the others must be drawn again.  ``moved[j]``: whether a
    changed person owned the pixel, i.e. whether its id is ``c0`` or ``c1`` (the
    changed slots when at most two change, ``c1 = c0`` for one) or, with ``c0 = -2``
    (more than two), whether ``changed_flag`` (by id + 1) says so.  Branch-free
    min/max and unsigned indices (a signed one costs a wraparound branch per load),
    so it vectorises; the table's lookup (a gather per pixel) does not, so the one
    or two changed people of every sampler's moves are compared instead (the pixels
    2x faster alone, one-person incremental updates 1.04x, issue 17)."""
    lo = n
    hi = -1
    s = np.uint64(i0)
    if c0 == -2:
        for j in range(np.uint64(n)):
            i = s + j
            mv = changed_flag[np.uint64(ids[i] + 1)]
            moved[j] = mv
            lost = (mv != 0) & (not zd[j] < depth[i])
            jj = np.int64(j)
            lo = min(lo, jj if lost else n)
            hi = max(hi, jj if lost else -1)
        return lo, hi
    a = np.int32(c0)
    b = np.int32(c1)
    for j in range(np.uint64(n)):
        i = s + j
        own = ids[i]
        mv = (own == a) | (own == b)
        moved[j] = np.int64(mv)
        lost = mv & (not zd[j] < depth[i])
        jj = np.int64(j)
        lo = min(lo, jj if lost else n)
        hi = max(hi, jj if lost else -1)
    return lo, hi


@njit(cache=True, inline="always")
def _settled_pixel(best, bid, w, wi, d, o, e, lost):
    """The proposed depth and owner of one pixel (see :func:`_settle`): the
    changed people's new hit ``best``/``bid`` where it is nearer than the committed
    ``d``/``o``; where a changed person lost the pixel, the nearest of that hit, the
    others' ``w``/``wi`` and the empty scene ``e``; else what is committed.  Selects
    only, so the loops calling it vectorise."""
    # the lower slot wins a tie, as in the full render's merge order
    take = (w < best) | ((w == best) & (wi < bid))
    alt = w if take else best
    alt_id = wi if take else bid
    show = alt < e
    alt = alt if show else e
    alt_id = alt_id if show else -1
    nearer = best < d
    nd = best if nearer else (alt if lost else d)
    nid = bid if nearer else (alt_id if lost else o)
    return nd, nid


@njit(cache=True, fastmath=_COST_MATH, error_model="numpy", **NO_REFCOUNT)
def _settle(zd, zid, wd, wid, n, i0, obs, empty, weight, keep, log_kappa, depth, ids, pcost,
            moved, sdepth, sids, spcost, c0, tmp):
    """The proposed depth and owner of pixels ``i0 .. i0 + n - 1`` into ``sdepth``/
    ``sids`` from ``c0`` on (the proposal's pixels are stored one after another, see
    :func:`propose`), and their change of cost, from the changed people's new hits
    ``zd``/``zid`` and, where a changed person lost the pixel (see
    :func:`_lost_pixels`), the others' ``wd``/``wid``.  With ``keep`` (robust loss)
    each pixel's proposed cost also goes to ``spcost`` and the change is relative to
    the committed ``pcost``; otherwise the Gaussian change is computed from the
    depths.  Branch-free (selects, garbage in ``wd`` outside the lost pixels is never
    selected; ``moved`` from :func:`_lost_pixels`, since a table lookup here stops
    vectorisation; ``keep`` is the same for the whole loop, which LLVM splits in two)
    so it vectorises; the Gaussian change is summed in an order LLVM chooses; the
    robust one is left to :func:`_settle_sum` (0 is returned), in the same order.

    The robust cost is dear (two polynomials and a division, most of an update's
    time) and a third of the pixels visited do not change (occluded, or beside the
    silhouette): their costs are not computed.  The pixels that change are gathered
    (``zd``, ``wd``, ``tmp`` and ``zid`` hold their observation, depth, weight and
    column once the row is settled) and priced by one vector loop, with the same
    expression as :func:`_finish`, so each pixel's cost is the full render's to the
    bit (an RJMCMC-like stream at the mode 1.1x faster, robust one-person updates
    1.03x, issue 17)."""
    total = 0.0
    s = np.uint64(i0)
    b0 = np.uint64(c0)
    if keep:
        for j in range(np.uint64(n)):
            i = s + j
            nd, nid = _settled_pixel(zd[j], zid[j], wd[j], wid[j], depth[i], ids[i], empty[i],
                                     moved[j] != 0)
            sdepth[b0 + j] = nd
            sids[b0 + j] = nid
            spcost[b0 + j] = pcost[i]
        # the changed pixels, one after another (every pixel is written, the count
        # grows only on a changed one: no branch)
        m = np.uint64(0)
        for j in range(np.uint64(n)):
            i = s + j
            nd = sdepth[b0 + j]
            wt = weight[i]
            zd[m] = obs[i]
            wd[m] = nd
            tmp[m] = wt
            zid[m] = np.int64(j)
            m += np.uint64((wt > 0.0) & (nd != depth[i]))
        for q in range(m):
            y = zd[q]
            nd = wd[q]
            zd[q] = robust_cost(0.5 * tmp[q] * (y - nd) * (y - nd), log_kappa)
        for q in range(m):
            spcost[b0 + np.uint64(zid[q])] = zd[q]
        return 0.0
    for j in range(np.uint64(n)):
        i = s + j
        d = depth[i]
        nd, nid = _settled_pixel(zd[j], zid[j], wd[j], wid[j], d, ids[i], empty[i],
                                 moved[j] != 0)
        sdepth[b0 + j] = nd
        sids[b0 + j] = nid
        wt = weight[i]
        y = obs[i]
        changed = (wt > 0.0) & (nd != d)
        c = 0.5 * wt * ((y - nd) * (y - nd) - (y - d) * (y - d))
        total += c if changed else 0.0
    return total


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def _settle_sum(spcost, pcost, c0, i0, n):
    """The change of the robust cost of a row's pixels settled by :func:`_settle`, the
    sum of ``spcost[c0 + j] - pcost[i0 + j]`` over ``j < n`` (0 where a pixel does not
    change), in the order of the single loop that priced and summed them before
    (LLVM's vector reduction there, kept so that every change is the same to the
    bit): from 12 pixels on, four lanes, lane ``q`` taking ``j = q + 4 i`` below the
    last multiple of four, combined ``(l0 + l2) + (l1 + l3)``, then the rest in
    order; fewer pixels in order.  No fastmath flags, and called from a kernel
    without them (inlined into one with them, LLVM reassociates it), so LLVM keeps
    this order."""
    s = np.uint64(i0)
    b0 = np.uint64(c0)
    if n < 12:
        total = 0.0
        for j in range(np.uint64(n)):
            total += spcost[b0 + j] - pcost[s + j]
        return total
    l0 = 0.0
    l1 = 0.0
    l2 = 0.0
    l3 = 0.0
    full = np.uint64(n // 4)
    for q in range(full):
        j = np.uint64(4) * q
        l0 += spcost[b0 + j] - pcost[s + j]
        l1 += spcost[b0 + j + np.uint64(1)] - pcost[s + j + np.uint64(1)]
        l2 += spcost[b0 + j + np.uint64(2)] - pcost[s + j + np.uint64(2)]
        l3 += spcost[b0 + j + np.uint64(3)] - pcost[s + j + np.uint64(3)]
    total = (l0 + l2) + (l1 + l3)
    for j in range(np.uint64(4) * full, np.uint64(n)):
        total += spcost[b0 + j] - pcost[s + j]
    return total


@njit(cache=True, inline="always")
def grow_region(region, box):
    """Grow the pixel rectangle ``region`` to contain ``box`` (both u0, u1, v0, v1;
    an empty box, u0 > u1, leaves it as it is)."""
    if box[0] <= box[1]:
        region[0] = min(region[0], box[0])
        region[1] = max(region[1], box[1])
        region[2] = min(region[2], box[2])
        region[3] = max(region[3], box[3])


@njit(cache=True, **NO_REFCOUNT)
def boxes_meeting(bboxes, ci, active, skip, region, out):
    """Fill ``out`` with the active slots not in ``skip`` (a mask) whose box in camera
    ``ci`` meets ``region``: the only people who can show through where a changed
    person used to be.  Returns how many."""
    n = 0
    for k in range(active.shape[0]):
        if skip[k] or not active[k] or bboxes[ci, k, 0] > bboxes[ci, k, 1]:
            continue
        if (bboxes[ci, k, 1] < region[0] or bboxes[ci, k, 0] > region[1]
                or bboxes[ci, k, 3] < region[2] or bboxes[ci, k, 2] > region[3]):
            continue
        out[n] = k
        n += 1
    return n


@njit(cache=True, fastmath=_COST_MATH, error_model="numpy", **NO_REFCOUNT)
def _lowest_change(n, i0, obs, weight, depth):
    """A lower bound of the change of the Gaussian cost of pixels ``i0 .. i0 + n - 1``
    whatever is drawn there: no pixel can cost less than a perfect fit, 0, so the
    change is at least minus their committed cost (recomputed from ``depth``).  The
    robust loss's bound is :func:`row_sums_bound`."""
    total = 0.0
    s = np.uint64(i0)
    for j in range(np.uint64(n)):
        i = s + j
        w = weight[i]
        r = obs[i] - depth[i]
        c = -0.5 * w * r * r
        total += c if w > 0.0 else 0.0
    return total


@njit(cache=True, fastmath=_COST_MATH, error_model="numpy", **NO_REFCOUNT)
def _lowest_robust_change(n, i0, pcost, lowest):
    """A lower bound of the change of the robust cost of pixels ``i0 .. i0 + n - 1``
    whatever is drawn there, summed pixel by pixel: no pixel can cost less than a
    perfect fit, ``lowest``, than its committed cost ``pcost``.  A pixel left out of
    the likelihood (weight 0) never changes and holds cost 0, so its term
    ``lowest - 0 < 0`` is a (by at most ``kappa``) looser bound of its change 0, and
    the weights need not be read.  :func:`row_sums_bound` reads the same sum from a
    row's prefix sums where they are current."""
    total = 0.0
    s = np.uint64(i0)
    for j in range(np.uint64(n)):
        total += lowest - pcost[s + j]
    return total


#: A row's prefix sums are brought up to date for a span only when that sums at
#: most this many times the span's pixels (see :func:`row_sums_bound`).
ROW_SUM_REUSE = 2

#: Rounding allowance of the difference of two prefix sums of a row (see
#: :func:`row_sums_bound`), per squared pixel of the prefix and unit of the largest
#: pixel cost: a sum of k terms added in order is off by at most (k - 1) u times the
#: terms' absolute sum (u = 2**-53, Higham's bound), at most k u times the largest;
#: a difference of two such sums by twice that plus a rounding.  3.4e-16 > 3u.
ROW_SUM_ALLOWANCE = 3.4e-16


#: Pixels per block of a row's prefix sums (see :func:`row_prefix`).
ROW_SUM_BLOCK = 8


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def row_prefix(pcost, row, upto, row_sums, flag, base):
    """Bring the prefix sums of a row's committed robust costs (first pixel
    ``pcost[row]``) up to date to ``upto`` pixels: ``row_sums[base + j]`` is the sum
    of the row's first ``j`` pixels and ``row_sums[flag]`` says how many pixels are
    summed by current entries (``j <= row_sums[flag]``; see :func:`row_sums_size`);
    only the entries from the block of ``row_sums[flag]`` to ``upto`` are computed.
    The pixels are added by blocks of
    :data:`ROW_SUM_BLOCK`: an entry is its block's first entry plus the block's
    pixels before it added in column order, and a block's first entry the previous
    one's plus that block's sum, so the dependent chain of additions is one per
    block, not one per pixel (a commit's rows are summed again from their first
    changed cost, in burn-in every few proposals).  Each entry is then a fixed
    function of the row's costs, the same to the bit whatever the history of
    commits (the pixels before ``out[0]`` have not changed since their entries were
    computed).  No fastmath flags: the order is the code's."""
    c = np.int64(row_sums[flag])
    if c >= upto:
        return
    row_sums[base] = 0.0
    j = c // ROW_SUM_BLOCK * ROW_SUM_BLOCK
    first = row_sums[base + j]
    s = np.uint64(row)
    b = np.uint64(base + 1)
    while j < upto:
        end = min(j + ROW_SUM_BLOCK, upto)
        part = 0.0
        for i in range(np.uint64(j), np.uint64(end)):
            part += pcost[s + i]
            row_sums[b + i] = first + part
        first = first + part
        j = end
    row_sums[flag] = upto


def row_sums_size(dims) -> int:
    """The length of a renderer's ``row_sums`` (zeros: every row out of date) for the
    cameras ``dims``: with H and W the largest height and width, first each row's
    count of current entries (camera ``ci``, row ``v`` at ``ci H + v``: together,
    so that :func:`stale_rows` writes a few cache lines and a proposal's rows read
    neighbouring ones), then each row's ``W + 1`` prefix sums from ``C H + (ci H +
    v) (W + 1)`` (see :func:`row_prefix`)."""
    C, H, W = len(dims), int(np.max(dims[:, 2])), int(np.max(dims[:, 1]))
    return C * H * (W + 2)


@njit(cache=True, nogil=True)
def stale_rows(dims, row_sums):
    """Mark every row's prefix sums out of date (their counts 0, see
    :func:`row_sums_size`): after anything but :func:`commit` wrote the costs (a
    full render, :func:`clear`)."""
    for i in range(dims.shape[0] * dims[:, 2].max()):
        row_sums[i] = 0.0


@njit(cache=True, inline="always")
def row_sums_bound(row_sums, pcost, flag, base, row, lo, hi, lowest, cap):
    """A lower bound of the change of the robust cost of a row's pixels ``lo .. hi``
    (first pixel ``row``, its sums at ``flag`` and ``base``, see
    :func:`row_sums_size`) whatever is drawn there: no pixel can
    cost less than a perfect fit, ``lowest``, so the change is at least ``n lowest``
    minus their committed cost, read as a difference of the row's prefix sums
    (:func:`row_prefix`, brought up to date to ``hi + 1`` first) less its rounding
    allowance (:data:`ROW_SUM_ALLOWANCE`; ``cap`` bounds every pixel's cost in
    absolute value).  A rejected proposal near the mode prices a quarter of its
    region's rows but bounds them all: the sum over each row's span, a quarter of
    its time, is two reads (issue 17)."""
    n = hi - lo + 1
    c = np.int64(row_sums[flag])
    if c <= hi:
        # Out of date: brought up to date where a render left the row (c = 0, once a
        # render) or where that is about as cheap as summing the span; otherwise
        # (a commit changed the row far to the left of the span: in burn-in every
        # few proposals) the span is summed pixel by pixel.
        if c > 0 and hi + 1 - c > ROW_SUM_REUSE * n:
            return _lowest_robust_change(n, row + lo, pcost, lowest)
        row_prefix(pcost, row, hi + 1, row_sums, flag, base)
    k = hi + 2.0
    return (n * lowest - (row_sums[base + hi + 1] - row_sums[base + lo])
            - ROW_SUM_ALLOWANCE * k * k * cap)


#: How many rows ahead :func:`_row_bounds` prefetches the prefix sums it will read.
ROW_SUM_PREFETCH = 4


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def _row_bounds(row_sums, pcost, ci, off, width, v0, v1, row_ranges, lowest, cap, row_bound,
                bound, C, H, W):
    """:func:`row_sums_bound` of every row ``v0 <= v <= v1`` of camera ``ci`` over its
    columns ``row_ranges[ci, v]`` (none where empty) into ``row_bound[ci, v]``,
    added in row order to ``bound``, which is returned.  The three entries a row
    reads lie a row of the sums apart from the next row's, so they are asked for
    :data:`ROW_SUM_PREFETCH` rows ahead (a hint: no result changes).  ``C``, ``H``,
    ``W``: the cameras, the largest height and width (:func:`row_sums_size`)."""
    start = C * H + ci * H * (W + 1)
    for v in range(v0, v1 + 1):
        ahead = v + ROW_SUM_PREFETCH
        if ahead <= v1:
            a0 = start + ahead * (W + 1)
            prefetch(row_sums, a0 + row_ranges[ci, ahead, 0])
            prefetch(row_sums, a0 + 1 + row_ranges[ci, ahead, 1])
        rlo = row_ranges[ci, v, 0]
        rhi = row_ranges[ci, v, 1]
        if rlo <= rhi:
            b = row_sums_bound(row_sums, pcost, ci * H + v, start + v * (W + 1),
                               off + v * width, rlo, rhi, lowest, cap)
            row_bound[ci, v] = b
            bound += b
    return bound


@njit(cache=True, error_model="numpy", nogil=True)
def propose(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, active, bboxes,
            changed,
            new_xy, new_active, new_shapes, obs, empty, weight, loss, kappa, depth, ids, pcost,
            row_sums, new_bboxes, regions, row_ranges, scratch_depth, scratch_ids, scratch_pcost,
            limit):
    """Change in the negative log-likelihood if the slots ``changed`` moved to
    ``new_xy`` with activity ``new_active`` and shape rows ``new_shapes`` (len(changed),
    3) (a move, a height change, a birth, a death, a split...); ``inf`` as soon as the
    change is certain to exceed ``limit`` (early rejection).

    Only the union of the changed people's old and new boxes is re-rendered, into
    ``scratch_*``; the committed buffers are left untouched so a rejected proposal
    costs nothing more.  The scratch buffers hold the visited pixels one after
    another (camera, row, column order) rather than at their image positions.
    Within each row only the columns the changed people covered before (their old
    ray band) or cover now can change.  ``new_bboxes`` (C, >= len(changed), 4),
    ``regions`` (C, 4) and ``row_ranges`` (C, max height, 2: the columns visited per
    row) are outputs that :func:`commit` takes if the proposal is accepted.  Each
    (person, pixel) depth comes from :func:`row_hits` with the same inputs as in
    :func:`render`, so the result equals a full re-render exactly.

    Early rejection (exact, as in Solonen et al. 2012): a sampler accepts a proposal
    only if the change is below a threshold it knows before pricing (its uniform
    draw is made first).  A first pass bounds the change of every row of the region
    from below (:func:`row_sums_bound` with the robust loss, from the rows' prefix
    sums ``row_sums`` (:func:`row_sums_size`,) of the committed costs, which it
    brings up to date where they are not (see :func:`row_prefix`, :func:`stale_rows`);
    :func:`_lowest_change` with the Gaussian; a fraction of the cost of drawing it); rows
    are then drawn in turn, and once the change so far plus the bound of the rows
    left exceeds ``limit`` no outcome of the rest can bring it back, so the
    proposal stops there.  Most proposals of a sampler near the mode are rejected,
    most of them after a part of the region.  ``limit = inf`` prices everything."""
    if limit == -np.inf:
        return np.inf
    keep = loss != LOSS_GAUSSIAN
    log_kappa = math.log(kappa) if keep else 0.0
    # slack for the rounding of the sums: the bound must never cut a proposal the
    # exact sum would accept
    lowest = robust_cost(0.0, log_kappa) - 1e-9 if keep else 0.0
    # every robust pixel cost lies in [-log(1 + kappa), -log kappa] (0 unweighted)
    cap = max(abs(log_kappa), abs(lowest)) + 1.0
    nc = changed.shape[0]
    m = positions.shape[0]
    C = dims.shape[0]
    is_changed = np.zeros(m, dtype=np.bool_)
    changed_flag = np.zeros(m + 1, dtype=np.int64)  # by id + 1, so that -1 maps to 0
    for j in range(nc):
        is_changed[changed[j]] = True
        changed_flag[changed[j] + 1] = 1
    # the changed slots as _lost_pixels compares them (-2: more than two, by the table)
    c0 = changed[0] if 0 < nc <= 2 else -2
    c1 = changed[nc - 1] if 0 < nc <= 2 else -2
    maxw = dims[:, 1].max()
    maxh = dims[:, 2].max()
    zd = np.empty(maxw)
    zid = np.empty(maxw, dtype=np.int64)
    wd = np.empty(maxw)
    wid = np.empty(maxw, dtype=np.int64)
    moved = np.empty(maxw, dtype=np.int64)
    tmp = np.empty(maxw + 8)
    # per camera and row, the changed people's spans: old ones at j, new ones at nc + j
    spans = np.empty((C, maxh, 2 * nc, 2), dtype=np.int64)
    others = np.empty(m, dtype=np.int64)
    cutting = limit < np.inf
    row_bound = np.zeros((C, maxh)) if cutting else np.zeros((1, 1))
    bound = 0.0
    # Pass 1: the region, the changed people's old and new spans on every row of their
    # boxes (row_spans), the columns each row visits; with a limit, the bound of every
    # row.
    for ci in range(C):
        off = dims[ci, 0]
        width = dims[ci, 1]
        cx = centers[ci, 0]
        cy = centers[ci, 1]
        reg = regions[ci]
        reg[0] = dims[ci, 1]
        reg[1] = -1
        reg[2] = dims[ci, 2]
        reg[3] = -1
        for j in range(nc):
            k = changed[j]
            nb = new_bboxes[ci, j]
            if new_active[j]:
                person_bbox(proj, dims, ci, new_xy[j, 0], new_xy[j, 1], new_shapes[j, 0],
                            new_shapes[j, 1], new_shapes[j, 2], nb)
            else:
                nb[0] = 1
                nb[1] = 0
                nb[2] = 0
                nb[3] = 0
            if active[k]:
                grow_region(reg, bboxes[ci, k])
            grow_region(reg, nb)
        if reg[0] > reg[1]:
            continue
        sp = spans[ci]
        for v in range(reg[2], reg[3] + 1):
            for q in range(2 * nc):
                sp[v, q, 0] = 1
                sp[v, q, 1] = 0
        for j in range(nc):
            k = changed[j]
            if active[k] and bboxes[ci, k, 0] <= bboxes[ci, k, 1]:
                row_spans(basis, dims, ci, bboxes[ci, k, 2], bboxes[ci, k, 3], cx, cy,
                          positions[k, 0], positions[k, 1], max(shapes[k, 0], shapes[k, 2]),
                          bboxes[ci, k, 0], bboxes[ci, k, 1], sp, j)
            nb = new_bboxes[ci, j]
            if new_active[j] and nb[0] <= nb[1]:
                row_spans(basis, dims, ci, nb[2], nb[3], cx, cy, new_xy[j, 0], new_xy[j, 1],
                          max(new_shapes[j, 0], new_shapes[j, 2]), nb[0], nb[1], sp, nc + j)
        for v in range(reg[2], reg[3] + 1):
            rlo = width
            rhi = -1
            for q in range(2 * nc):
                lo = sp[v, q, 0]
                hi = sp[v, q, 1]
                if lo <= hi:
                    rlo = min(rlo, lo)
                    rhi = max(rhi, hi)
            row_ranges[ci, v, 0] = rlo
            row_ranges[ci, v, 1] = rhi
            if cutting and not keep and rlo <= rhi:
                b = _lowest_change(rhi - rlo + 1, off + v * width + rlo, obs, weight, depth)
                row_bound[ci, v] = b
                bound += b
        if cutting and keep:
            bound = _row_bounds(row_sums, pcost, ci, off, width, reg[2], reg[3], row_ranges,
                                lowest, cap, row_bound, bound, C, maxh, maxw)
    # Pass 2: draw and price row by row.
    total = 0.0
    stored = 0
    for ci in range(C):
        reg = regions[ci]
        if reg[0] > reg[1]:
            continue
        off = dims[ci, 0]
        width = dims[ci, 1]
        cx = centers[ci, 0]
        cy = centers[ci, 1]
        cz = centers[ci, 2]
        n_others = boxes_meeting(bboxes, ci, active, is_changed, reg, others)
        for v in range(reg[2], reg[3] + 1):
            row = off + v * width
            rlo = row_ranges[ci, v, 0]
            rhi = row_ranges[ci, v, 1]
            if rlo > rhi:
                continue
            # the pixels of the row PREFETCH_ROWS below asked for now: pricing is
            # bound by memory latency (incremental updates 1.3x faster)
            ahead = v + PREFETCH_ROWS
            if ahead <= reg[3] and row_ranges[ci, ahead, 0] <= row_ranges[ci, ahead, 1]:
                _prefetch_run(off + ahead * width + row_ranges[ci, ahead, 0],
                              row_ranges[ci, ahead, 1] - row_ranges[ci, ahead, 0] + 1, obs,
                              empty, weight, depth, ids, keep, pcost)
            _fill_empty(zd, zid, 0, rhi - rlo + 1)
            for j in range(nc):
                lo = spans[ci, v, nc + j, 0]
                hi = spans[ci, v, nc + j, 1]
                if lo <= hi:
                    k = changed[j]
                    row_hits(ray_xyz, basis, row_planes, dims, ci, v, lo, hi - lo + 1, cx, cy,
                             cz, new_xy[j, 0], new_xy[j, 1], new_shapes[j, 0],
                             new_shapes[j, 1], new_shapes[j, 2], k, zd, zid, lo - rlo, tmp)
            # Everyone unchanged is at least as far as the committed depth, so a changed
            # person now strictly nearer than that is in front; only on the pixels a
            # changed person owned and no longer wins are the others drawn again.
            nlo, nhi = _lost_pixels(zd, rhi - rlo + 1, row + rlo, depth, ids, c0, c1,
                                    changed_flag, moved)
            nlo += rlo
            nhi += rlo
            if nlo <= nhi:
                _fill_empty(wd, wid, nlo - rlo, nhi - nlo + 1)
                for q in range(n_others):
                    k = others[q]
                    if (not bboxes[ci, k, 2] <= v <= bboxes[ci, k, 3]
                            or bboxes[ci, k, 1] < nlo or bboxes[ci, k, 0] > nhi):
                        continue
                    lo, hi = row_span(basis, dims, ci, v, cx, cy, positions[k, 0],
                                      positions[k, 1], max(shapes[k, 0], shapes[k, 2]),
                                      bboxes[ci, k, 0], bboxes[ci, k, 1])
                    lo = max(lo, nlo)
                    hi = min(hi, nhi)
                    if lo <= hi:
                        row_hits(ray_xyz, basis, row_planes, dims, ci, v, lo, hi - lo + 1, cx, cy,
                                 cz, positions[k, 0], positions[k, 1], shapes[k, 0],
                                 shapes[k, 1], shapes[k, 2], k, wd, wid, lo - rlo, tmp)
            total += _settle(zd, zid, wd, wid, rhi - rlo + 1, row + rlo, obs, empty, weight,
                             keep, log_kappa, depth, ids, pcost, moved, scratch_depth,
                             scratch_ids, scratch_pcost, stored, tmp)
            if keep:
                total += _settle_sum(scratch_pcost, pcost, stored, row + rlo, rhi - rlo + 1)
            stored += rhi - rlo + 1
            if cutting:
                bound -= row_bound[ci, v]
                if total + bound > limit + 1e-9 * (1.0 + abs(total) + abs(limit)):
                    return np.inf
    return total


@njit(cache=True, **NO_REFCOUNT)
def _copy_run(src0, dst0, n, src, dst):
    """``dst[dst0:dst0 + n] = src[src0:src0 + n]`` (vectorised, see :func:`_fill_empty`)."""
    s = np.uint64(src0)
    d = np.uint64(dst0)
    for j in range(np.uint64(n)):
        dst[d + j] = src[s + j]


@njit(cache=True, **NO_REFCOUNT)
def _copy_run_first_change(src0, dst0, n, src, dst):
    """:func:`_copy_run`, returning the first ``j < n`` where the value copied
    differs from the one it replaces (``n`` if none; branch-free, so it vectorises)."""
    s = np.uint64(src0)
    d = np.uint64(dst0)
    first = n
    for j in range(np.uint64(n)):
        x = src[s + j]
        jj = np.int64(j)
        first = min(first, jj if x != dst[d + j] else n)
        dst[d + j] = x
    return first


@njit(cache=True, nogil=True)
def commit(dims, positions, shapes, active, bboxes, changed, new_xy, new_active, new_shapes,
           new_bboxes, regions, row_ranges, loss, depth, ids, pcost, row_sums, scratch_depth,
           scratch_ids, scratch_pcost, drawn_rows):
    """Make an accepted :func:`propose` the current state; each row's range of
    ``drawn_rows`` (see :func:`render`) grows to cover the columns written, and with
    the robust loss each row's prefix sums ``row_sums`` are marked out of date from
    its first changed cost on (see :func:`row_prefix`; the next :func:`propose` that
    bounds the row brings them up to date; a height change rewrites a person's rows
    but changes the costs of a few)."""
    keep = loss != LOSS_GAUSSIAN
    H = dims[:, 2].max()
    for j in range(changed.shape[0]):
        k = changed[j]
        positions[k, 0] = new_xy[j, 0]
        positions[k, 1] = new_xy[j, 1]
        for q in range(3):
            shapes[k, q] = new_shapes[j, q]
        active[k] = new_active[j]
        for ci in range(dims.shape[0]):
            for q in range(4):
                bboxes[ci, k, q] = new_bboxes[ci, j, q]
    stored = 0
    for ci in range(dims.shape[0]):
        off = dims[ci, 0]
        width = dims[ci, 1]
        reg = regions[ci]
        for v in range(reg[2], reg[3] + 1):
            row = off + v * width
            lo = row_ranges[ci, v, 0]
            hi = row_ranges[ci, v, 1]
            if lo > hi:
                continue
            if drawn_rows[ci, v, 0] > drawn_rows[ci, v, 1]:
                drawn_rows[ci, v, 0] = lo
                drawn_rows[ci, v, 1] = hi
            else:
                drawn_rows[ci, v, 0] = min(drawn_rows[ci, v, 0], lo)
                drawn_rows[ci, v, 1] = max(drawn_rows[ci, v, 1], hi)
            _copy_run(stored, row + lo, hi - lo + 1, scratch_depth, depth)
            _copy_run(stored, row + lo, hi - lo + 1, scratch_ids, ids)
            if keep:
                # the row's prefix sums stay current up to its first changed cost
                first = lo + _copy_run_first_change(stored, row + lo, hi - lo + 1,
                                                    scratch_pcost, pcost)
                row_sums[ci * H + v] = min(row_sums[ci * H + v], first)
            stored += hi - lo + 1
