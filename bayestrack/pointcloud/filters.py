"""Point-cloud filters: voxel grid, pass-through and statistical outlier removal.

The voxel grid is the first stage and the only one that sees every pixel, so it runs
as one numba pass that hashes integer voxel coordinates into an open-addressing table
(no sort).  For an organised depth image :func:`depth_voxel_grid` fuses
back-projection, the pass-through on depth and the voxel grid (keys, assignment and
sums) into that single pass, so a 640x480 frame is never materialised as a float
cloud; a second pass, run only when asked for, picks each voxel's representative
pixel.  Outlier removal finds its k nearest neighbours on a uniform grid of cells,
exactly (the same distances as a k-d tree, to the bit) and faster on the few thousand
voxels it sees.
"""
from __future__ import annotations

import numba
import numpy as np
from numba import njit

__all__ = ["VoxelGrid", "voxel_grid", "depth_voxel_grid", "points_of_voxel_groups",
           "pixels_of_voxel_groups", "pass_through", "knn_distances",
           "statistical_outlier_removal"]

# Integer voxel coordinates are packed 21 bits each into one int64 key; the offset makes
# them non-negative, which covers +-2^20 voxels (+-63 km at 6 cm leaves) per axis.
_OFFSET = 1 << 20
_MASK21 = (1 << 21) - 1
# Fibonacci hashing multiplier (2^64 / golden ratio, as a signed int64).
_HASH_MUL = np.int64(-7046029254386353131)


class VoxelGrid:
    """The result of a voxel-grid downsampling of N input points into M voxels.

    ``centroids`` (M, 3) is the mean of the points in each voxel, ``counts`` (M,) how
    many there were, ``representative`` (M,) the index (into the input points, or the
    flat pixel index for a depth image) of the point nearest each centroid, and
    ``inverse`` (N,) the voxel of each input point (-1 for points filtered out);
    ``z2_sum`` (M,) the sum of the squared third coordinates (camera z-depth) of its
    points: ``z2_sum / (fx fy)`` is the area the voxel's pixels cover on a surface
    facing the camera.  Voxels are numbered in order of their first point.

    ``representative`` may be given as a function of no arguments that computes it:
    it is then computed on first access (:func:`depth_voxel_grid`'s from its own copy
    of the depth and the grid's ``centroids`` and ``inverse`` as they are then).  The
    detector never reads it (only notebooks and debugging do), and finding it takes a
    second pass over every pixel, some 40 % of a depth image's voxel grid.

    Parameters
    ----------
    centroids : numpy.ndarray, shape (M, 3)
        Mean point per voxel.
    counts : numpy.ndarray, shape (M,)
        Points per voxel.
    representative : numpy.ndarray, shape (M,), or callable
        Input point nearest each centroid, or the function returning it.
    inverse : numpy.ndarray, shape (N,)
        Voxel of each input point.
    z2_sum : numpy.ndarray, shape (M,)
        Sum of squared z per voxel.
    """

    def __init__(self, centroids: np.ndarray, counts: np.ndarray, representative,
                 inverse: np.ndarray, z2_sum: np.ndarray):
        self.centroids = centroids
        self.counts = counts
        self._representative = representative
        self.inverse = inverse
        self.z2_sum = z2_sum

    @property
    def representative(self) -> np.ndarray:
        """Input point nearest each centroid (computed on first access when given as a
        function)."""
        if callable(self._representative):
            self._representative = self._representative()
        return self._representative

    def __len__(self) -> int:
        return len(self.centroids)

    def __repr__(self) -> str:
        return f"VoxelGrid({len(self)} voxels of {len(self.inverse)} points)"


@njit(cache=True)
def _voxel_key(x, y, z, inv_leaf):
    ix = np.int64(np.floor(x * inv_leaf)) + _OFFSET
    iy = np.int64(np.floor(y * inv_leaf)) + _OFFSET
    iz = np.int64(np.floor(z * inv_leaf)) + _OFFSET
    return ((ix & _MASK21) << 42) | ((iy & _MASK21) << 21) | (iz & _MASK21)


@njit(cache=True)
def _lookup(key, table_keys, table_vox, n_vox):
    """Voxel index of ``key``, adding it as voxel ``n_vox`` when new; returns
    (index, is_new)."""
    mask = table_keys.shape[0] - 1
    h = ((key * _HASH_MUL) >> 40) & mask
    while True:
        k = table_keys[h]
        if k == key:
            return table_vox[h], False
        if k == -1:
            table_keys[h] = key
            table_vox[h] = n_vox
            return n_vox, True
        h = (h + 1) & mask


