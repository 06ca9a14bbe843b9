"""Speed of the point-cloud people detector on one 640x480 frame, on one core.

Run:  NUMBA_NUM_THREADS=1 python benchmarks/bench_pointcloud.py [--repeat 100] [--since 3]

Uses the real Kinect frame of shared/data/pcl-five-people (307,200 pixels) when it is
there, else a synthetic 640x480 room.  Prints frames per second (targets: >= 60 on
one thread, issue 17; >= 30, issue 16), each stage's share of the CPU time, and, measured
in the same run, the previous implementation of every stage that was replaced: the
detector runs with the previous stages patched in and with the current ones, round
after round alternately (so that a change of the machine's load hits both alike), its
output is checked identical, and each stage's time is set against the previous one as
a ratio; ``--since S`` swaps in only the stages replaced in session S and later (a
session's own gain).  Frame times are given as wall time and as the process's CPU time (on a
machine shared with other jobs the wall time also counts the waits for a core).  Also
the numpy voxel grid (np.unique on integer voxel coordinates) against the fused numba
one.  Exits 1 when the two outputs differ.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

# one thread, as the other benchmarks run, unless the caller sets it; only when run:
# bench_threads imports this module's frame with numba's pool of two already started,
# and numba then refuses a changed thread count at the next compilation
if __name__ == "__main__":
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from bayestrack.pointcloud import (  # noqa: E402
    PointCloudDetector, clustering, detection, filters, ground, planview)
from bayestrack.pointcloud.cloud import depth_to_cloud  # noqa: E402
from bayestrack.pointcloud.filters import depth_voxel_grid  # noqa: E402


def _frame():
    data = Path(os.environ.get("BAYESTRACK_SHARED_DATA",
                               Path(__file__).resolve().parents[2] / "shared" / "data"))
    five = data / "pcl-five-people"
    if five.is_dir():
        from bayestrack.io import load_recording

        rec = load_recording(five)
        return "pcl-five-people (real Kinect frame)", rec.rig["cam0"], rec.depth(0, "cam0")
    from bayestrack.pointcloud.synthetic import Box, look_at_camera, render_scene, table

    cam = look_at_camera("cam0", [0, 0, 1.27], [0, 4, 0.9], width=640, height=480)
    people = np.array([[-0.9, 2.0], [-0.5, 2.4], [0.1, 2.7], [0.5, 2.5], [0.8, 1.8]])
    boxes = [Box(0, 6.5, 8, 0.2, 0, 3), Box(-2.2, 3, 0.2, 8, 0, 3), Box(2.2, 3, 0.2, 8, 0, 3),
             Box(1.4, 4.5, 0.5, 0.4, 0, 1.8)] + table(-1.2, 4.5)
    return "synthetic 640x480 room", cam, render_scene(cam, boxes, people, noise=1.5e-3, rng=0)


def _numpy_voxel_grid(cam, depth, leaf, lo, hi):
    pts = depth_to_cloud(cam, depth, min_depth=lo, max_depth=hi).points
    keys, inverse = np.unique(np.floor(pts / leaf).astype(np.int64), axis=0,
                              return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse)
    sums = np.stack([np.bincount(inverse, weights=pts[:, a]) for a in range(3)], 1)
    return sums / counts[:, None]


# -- the previous implementations of the stages replaced (issue 17) ---------------
def _previous_knn_distances(points, k):
    """Outlier removal's neighbours from scipy's k-d tree (the grid search replaced it;
    printed as a baseline)."""
    dist, _ = cKDTree(points).query(points, k=k + 1, workers=1)
    return dist[:, 1:]


def _previous_grid_knn_distances(points, k):
    """Outlier removal's grid search with one cell per point of the bounding box and
    the fallback starting its shells over (a few points per cell and a fallback going
    on from the scanned cube replaced them)."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    return _previous_knn_scan(pts, int(k), _previous_knn_cell(pts), 0)