@njit(cache=True)
def _grow(table_keys, table_vox):
    """The hash table rehashed into twice the size (kept under half full)."""
    size = table_keys.shape[0] * 2
    new_keys = np.full(size, -1, dtype=np.int64)
    new_vox = np.empty(size, dtype=np.int64)
    mask = size - 1
    for s in range(table_keys.shape[0]):
        key = table_keys[s]
        if key == -1:
            continue
        h = ((key * _HASH_MUL) >> 40) & mask
        while new_keys[h] != -1:
            h = (h + 1) & mask
        new_keys[h] = key
        new_vox[h] = table_vox[s]
    return new_keys, new_vox


@njit(cache=True)
def _assign(keys, valid, start, table_keys, table_vox, inverse, n_vox):
    """Assign voxels to points from ``start`` on until the table is half full;
    returns (next point, voxel count).  Consecutive points usually share a voxel
    (neighbouring pixels), so the previous key is checked before the table."""
    last_key = np.int64(-1)
    last_vox = np.int64(-1)
    limit = table_keys.shape[0] // 2
    for i in range(start, keys.shape[0]):
        if not valid[i]:
            continue
        key = keys[i]
        if key != last_key:
            if n_vox >= limit:
                return i, n_vox
            last_vox, new = _lookup(key, table_keys, table_vox, n_vox)
            if new:
                n_vox += 1
            last_key = key
        inverse[i] = last_vox
    return keys.shape[0], n_vox


@njit(cache=True)
def _accumulate(keys, valid, n):
    """Voxel of each point (-1 where not valid) and the number of voxels.  The table
    is grown outside the hot loop: reassigning arrays inside it costs reference
    counting on every iteration."""
    table_keys = np.full(1 << 12, -1, dtype=np.int64)
    table_vox = np.empty(1 << 12, dtype=np.int64)
    inverse = np.full(n, -1, dtype=np.int64)
    i, n_vox = 0, 0
    while True:
        i, n_vox = _assign(keys, valid, i, table_keys, table_vox, inverse, n_vox)
        if i >= n:
            return inverse, n_vox
        table_keys, table_vox = _grow(table_keys, table_vox)


@njit(cache=True)
def _voxel_grid_points(points, leaf):
    n = points.shape[0]
    inv_leaf = 1.0 / leaf
    keys = np.empty(n, dtype=np.int64)
    valid = np.empty(n, dtype=np.bool_)
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        valid[i] = np.isfinite(x) and np.isfinite(y) and np.isfinite(z)
        keys[i] = _voxel_key(x, y, z, inv_leaf) if valid[i] else 0
    inverse, n_vox = _accumulate(keys, valid, n)
    sums = np.zeros((n_vox, 3))
    counts = np.zeros(n_vox, dtype=np.int64)
    z2 = np.zeros(n_vox)
    for i in range(n):
        j = inverse[i]
        if j >= 0:
            sums[j, 0] += points[i, 0]
            sums[j, 1] += points[i, 1]
            sums[j, 2] += points[i, 2]
            z2[j] += points[i, 2] * points[i, 2]
            counts[j] += 1
    cent = np.empty((n_vox, 3))
    for j in range(n_vox):
        for a in range(3):
            cent[j, a] = sums[j, a] / counts[j]
    best = np.full(n_vox, np.inf)
    rep = np.full(n_vox, -1, dtype=np.int64)
    for i in range(n):
        j = inverse[i]
        if j < 0:
            continue
        d = ((points[i, 0] - cent[j, 0]) ** 2 + (points[i, 1] - cent[j, 1]) ** 2
             + (points[i, 2] - cent[j, 2]) ** 2)
        if d < best[j]:
            best[j] = d
            rep[j] = i
    return cent, counts, rep, inverse, z2


@njit(cache=True)
def _assign_depth(depth, ncoords, inv_leaf, min_depth, max_depth, start, table_keys,
                  table_vox, inverse, sums, z2, counts, n_vox, row_keys):
    """Back-project, pass-through, assign voxels and accumulate their sums in one
    pass over the image rows from ``start`` on, until the table is half full
    (``sums``, ``z2`` and ``counts`` hold that many voxels); returns (next row, voxel
    count).  ``row_keys[v % 2]`` (2, W) holds the keys of row ``v`` (-1 where the
    pixel is out), that of row ``start - 1`` on entry.

    Consecutive pixels usually share a voxel, so the previous key is checked before
    the table, and a voxel's running sums stay in registers while its run lasts (added
    one pixel at a time, in pixel order, so they are the same sums to the bit)."""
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
                inverse[row + u] = -1
                continue
            x = ncoords[v, u, 0] * d
            y = ncoords[v, u, 1] * d
            key = _voxel_key(x, y, d, inv_leaf)
            if key != last_key:
                if j >= 0:
                    sums[j, 0], sums[j, 1], sums[j, 2], z2[j], counts[j] = sx, sy, sz, s2, cnt
                # A key that is not the left neighbour's is most often the one above's
                # (rows of the image cross the voxels' vertical faces), which saves
                # most of the table's lookups.
                if v > 0 and keys_above[u] == key:
                    j = inverse[above + u]
                else:
                    j, new = _lookup(key, table_keys, table_vox, n_vox)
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
def _voxel_grid_depth(depth, ncoords, leaf, min_depth, max_depth):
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
    # Every pixel's entry is written in the pass (-1 where it is out): no fill first.
    inverse = np.empty(n, dtype=np.int64)
    row, n_vox = 0, 0
    row_keys = np.full((2, w), -1, dtype=np.int64)
    while True:
        row, n_vox = _assign_depth(depth, ncoords, inv_leaf, min_depth, max_depth, row,
                                   table_keys, table_vox, inverse, sums, z2, counts, n_vox,
                                   row_keys)
        if row >= h:
            break
        # Grown outside the hot loop: reassigning arrays inside it costs reference
        # counting on every iteration.
        table_keys, table_vox = _grow(table_keys, table_vox)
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
    return cent, counts[:n_vox].copy(), inverse, z2[:n_vox].copy()


@njit(cache=True)
def _depth_representatives(depth, ncoords, inverse, cent):
    """Per voxel, the first pixel (in pixel order) nearest its centroid."""
    h, w = depth.shape
    n_vox = cent.shape[0]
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
    return rep


def voxel_grid(points: np.ndarray, leaf: float) -> VoxelGrid:
    """Downsample ``points`` (N, 3) to one centroid per occupied cubic voxel of side
    ``leaf`` (metres; voxels are aligned on multiples of ``leaf``).  Non-finite points
    are dropped (``inverse`` -1).

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The points, metres.
    leaf : float
        Voxel side, metres.

    Returns
    -------
    VoxelGrid
        The downsampled cloud.

    Raises
    ------
    ValueError
        If ``leaf`` is not positive.
    """
    if not leaf > 0:
        raise ValueError(f"voxel leaf size must be positive, got {leaf!r}")
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    cent, counts, rep, inverse, z2 = _voxel_grid_points(pts, float(leaf))
    return VoxelGrid(cent, counts, rep, inverse, z2)


def depth_voxel_grid(depth: np.ndarray, normalized_coordinates: np.ndarray, leaf: float,
                     min_depth: float = 0.0, max_depth: float = np.inf) -> VoxelGrid:
    """Voxel grid of the camera-frame cloud of a z-depth image in one pass.

    ``normalized_coordinates`` is the (H, W, 2) ``(x/z, y/z)`` of each pixel
    (:attr:`bayestrack.geometry.Camera.normalized_coordinates`).  Pixels whose depth is
    outside ``[min_depth, max_depth]`` (the pass-through filter; 0 and NaN are always
    out) are skipped.  Indices in ``representative`` and ``inverse`` are flat pixel
    indices ``v * W + u``.  Equal to :func:`voxel_grid` on the back-projected cloud.

    Parameters
    ----------
    depth : numpy.ndarray of float32 or float64, shape (H, W)
        z-depth, metres.
    normalized_coordinates : array_like, shape (H, W, 2)
        ``(x/z, y/z)`` per pixel.
    leaf : float
        Voxel side, metres.
    min_depth, max_depth : float, optional
        The pass-through range.

    Returns
    -------
    VoxelGrid
        The downsampled cloud.

    Raises
    ------
    ValueError
        If ``leaf`` is not positive or the shapes do not match.
    """
    if not leaf > 0:
        raise ValueError(f"voxel leaf size must be positive, got {leaf!r}")
    depth = np.ascontiguousarray(depth)
    if depth.dtype not in (np.float32, np.float64):
        depth = depth.astype(np.float32)
    nc = np.ascontiguousarray(normalized_coordinates, dtype=np.float64)
    if nc.shape != depth.shape + (2,):
        raise ValueError(f"normalized coordinates {nc.shape} do not match depth {depth.shape}")
    if nc.flags.writeable:
        # Kept for the representatives, which may be asked for later.
        nc = nc.copy()
    lo = max(float(min_depth), np.nextafter(0.0, 1.0))
    cent, counts, inverse, z2 = _voxel_grid_depth(depth, nc, float(leaf), lo, float(max_depth))
    # The representatives are found when asked for, from a copy of the depth (the
    # caller may reuse its buffer for the next frame).
    kept_depth = depth.copy()
    return VoxelGrid(cent, counts,
                     lambda: _depth_representatives(kept_depth, nc, inverse, cent),
                     inverse, z2)