def _previous_knn_cell(points):
    """The grid search's cell, one per point of the bounding box, by numpy calls."""
    extent = points.max(axis=0) - points.min(axis=0)
    n = len(points)
    cell = float(np.cbrt(np.prod(extent) / n))
    top = float(extent.max())
    if not cell > 0:
        cell = top / n if top > 0 else 1.0
    while np.prod(np.floor(extent / cell) + 1) > 4 * n + 64:
        cell *= 1.5
    return cell


@njit(cache=True, inline="always")
def _previous_keep_nearest(best, d2):
    """The k nearest's insertion shifting the larger entries up until ``d2``'s place
    (a branch-free pass replaced it); returns the new k-th."""
    b = best.shape[0] - 1
    while b > 0 and best[b - 1] > d2:
        best[b] = best[b - 1]
        b -= 1
    best[b] = d2
    return best[best.shape[0] - 1]


@njit(cache=True)
def _previous_knn_scan(points, k, cell, fallback_shell=2):
    """The grid k-nearest scan with the gathered points in one (N, 3) array and the
    query itself tested for in its loop (one array per coordinate and the distances in
    a loop of their own replaced it) and the insertion by shifting; ``fallback_shell``
    as in the current scan."""
    sp, order, start, lo, dims = filters._knn_grid(points, cell)
    nx, ny, nz = dims[0], dims[1], dims[2]
    n = points.shape[0]
    out = np.empty((n, k))
    best = np.empty(k)
    near = np.empty((n, 3))
    near_index = np.empty(n, dtype=np.int64)
    for c in range(nx * ny * nz):
        if start[c] == start[c + 1]:
            continue
        cx = c // (ny * nz)
        cy = (c // nz) % ny
        cz = c % nz
        m = 0
        for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
            for gy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
                column = (gx * ny + gy) * nz
                for j in range(start[column + max(cz - 1, 0)],
                               start[column + min(cz + 1, nz - 1) + 1]):
                    near[m, 0] = sp[j, 0]
                    near[m, 1] = sp[j, 1]
                    near[m, 2] = sp[j, 2]
                    near_index[m] = j
                    m += 1
        for ii in range(start[c], start[c + 1]):
            qx, qy, qz = sp[ii, 0], sp[ii, 1], sp[ii, 2]
            for b in range(k):
                best[b] = np.inf
            worst = np.inf
            for t in range(m):
                if near_index[t] == ii:
                    continue
                dx = qx - near[t, 0]
                dy = qy - near[t, 1]
                dz = qz - near[t, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < worst:
                    worst = _previous_keep_nearest(best, d2)
            if not filters._within_visited(qx, qy, qz, cx, cy, cz, 1, lo, cell, nx, ny, nz, worst):
                filters._knn_query(ii, sp, start, lo, cell, nx, ny, nz, best, fallback_shell)
            for b in range(k):
                out[order[ii], b] = np.sqrt(best[b])
    return out



def _previous_knn_distances_r3(points, k):
    """Outlier removal's k-nearest distances by the previous scan (this session's
    replaced it), with the current cell."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    return _previous_knn_scan(pts, int(k), filters._knn_cell(pts, filters._KNN_CELL_POINTS))


def _previous_hypotheses(points, idx):
    """RANSAC's hypotheses by numpy's gathers, products and np.linalg.norm (a numba
    kernel replaced them)."""
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    a, b = p1 - p0, p2 - p0
    normals = np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                               a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                               a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals[ok] /= norms[ok, None]
    return normals, ok


def _previous_bin_seeds(points, bin_size, min_bin_freq=1):
    """Mean shift's seeds by np.round, np.unique and np.column_stack (a numba kernel
    replaced them)."""
    binned = np.round(np.asarray(points, dtype=np.float64).reshape(-1, 2) / bin_size)
    if len(binned) == 0:
        return np.empty((0, 2))
    b = binned.astype(np.int64)
    lo = b.min(axis=0)
    span = b[:, 1].max() - lo[1] + 1
    keys, freq = np.unique((b[:, 0] - lo[0]) * span + (b[:, 1] - lo[1]), return_counts=True)
    keys = keys[freq >= min_bin_freq]
    cells = np.column_stack([keys // span + lo[0], keys % span + lo[1]])
    return cells.astype(np.float64) * bin_size


@njit(cache=True)
def _previous_group_pixels(inverse, voxel_label, n_groups, depth):
    """The pixel gathering with its group bounds counted over the pixels (a sum over
    the voxels' counts replaced that pass)."""
    h, w = depth.shape
    counts = np.zeros(n_groups + 1, dtype=np.int64)
    for i in range(inverse.shape[0]):
        j = inverse[i]
        if j >= 0 and voxel_label[j] >= 0:
            counts[voxel_label[j] + 1] += 1
    for g in range(n_groups):
        counts[g + 1] += counts[g]
    rows = np.empty((counts[n_groups], 2), dtype=np.int32)
    z = np.empty(counts[n_groups])
    fill = counts[:n_groups].copy()
    for v in range(h):
        for u in range(w):
            j = inverse[v * w + u]
            if j >= 0 and voxel_label[j] >= 0:
                g = voxel_label[j]
                rows[fill[g], 0] = v
                rows[fill[g], 1] = u
                z[fill[g]] = depth[v, u]
                fill[g] += 1
    return rows, z, counts


def _previous_pixels_of_voxel_groups_r3(grid, voxel_label, n_groups, depth):
    """Detections' pixels by the two-pass gathering."""
    label = np.ascontiguousarray(voxel_label, dtype=np.int64)
    rows, z, bounds = _previous_group_pixels(grid.inverse, label, int(n_groups),
                                             np.ascontiguousarray(depth))
    return [(rows[bounds[g]:bounds[g + 1]], z[bounds[g]:bounds[g + 1]])
            for g in range(n_groups)]


def _previous_nearest_mode(points, modes, max_distance):
    """Mean shift's labels from a k-d tree query (the direct scan replaced it)."""
    dist, labels = cKDTree(modes).query(points, k=1, workers=1)
    labels = labels.astype(np.int64)
    labels[dist > max_distance] = -1
    return labels


def _previous_distinct_modes(modes, support, bandwidth):
    """Mean shift's distinct modes by np.unique, np.lexsort and a k-d tree's ball
    queries (one numba kernel replaced them)."""
    keep = support > 0
    modes, support = modes[keep], support[keep]
    modes, first = np.unique(modes, axis=0, return_index=True)
    support = support[first]
    order = np.lexsort((-modes[:, 1], -modes[:, 0], -support))
    modes, support = modes[order], support[order]
    unique = np.ones(len(modes), dtype=bool)
    if len(modes) > 1:
        tree = cKDTree(modes)
        for i in range(len(modes)):
            if unique[i]:
                unique[tree.query_ball_point(modes[i], bandwidth)] = False
                unique[i] = True
    return modes[unique], support[unique]


def _previous_pixels_of_voxel_groups(grid, voxel_label, n_groups, depth):
    """Detections' pixel rows by numpy's // and % (the numba gather replaced it)."""
    width = depth.shape[1]
    flat_depth = np.asarray(depth).reshape(-1)
    return [(np.column_stack([p // width, p % width]).astype(np.int32),
             flat_depth[p].astype(np.float64))
            for p in filters.points_of_voxel_groups(grid, voxel_label, n_groups)]


@njit(cache=True)
def _previous_voxel_grid_kernel(depth, ncoords, leaf, min_depth, max_depth):
    h, w = depth.shape
    n = h * w
    inv_leaf = 1.0 / leaf
    keys = np.empty(n, dtype=np.int64)
    valid = np.empty(n, dtype=np.bool_)
    for v in range(h):
        for u in range(w):
            i = v * w + u
            d = np.float64(depth[v, u])
            ok = d >= min_depth and d <= max_depth
            valid[i] = ok
            if ok:
                keys[i] = filters._voxel_key(ncoords[v, u, 0] * d, ncoords[v, u, 1] * d, d,
                                             inv_leaf)
    inverse, n_vox = filters._accumulate(keys, valid, n)
    sums = np.zeros((n_vox, 3))
    counts = np.zeros(n_vox, dtype=np.int64)
    z2 = np.zeros(n_vox)
    for v in range(h):
        for u in range(w):
            i = v * w + u
            j = inverse[i]
            if j >= 0:
                d = np.float64(depth[v, u])
                sums[j, 0] += ncoords[v, u, 0] * d
                sums[j, 1] += ncoords[v, u, 1] * d
                sums[j, 2] += d
                z2[j] += d * d
                counts[j] += 1
    cent = np.empty((n_vox, 3))
    for j in range(n_vox):
        for a in range(3):
            cent[j, a] = sums[j, a] / counts[j]
    best = np.full(n_vox, np.inf)
    rep = np.full(n_vox, -1, dtype=np.int64)
    for v in range(h):
        for u in range(w):
            i = v * w + u
            j = inverse[i]
            if j < 0:
                continue
            d = np.float64(depth[v, u])
            dd = ((ncoords[v, u, 0] * d - cent[j, 0]) ** 2
                  + (ncoords[v, u, 1] * d - cent[j, 1]) ** 2 + (d - cent[j, 2]) ** 2)
            if dd < best[j]:
                best[j] = dd
                rep[j] = i
    return cent, counts, rep, inverse, z2


def _previous_depth_voxel_grid(depth, normalized_coordinates, leaf, min_depth=0.0,
                               max_depth=np.inf):
    """The voxel grid with keys, assignment and sums in separate passes over the
    pixels (one fused pass replaced them)."""
    depth = np.ascontiguousarray(depth)
    nc = np.ascontiguousarray(normalized_coordinates, dtype=np.float64)
    lo = max(float(min_depth), np.nextafter(0.0, 1.0))
    return filters.VoxelGrid(*_previous_voxel_grid_kernel(depth, nc, float(leaf), lo,
                                                          float(max_depth)))


@njit(cache=True)
def _previous_assign_depth(depth, ncoords, inv_leaf, min_depth, max_depth, start,
                           table_keys, table_vox, inverse, sums, z2, counts, n_vox, row_keys):
    """The fused pass with the voxel of every pixel set to -1 beforehand (np.full;
    writing it in the pass replaced that).  Back-project, pass-through, assign voxels
    and accumulate their sums in one pass over the image rows from ``start`` on, until
    the table is half full (``sums``, ``z2`` and ``counts`` hold that many voxels);
    returns (next row, voxel count)."""
    h, w = depth.shape
    limit = table_keys.shape[0] // 2
    for v in range(start, h):
        # A row needs at most w new voxels: stop before it when they might not fit.
        if n_vox + w > limit:
            return v, n_vox
        last_key = np.int64(-1)
        j = -1
        above = (v - 1) * w
        keys_above = row_keys[(v + 1) % 2]
        keys_here = row_keys[v % 2]
        sx = sy = sz = s2 = 0.0
        cnt = 0
        row = v * w
        for u in range(w):
            d = np.float64(depth[v, u])
            # NaN fails both comparisons, so it goes with the out-of-range depths.
            if not (d >= min_depth and d <= max_depth):
                keys_here[u] = -1
                continue
            x = ncoords[v, u, 0] * d
            y = ncoords[v, u, 1] * d
            key = filters._voxel_key(x, y, d, inv_leaf)
            if key != last_key:
                if j >= 0:
                    sums[j, 0], sums[j, 1], sums[j, 2], z2[j], counts[j] = sx, sy, sz, s2, cnt
                # A key that is not the left neighbour's is most often the one above's
                # (rows of the image cross the voxels' vertical faces), which saves
                # most of the table's lookups.
                if v > 0 and keys_above[u] == key:
                    j = inverse[above + u]
                else:
                    j, new = filters._lookup(key, table_keys, table_vox, n_vox)
                    if new:
                        n_vox += 1
                last_key = key
                sx, sy, sz, s2, cnt = sums[j, 0], sums[j, 1], sums[j, 2], z2[j], counts[j]
            inverse[row + u] = j
            keys_here[u] = key
            sx += x
            sy += y
            sz += d
            s2 += d * d
            cnt += 1
        if j >= 0:
            sums[j, 0], sums[j, 1], sums[j, 2], z2[j], counts[j] = sx, sy, sz, s2, cnt
    return h, n_vox


@njit(cache=True)
def _previous_fill_voxel_grid_kernel(depth, ncoords, leaf, min_depth, max_depth):
    h, w = depth.shape
    n = h * w
    inv_leaf = 1.0 / leaf
    size = 1 << 12
    while size // 2 < w:
        size *= 2
    table_keys = np.full(size, -1, dtype=np.int64)
    table_vox = np.empty(size, dtype=np.int64)
    sums = np.zeros((size // 2, 3))
    z2 = np.zeros(size // 2)
    counts = np.zeros(size // 2, dtype=np.int64)
    inverse = np.full(n, -1, dtype=np.int64)
    row, n_vox = 0, 0
    row_keys = np.full((2, w), -1, dtype=np.int64)
    while True:
        row, n_vox = _previous_assign_depth(depth, ncoords, inv_leaf, min_depth, max_depth,
                                            row, table_keys, table_vox, inverse, sums, z2,
                                            counts, n_vox, row_keys)
        if row >= h:
            break
        # Grown outside the hot loop: reassigning arrays inside it costs reference
        # counting on every iteration.
        table_keys, table_vox = filters._grow(table_keys, table_vox)
        half = table_keys.shape[0] // 2
        grown = np.zeros((half, 3))
        grown[:n_vox] = sums[:n_vox]
        sums = grown
        grown_z2 = np.zeros(half)
        grown_z2[:n_vox] = z2[:n_vox]
        z2 = grown_z2
        grown_counts = np.zeros(half, dtype=np.int64)
        grown_counts[:n_vox] = counts[:n_vox]
        counts = grown_counts
    cent = np.empty((n_vox, 3))
    for j in range(n_vox):
        for a in range(3):
            cent[j, a] = sums[j, a] / counts[j]
    best = np.full(n_vox, np.inf)
    rep = np.full(n_vox, -1, dtype=np.int64)
    for v in range(h):
        for u in range(w):
            i = v * w + u
            j = inverse[i]
            if j < 0:
                continue
            d = np.float64(depth[v, u])
            dd = ((ncoords[v, u, 0] * d - cent[j, 0]) ** 2
                  + (ncoords[v, u, 1] * d - cent[j, 1]) ** 2 + (d - cent[j, 2]) ** 2)
            if dd < best[j]:
                best[j] = dd
                rep[j] = i
    return cent, counts[:n_vox].copy(), rep, inverse, z2[:n_vox].copy()


def _previous_fill_depth_voxel_grid(depth, normalized_coordinates, leaf, min_depth=0.0,
                                    max_depth=np.inf):
    """The fused voxel grid with its pixels' voxels filled with -1 first."""
    depth = np.ascontiguousarray(depth)
    nc = np.ascontiguousarray(normalized_coordinates, dtype=np.float64)
    lo = max(float(min_depth), np.nextafter(0.0, 1.0))
    return filters.VoxelGrid(*_previous_fill_voxel_grid_kernel(depth, nc, float(leaf), lo,
                                                               float(max_depth)))


@njit(cache=True)
def _previous_count_kernel(distances, offsets, threshold):
    """RANSAC's inlier counts over the BLAS product's (N, M) distances, per column j
    how many ``|distances[i, j] + offsets[j]| <= threshold`` (one pass per plane over
    the points replaced the product and it)."""
    n, m = distances.shape
    counts = np.zeros(m, dtype=np.int64)
    for i in range(n):
        for j in range(m):
            if abs(distances[i, j] + offsets[j]) <= threshold:
                counts[j] += 1
    return counts


_count_impl = _previous_count_kernel  # session 2's entry puts numpy's counts here


def _previous_inlier_counts(points, normals, offsets, threshold):
    """RANSAC's inlier counts from the BLAS product of the points and the normals."""
    return _count_impl(points @ normals.T, offsets, threshold)


def _previous_count_inliers(distances, offsets, threshold):
    """RANSAC's inlier counts by numpy's abs, compare and sum (a numba pass replaced
    them)."""
    return (np.abs(distances + offsets) <= threshold).sum(axis=0)


def _previous_plan_view_maps(ground_xy, heights, areas, cell):
    """The clusters' plan-view maps by numpy's bincount and maximum.at (one numba
    kernel replaced them)."""
    xy = np.asarray(ground_xy, dtype=np.float64).reshape(-1, 2)
    origin = np.floor(xy.min(axis=0) / cell) * cell if len(xy) else np.zeros(2)
    ij = np.floor((xy - origin) / cell).astype(np.int64)
    shape = tuple(ij.max(axis=0) + 1) if len(xy) else (0, 0)
    flat = ij[:, 0] * shape[1] + ij[:, 1] if len(xy) else ij[:, 0]
    size = shape[0] * shape[1]
    occ = np.bincount(flat, weights=areas, minlength=size).reshape(shape)
    hmap = np.zeros(size)
    np.maximum.at(hmap, flat, np.asarray(heights, dtype=np.float64))
    return planview.PlanViewMaps(occ, hmap.reshape(shape), origin, float(cell))


def _previous_extent(values):
    """The clusters' 5-95 % extents from np.percentile (a numba sort replaced it)."""
    if len(values) < 2:
        return 0.0
    lo, hi = np.percentile(values, [5, 95])
    return float(hi - lo)


def _previous_eager_depth_voxel_grid(depth, normalized_coordinates, leaf, min_depth=0.0,
                                     max_depth=np.inf):
    """The voxel grid with every voxel's representative pixel found each frame, and
    the stage's pixel rows built from them (both are found when read now)."""
    vg = filters.depth_voxel_grid(depth, normalized_coordinates, leaf, min_depth, max_depth)
    rep = vg.representative
    width = np.shape(depth)[1]
    np.column_stack([rep // width, rep % width]).astype(np.int32)
    return vg


# (session, module, name, previous implementation, the stage it is timed in, what).
# Session 3 is the third on issue 17's speed, 4 the fourth; 2 stands for the ones before.  A name
# replaced in two sessions is patched with its older version when both are, so
# "previous" is the detector before every session from --since on.
PREVIOUS = [
    (2, detection, "depth_voxel_grid", _previous_depth_voxel_grid, "voxel_grid",
     "separate key, assignment and sum passes"),
    (2, sys.modules[__name__], "_count_impl", _previous_count_inliers, "ground",
     "numpy inlier counts (also in ceiling, scoring)"),
    (2, filters, "knn_distances", _previous_grid_knn_distances, "outliers",
     "grid k-nearest, numpy-chosen volume cell, fallback starting over"),
    (2, clustering, "_nearest_mode", _previous_nearest_mode, "mean_shift", "k-d tree labels"),
    (2, clustering, "_distinct_modes", _previous_distinct_modes, "mean_shift",
     "np.unique and k-d tree duplicate modes"),
    (2, planview, "_extent", _previous_extent, "scoring", "np.percentile extents"),
    (2, detection, "plan_view_maps", _previous_plan_view_maps, "scoring",
     "numpy plan-view maps"),
    (2, detection, "pixels_of_voxel_groups", _previous_pixels_of_voxel_groups, "output",
     "numpy pixel rows"),
    (2, detection, "_median", np.median, "output", "np.median depths"),
    (3, detection, "depth_voxel_grid", _previous_fill_depth_voxel_grid, "voxel_grid",
     "pixels' voxels filled with -1 first"),
    (3, filters, "knn_distances", _previous_knn_distances_r3, "outliers",
     "k-nearest scan over one (N, 3) array, self tested in the loop, "
     "insertion by shifting"),
    (3, ground, "_hypotheses", _previous_hypotheses, "ground",
     "numpy RANSAC hypotheses (also in ceiling, scoring)"),
    (3, ground, "_inlier_counts", _previous_inlier_counts, "ground",
     "RANSAC counts over the BLAS product (also in ceiling, scoring)"),
    (3, clustering, "bin_seeds", _previous_bin_seeds, "mean_shift", "np.unique bin seeds"),
    (3, detection, "pixels_of_voxel_groups", _previous_pixels_of_voxel_groups_r3, "output",
     "group bounds counted over the pixels"),
    (4, detection, "depth_voxel_grid", _previous_eager_depth_voxel_grid, "voxel_grid",
     "representative pixels found every frame"),
]
SESSIONS = sorted({entry[0] for entry in PREVIOUS})


def _replaced(since: int):
    """The entries of sessions ``since`` and later, newest first (so that, set in this
    order, a name replaced twice ends up with its oldest version)."""
    return sorted((e for e in PREVIOUS if e[0] >= since), key=lambda e: -e[0])


@contextlib.contextmanager
def previous_stages(since: int = SESSIONS[0]):
    """The detector with every stage replaced in session ``since`` or later swapped
    back for its previous version."""
    entries = _replaced(since)
    saved = {(id(mod), name): (mod, name, getattr(mod, name)) for _, mod, name, *_ in entries}
    try:
        for _, mod, name, old, *_ in entries:
            setattr(mod, name, old)
        yield
    finally:
        for mod, name, current in saved.values():
            setattr(mod, name, current)


def _output(found, stages):
    vg = stages.voxels
    return ([(d.xy, d.score, d.height, d.pixels, d.depths, d.cov) for d in found]
            + [(vg.centroids, vg.counts, vg.representative, vg.inverse, vg.z2_sum,
                stages.kept)])


def _identical(a, b) -> bool:
    return len(a) == len(b) and all(
        all(np.array_equal(x, y) for x, y in zip(p, q)) for p, q in zip(a, b))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=100)
    ap.add_argument("--since", type=int, default=SESSIONS[0], choices=SESSIONS,
                    help="previous = the detector before this session's replacements "
                         "and the later ones (default: before all of them)")
    args = ap.parse_args()
    # Stages timed in the process's CPU time: on a shared machine wall time also counts
    # the waits for a core, which land on whichever stage is running.
    detection._Clock.clock = staticmethod(time.process_time)
    name, cam, depth = _frame()
    dets = {"previous": PointCloudDetector(), "current": PointCloudDetector()}
    with previous_stages(args.since):
        # compile / load the cache
        ref = _output(dets["previous"].detect_cloud(cam, depth), dets["previous"].stages[cam.name])
    same = _identical(ref, _output(dets["current"].detect_cloud(cam, depth),
                                   dets["current"].stages[cam.name]))
    totals = {k: {} for k in dets}
    times = {k: [] for k in dets}
    cpu = {k: [] for k in dets}
    for _ in range(args.repeat):
        for which, det in dets.items():
            with previous_stages(args.since) if which == "previous" else contextlib.nullcontext():
                det.rng = np.random.default_rng(det.config.seed)
                t0, c0 = time.perf_counter(), time.process_time()
                found = det.detect_cloud(cam, depth)
                cpu[which].append(time.process_time() - c0)
                times[which].append(time.perf_counter() - t0)
            for k, v in det.stages[cam.name].timings.items():
                totals[which][k] = totals[which].get(k, 0.0) + v
            same &= _identical(ref, _output(found, det.stages[cam.name]))
    st = dets["current"].stages[cam.name]
    print(f"input: {name}, {depth.size} pixels, {int((depth > 0).sum())} valid, "
          f"{len(st.voxels)} voxels, {int(st.kept.sum())} kept, "
          f"{len(st.clusters)} clusters, {len(found)} people")
    print(f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}, {args.repeat} rounds, "
          f"previous (before session {args.since}, of {SESSIONS}) and current alternated")
    med = {k: float(np.median(v)) for k, v in times.items()}
    med_cpu = {k: float(np.median(v)) for k, v in cpu.items()}
    for which in dets:
        t = np.array(times[which])
        print(f"detect_cloud, {which + ':':9s} median {1e3 * med[which]:6.2f} ms, best "
              f"{1e3 * t.min():6.2f} ms -> {1 / med[which]:5.1f} fps (median), "
              f"{1 / t.min():5.1f} fps (best); CPU time {1e3 * med_cpu[which]:6.2f} ms -> "
              f"{1 / med_cpu[which]:5.1f} fps")
    print(f"speed-up {med['previous'] / med['current']:.2f}x (median wall times), "
          f"{med_cpu['previous'] / med_cpu['current']:.2f}x (median CPU times: the process's "
          f"own, less hit by other jobs on a shared machine); output "
          f"{'identical' if same else 'DIFFERS'} (targets: 60 fps issue 17, 30 fps issue 16)")
    replaced: dict[str, list[str]] = {}
    for *_, stage, what in _replaced(args.since):
        replaced.setdefault(stage, []).append(what)
    whole = {k: sum(v.values()) for k, v in totals.items()}
    print("  stages: CPU time per frame, share of the current frame's")
    print(f"  {'stage':<12s} {'current':>9s} {'share':>7s} {'previous':>9s} {'ratio':>6s}")
    for k, v in totals["current"].items():
        old = totals["previous"][k]
        note = f"  previous: {'; '.join(replaced[k])}" if k in replaced else ""
        print(f"  {k:<12s} {1e3 * v / args.repeat:6.2f} ms {100 * v / whole['current']:5.1f} % "
              f"{1e3 * old / args.repeat:6.2f} ms {old / v:5.2f}x{note}")
    cfg = dets["current"].config
    reps = max(5, args.repeat // 10)
    t0 = time.perf_counter()
    for _ in range(reps):
        _numpy_voxel_grid(cam, depth, cfg.voxel_size, cfg.min_depth, cfg.max_depth)
    t_np = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    for _ in range(reps):
        depth_voxel_grid(depth, cam.normalized_coordinates, cfg.voxel_size, cfg.min_depth,
                         cfg.max_depth)
    t_nb = (time.perf_counter() - t0) / reps
    print(f"voxel grid baseline: numpy np.unique {1e3 * t_np:.2f} ms vs fused numba "
          f"{1e3 * t_nb:.2f} ms ({t_np / t_nb:.1f}x)")
    h = st.heights
    near = st.points[(h > cfg.ground_clearance) & (h < cfg.max_point_height)]
    t0 = time.perf_counter()
    for _ in range(reps):
        _previous_knn_distances(near, cfg.outlier_k)
    t_tree = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    for _ in range(reps):
        filters.knn_distances(near, cfg.outlier_k)
    t_grid = (time.perf_counter() - t0) / reps
    print(f"k-nearest baseline ({len(near)} voxels): scipy k-d tree {1e3 * t_tree:.2f} ms vs "
          f"grid {1e3 * t_grid:.2f} ms ({t_tree / t_grid:.1f}x)")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