def pass_through(values: np.ndarray, low: float = -np.inf, high: float = np.inf) -> np.ndarray:
    """Mask of the finite ``values`` within ``[low, high]`` (PCL's PassThrough on one
    field, e.g. the z-depth column for the sensor's range).

    Parameters
    ----------
    values : array_like
        The field's values.
    low, high : float, optional
        The kept range.

    Returns
    -------
    numpy.ndarray of bool
        The mask.
    """
    values = np.asarray(values)
    with np.errstate(invalid="ignore"):
        return np.isfinite(values) & (values >= low) & (values <= high)


@njit(cache=True)
def _cell_lists(points, lo, cell, nx, ny, nz):
    """Points sorted by their cell of a dense ``nx x ny x nz`` grid of side ``cell``
    from ``lo``: ``order`` and, per cell, ``start[c]:start[c + 1]`` into it."""
    n = points.shape[0]
    cid = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    for i in range(n):
        ix = min(int((points[i, 0] - lo[0]) / cell), nx - 1)
        iy = min(int((points[i, 1] - lo[1]) / cell), ny - 1)
        iz = min(int((points[i, 2] - lo[2]) / cell), nz - 1)
        cid[i] = (ix * ny + iy) * nz + iz
        start[cid[i] + 1] += 1
    for c in range(nx * ny * nz):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[cid[i]]] = i
        fill[cid[i]] += 1
    return order, start


@njit(cache=True, inline="always")
def _keep_nearest(best, d2):
    """Insert ``d2`` into ``best``, the k smallest squared distances so far in ascending
    order (the largest drops out); returns the new k-th.  The caller has checked
    ``d2 < best[-1]``.  Without branches: each entry becomes the smaller of itself and
    the larger of its left neighbour and ``d2`` (the same values as shifting the larger
    ones up; a loop stopping at ``d2``'s place mispredicts its exit on every insertion)."""
    for b in range(best.shape[0] - 1, 0, -1):
        best[b] = min(best[b], max(best[b - 1], d2))
    best[0] = min(best[0], d2)
    return best[best.shape[0] - 1]


@njit(cache=True)
def _within_visited(qx, qy, qz, cx, cy, cz, r, lo, cell, nx, ny, nz, worst):
    """Whether squared distance ``worst`` from ``q`` (in cell ``c``) is below that of
    every point outside the cube of cells within ``r`` of ``c``: unvisited points lie
    beyond a face of the cube that has cells behind it (the margin covers the rounding
    of the binning); with no such face the whole grid has been visited."""
    bound = np.inf
    if cx - r > 0:
        bound = min(bound, qx - (lo[0] + (cx - r) * cell))
    if cx + r < nx - 1:
        bound = min(bound, lo[0] + (cx + r + 1) * cell - qx)
    if cy - r > 0:
        bound = min(bound, qy - (lo[1] + (cy - r) * cell))
    if cy + r < ny - 1:
        bound = min(bound, lo[1] + (cy + r + 1) * cell - qy)
    if cz - r > 0:
        bound = min(bound, qz - (lo[2] + (cz - r) * cell))
    if cz + r < nz - 1:
        bound = min(bound, lo[2] + (cz + r + 1) * cell - qz)
    if bound == np.inf:
        return True
    bound -= 1e-9 * cell
    return bound > 0 and worst < bound * bound


@njit(cache=True)
def _knn_query(ii, sp, start, lo, cell, nx, ny, nz, best, first_shell=0):
    """Squared distances, ascending, from sorted point ``ii`` to its ``len(best)``
    nearest other points, into ``best``.

    The query visits the cells in growing cubic shells around its own until its k-th
    distance is below the distance to the nearest face of the visited cube that has
    cells beyond it, so the result is exact whatever ``cell`` (which only sets the
    speed).  With ``first_shell`` r > 0, ``best`` already holds the nearest among the
    cube of shells below r and the search goes on from shell r (the same set of
    candidates, so the same distances)."""
    k = best.shape[0]
    if first_shell == 0:
        for b in range(k):
            best[b] = np.inf
    worst = best[k - 1]
    qx, qy, qz = sp[ii, 0], sp[ii, 1], sp[ii, 2]
    cx = min(int((qx - lo[0]) / cell), nx - 1)
    cy = min(int((qy - lo[1]) / cell), ny - 1)
    cz = min(int((qz - lo[2]) / cell), nz - 1)
    r = first_shell
    while True:
        for gx in range(max(cx - r, 0), min(cx + r, nx - 1) + 1):
            x_face = gx == cx - r or gx == cx + r
            for gy in range(max(cy - r, 0), min(cy + r, ny - 1) + 1):
                # Inside the shell's x and y faces only its two z faces are new.
                step = 1 if (x_face or gy == cy - r or gy == cy + r or r == 0) else 2 * r
                for gz in range(cz - r, cz + r + 1, step):
                    if gz < 0 or gz >= nz:
                        continue
                    c = (gx * ny + gy) * nz + gz
                    for j in range(start[c], start[c + 1]):
                        if j == ii:
                            continue
                        # scipy's order of operations, so the distances agree to the bit.
                        dx = qx - sp[j, 0]
                        dy = qy - sp[j, 1]
                        dz = qz - sp[j, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < worst:
                            worst = _keep_nearest(best, d2)
        if _within_visited(qx, qy, qz, cx, cy, cz, r, lo, cell, nx, ny, nz, worst):
            return
        r += 1


@njit(cache=True)
def _knn_grid(points, cell):
    """The points sorted by cell (``sp``, ``order``), the cell bounds ``start``, the
    grid's corner ``lo`` and dimensions."""
    n = points.shape[0]
    lo = np.empty(3)
    dims = np.empty(3, dtype=np.int64)
    for a in range(3):
        lo[a] = points[:, a].min()
        dims[a] = int((points[:, a].max() - lo[a]) / cell) + 1
    order, start = _cell_lists(points, lo, cell, dims[0], dims[1], dims[2])
    sp = np.empty((n, 3))
    for ii in range(n):
        for a in range(3):
            sp[ii, a] = points[order[ii], a]
    return sp, order, start, lo, dims


@njit(cache=True)
def _knn_distances(points, k, cell, fallback_shell=2):
    """Distances to the ``k`` nearest other points of each point, ascending, cell by
    cell: the points of the 3x3x3 cells around a cell are gathered once for all the
    queries in it, and a query whose k-th distance is not within that cube's faces
    (few: isolated points) continues with :func:`_knn_query`'s growing shells from
    ``fallback_shell`` (2: on from the cube scanned; 0 starts over, as the previous
    search did, which the benchmark times).

    The gathered points are kept one array per coordinate, the cell's own first, and a
    query's squared distances to all of them computed in a loop of their own, which
    numba vectorises; only then are the k smallest picked.  The query's own entry is
    set to infinity rather than tested for in the loop."""
    sp, order, start, lo, dims = _knn_grid(points, cell)
    nx, ny, nz = dims[0], dims[1], dims[2]
    n = points.shape[0]
    out = np.empty((n, k))
    best = np.empty(k)
    near_x = np.empty(n)
    near_y = np.empty(n)
    near_z = np.empty(n)
    d2s = np.empty(n)
    for c in range(nx * ny * nz):
        if start[c] == start[c + 1]:
            continue
        cx = c // (ny * nz)
        cy = (c // nz) % ny
        cz = c % nz
        # The cell's own points first: the nearest are most often among them, so the
        # k-th distance falls early and later points are seldom inserted.  Sorted
        # point j of the cell is gathered point j + own.
        m = 0
        for j in range(start[c], start[c + 1]):
            near_x[m] = sp[j, 0]
            near_y[m] = sp[j, 1]
            near_z[m] = sp[j, 2]
            m += 1
        own = -start[c]
        for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
            for gy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
                column = (gx * ny + gy) * nz
                for gz in range(max(cz - 1, 0), min(cz + 1, nz - 1) + 1):
                    if gx == cx and gy == cy and gz == cz:
                        continue
                    for j in range(start[column + gz], start[column + gz + 1]):
                        near_x[m] = sp[j, 0]
                        near_y[m] = sp[j, 1]
                        near_z[m] = sp[j, 2]
                        m += 1
        for ii in range(start[c], start[c + 1]):
            qx, qy, qz = sp[ii, 0], sp[ii, 1], sp[ii, 2]
            for t in range(m):
                # scipy's order of operations, so the distances agree to the bit.
                dx = qx - near_x[t]
                dy = qy - near_y[t]
                dz = qz - near_z[t]
                d2s[t] = dx * dx + dy * dy + dz * dz
            d2s[own + ii] = np.inf
            for b in range(k):
                best[b] = np.inf
            worst = np.inf
            for t in range(m):
                if d2s[t] < worst:
                    worst = _keep_nearest(best, d2s[t])
            if not _within_visited(qx, qy, qz, cx, cy, cz, 1, lo, cell, nx, ny, nz, worst):
                _knn_query(ii, sp, start, lo, cell, nx, ny, nz, best, fallback_shell)
            for b in range(k):
                out[order[ii], b] = np.sqrt(best[b])
    return out


@njit(cache=True, parallel=True)
def _knn_distances_threaded(points, k, cell):
    """:func:`_knn_distances` with the queries on numba's threads: each writes only its
    own row, so the result does not depend on the thread count."""
    sp, order, start, lo, dims = _knn_grid(points, cell)
    out = np.empty((points.shape[0], k))
    for ii in numba.prange(points.shape[0]):
        best = np.empty(k)
        _knn_query(ii, sp, start, lo, cell, dims[0], dims[1], dims[2], best)
        for b in range(k):
            out[order[ii], b] = np.sqrt(best[b])
    return out


@njit(cache=True)
def _knn_cell(points, cell_points):
    """The grid search's cell (it sets only the speed: the search is exact whatever the
    cell).  First about one cell per point over the bounding box, a flat or
    degenerate box getting cells as large as it takes to keep the grid within 4 cells
    per point; with ``cell_points`` > 0 that cell is then shrunk for a cloud that fills
    its box unevenly.  On a surface cloud such as a voxelised depth image (walls,
    bodies) the volume cell holds some 20 points, so a query scans some 150 for its k
    nearest; cells shrunk (as a surface's, by the square root) to about
    ``cell_points`` points each scan some 40 and need the next shell rarely.  The grid
    stays within 16 cells per point."""
    n = points.shape[0]
    lo = np.empty(3)
    extent = np.empty(3)
    for a in range(3):
        lo[a] = points[:, a].min()
        extent[a] = points[:, a].max() - lo[a]
    top = max(extent[0], extent[1], extent[2])
    cell = np.cbrt(extent[0] * extent[1] * extent[2] / n)
    if not cell > 0:
        cell = top / n if top > 0 else 1.0
    while _grid_size(extent, cell) > 4 * n + 64:
        cell *= 1.5
    if cell_points <= 0:
        return cell
    nx = int(extent[0] / cell) + 1
    ny = int(extent[1] / cell) + 1
    nz = int(extent[2] / cell) + 1
    seen = np.zeros(nx * ny * nz, dtype=np.bool_)
    occupied = 0
    for i in range(n):
        ix = min(int((points[i, 0] - lo[0]) / cell), nx - 1)
        iy = min(int((points[i, 1] - lo[1]) / cell), ny - 1)
        iz = min(int((points[i, 2] - lo[2]) / cell), nz - 1)
        c = (ix * ny + iy) * nz + iz
        if not seen[c]:
            seen[c] = True
            occupied += 1
    per_cell = n / occupied
    if per_cell > cell_points:
        shrunk = cell * np.sqrt(cell_points / per_cell)
        if _grid_size(extent, shrunk) <= 16 * n + 64:
            cell = shrunk
    return cell


@njit(cache=True)
def _grid_size(extent, cell):
    """Cells of the grid of side ``cell`` over a box of ``extent`` (as a float: it
    may overflow an integer)."""
    size = 1.0
    for a in range(3):
        size *= np.floor(extent[a] / cell) + 1
    return size


# Points per occupied cell the grid search aims at (timed on the pcl-five-people frame's
# voxels: 3-6 are equally fast, twice as fast as 20).
_KNN_CELL_POINTS = 4.0


def knn_distances(points: np.ndarray, k: int) -> np.ndarray:
    """Distances from each point to its ``k`` nearest other points, ascending: the
    same values, bit for bit, as scipy's ``cKDTree(points).query(points, k + 1)``
    without its first column, from a grid of cells of a few points each; the queries
    run on numba's threads (``NUMBA_NUM_THREADS``), with the same result whatever
    their number.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The points (N > k).
    k : int
        Neighbours per point.

    Returns
    -------
    numpy.ndarray, shape (N, k)
        The distances.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    if not 0 < k < n:
        raise ValueError(f"need 0 < k < number of points, got k={k} for {n} points")
    cell = _knn_cell(pts, _KNN_CELL_POINTS)
    # One thread: the serial kernel (a parallel one's scheduling costs more than it
    # saves there).
    kernel = _knn_distances_threaded if numba.get_num_threads() > 1 else _knn_distances
    return kernel(pts, int(k), cell)


def statistical_outlier_removal(points: np.ndarray, k: int = 8, std_mul: float = 2.0
                                ) -> np.ndarray:
    """Mask of the inliers of PCL's StatisticalOutlierRemoval.

    For each point the mean distance to its ``k`` nearest neighbours (itself excluded,
    :func:`knn_distances`, which equals a k-d tree's to the bit) is computed; points
    whose mean distance exceeds the mean of those distances plus ``std_mul`` standard
    deviations over the cloud are outliers.  The queries run on numba's threads
    (``NUMBA_NUM_THREADS``); each point's neighbours are its own query, so the mask is
    the same whatever the number.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The points.
    k : int, optional
        Neighbours per point.
    std_mul : float, optional
        Threshold in standard deviations.

    Returns
    -------
    numpy.ndarray of bool, shape (N,)
        The inlier mask (all True when there are at most ``k`` points).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    if n <= k:
        return np.ones(n, dtype=bool)
    mean_d = knn_distances(pts, k).mean(axis=1)
    # PCL uses the sample standard deviation (n - 1).
    threshold = mean_d.mean() + std_mul * mean_d.std(ddof=1)
    return mean_d <= threshold


@njit(cache=True)
def _group_bounds(voxel_counts, voxel_label, n_groups):
    """Counting sort's bounds: group g's points go to ``counts[g]:counts[g + 1]``.
    Summed over the voxels (each knows how many points it has), not the points."""
    counts = np.zeros(n_groups + 1, dtype=np.int64)
    for j in range(voxel_label.shape[0]):
        if voxel_label[j] >= 0:
            counts[voxel_label[j] + 1] += voxel_counts[j]
    for g in range(n_groups):
        counts[g + 1] += counts[g]
    return counts


@njit(cache=True)
def _group_by_label(inverse, voxel_counts, voxel_label, n_groups):
    counts = _group_bounds(voxel_counts, voxel_label, n_groups)
    out = np.empty(counts[n_groups], dtype=np.int64)
    fill = counts[:n_groups].copy()
    for i in range(inverse.shape[0]):
        j = inverse[i]
        if j >= 0 and voxel_label[j] >= 0:
            g = voxel_label[j]
            out[fill[g]] = i
            fill[g] += 1
    return out, counts


def points_of_voxel_groups(grid: VoxelGrid, voxel_label: np.ndarray, n_groups: int
                           ) -> list[np.ndarray]:
    """For each group ``g < n_groups``, the input points (flat pixel indices for a
    depth image, ascending) whose voxel has ``voxel_label == g`` (-1: no group).

    Parameters
    ----------
    grid : VoxelGrid
        The voxel grid.
    voxel_label : array_like of int, shape (M,)
        Group of each voxel.
    n_groups : int
        Number of groups.

    Returns
    -------
    list of numpy.ndarray
        Input point indices per group.
    """
    label = np.ascontiguousarray(voxel_label, dtype=np.int64)
    out, bounds = _group_by_label(grid.inverse, grid.counts, label, int(n_groups))
    return [out[bounds[g]:bounds[g + 1]] for g in range(n_groups)]


@njit(cache=True)
def _group_pixels(inverse, voxel_counts, voxel_label, n_groups, depth):
    """:func:`_group_by_label` over an image's pixels, straight to rows ``(v, u)``
    (int32) and float64 depths (the nested loops give ``v`` and ``u`` without a
    division per pixel)."""
    h, w = depth.shape
    counts = _group_bounds(voxel_counts, voxel_label, n_groups)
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


def pixels_of_voxel_groups(grid: VoxelGrid, voxel_label: np.ndarray, n_groups: int,
                           depth: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each group of :func:`points_of_voxel_groups` on the voxel grid of the depth
    image ``depth``, its pixels as rows ``(v, u)`` and their depths.

    Parameters
    ----------
    grid : VoxelGrid
        The voxel grid of ``depth`` (:func:`depth_voxel_grid`).
    voxel_label : array_like of int, shape (M,)
        Group of each voxel (-1: no group).
    n_groups : int
        Number of groups.
    depth : numpy.ndarray, shape (H, W)
        The depth image.

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        Per group, the (N, 2) int32 pixel rows (ascending flat index) and the (N,)
        float64 depths.
    """
    label = np.ascontiguousarray(voxel_label, dtype=np.int64)
    rows, z, bounds = _group_pixels(grid.inverse, grid.counts, label, int(n_groups),
                                    np.ascontiguousarray(depth))
    return [(rows[bounds[g]:bounds[g + 1]], z[bounds[g]:bounds[g + 1]])
            for g in range(n_groups)]


@njit(cache=True)
def _hole_z2(inverse, voxel_label, n_groups, depth, min_neighbours):
    h, w = depth.shape
    out = np.zeros(n_groups)
    groups = np.empty(4, dtype=np.int64)  # the grouped 4-neighbours' groups
    z2 = np.empty(4)                       # and their z^2, in the neighbours' order
    for v in range(h):
        for u in range(w):
            j = inverse[v * w + u]
            if j >= 0 and voxel_label[j] >= 0:
                continue
            m = 0
            for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                vv, uu = v + dv, u + du
                if vv < 0 or vv >= h or uu < 0 or uu >= w:
                    continue
                k = inverse[vv * w + uu]
                if k < 0 or voxel_label[k] < 0:
                    continue
                groups[m] = voxel_label[k]
                z2[m] = depth[vv, uu] ** 2
                m += 1
            if m == 0 or m < min_neighbours:
                continue
            # the group most of them are in (the first such, in the neighbours' order)
            best, most, best_z2 = -1, 0, 0.0
            for i in range(m):
                count, total = 0, 0.0
                for other in range(m):
                    if groups[other] == groups[i]:
                        count += 1
                        total += z2[other]
                if count > most:
                    best, most, best_z2 = groups[i], count, total
            if most >= min_neighbours:
                out[best] += best_z2 / most
    return out


def hole_z2(grid: VoxelGrid, voxel_label: np.ndarray, n_groups: int, depth: np.ndarray,
            min_neighbours: int = 2) -> np.ndarray:
    """Per group of :func:`pixels_of_voxel_groups`, the summed squared z-depth of the
    pixels that are not the group's but lie inside its silhouette: at least
    ``min_neighbours`` of their 4-neighbours are the group's pixels (a dropout or a
    flying pixel on the body, which the sensor did not measure there), each at the
    mean squared depth of those neighbours.  ``pixel_surface`` of it is the surface
    the group's own pixels leave out; a pixel beside a convex silhouette has one
    neighbour in it and is not counted.

    Parameters
    ----------
    grid : VoxelGrid
        The voxel grid of ``depth`` (:func:`depth_voxel_grid`).
    voxel_label : array_like of int, shape (M,)
        Group of each voxel (-1: no group).
    n_groups : int
        Number of groups.
    depth : numpy.ndarray, shape (H, W)
        The depth image.
    min_neighbours : int, optional
        4-neighbours of a group that put a pixel inside its silhouette.

    Returns
    -------
    numpy.ndarray, shape (n_groups,)
        Squared z-depths summed per group, square metres.
    """
    label = np.ascontiguousarray(voxel_label, dtype=np.int64)
    return _hole_z2(grid.inverse, label, int(n_groups),
                    np.ascontiguousarray(depth, dtype=np.float64), int(min_neighbours))
