"""Mean-shift clustering of ground-projected points.

With a flat (uniform disc) kernel of radius ``h`` each mean-shift step moves a point to
the mean of the data within ``h`` of it; that step is the gradient-ascent step of the
kernel density estimate with the Epanechnikov kernel of bandwidth ``h`` (the flat
kernel is the Epanechnikov kernel's "shadow", Cheng 1995; Comaniciu & Meer 2002), so
the fixed points are the modes of the Epanechnikov density.  The algorithm and its
post-processing follow scikit-learn's ``MeanShift`` (bin seeding, a stop at 1e-3 h,
duplicate modes within ``h`` merged into the one with more support, points labelled
by the nearest mode) so the two can be checked against each other; the climbing runs
in numba over a uniform grid of cell ``h``, so each step visits only 3x3 cells.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["MeanShiftResult", "mean_shift", "bin_seeds"]


@dataclass
class MeanShiftResult:
    """Modes (K, 2) sorted by decreasing support, the support of each (points within
    the bandwidth of the mode), and the label (index of the nearest mode, or -1 when
    farther than ``max_label_distance``) of each input point.

    Parameters
    ----------
    modes : numpy.ndarray, shape (K, 2)
        The modes.
    support : numpy.ndarray of int64, shape (K,)
        Points within the bandwidth of each.
    labels : numpy.ndarray of int64, shape (N,)
        Mode of each point, -1 for none.
    """

    modes: np.ndarray
    support: np.ndarray
    labels: np.ndarray


def bin_seeds(points: np.ndarray, bin_size: float, min_bin_freq: int = 1) -> np.ndarray:
    """Seeds at the centres ``round(p / bin_size) * bin_size`` of the grid bins holding
    at least ``min_bin_freq`` points (scikit-learn's ``get_bin_seeds``).

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Ground points.
    bin_size : float
        Bin side, metres.
    min_bin_freq : int, optional
        Fewest points of a bin that gives a seed.

    Returns
    -------
    numpy.ndarray, shape (S, 2)
        The seeds.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return np.empty((0, 2))
    return _bin_seeds(pts, float(bin_size), int(min_bin_freq))


@njit(cache=True)
def _bin_seeds(points, bin_size, min_bin_freq):
    """:func:`bin_seeds` in one kernel: the bins' int64 keys sorted and counted in
    runs, as ``np.unique(return_counts=True)`` lists them (numpy's calls cost more than
    the few thousand points)."""
    n = points.shape[0]
    b = np.empty((n, 2), dtype=np.int64)
    for i in range(n):
        for a in range(2):
            b[i, a] = np.int64(np.round(points[i, a] / bin_size))
    lo0 = b[:, 0].min()
    lo1 = b[:, 1].min()
    span = b[:, 1].max() - lo1 + 1
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        keys[i] = (b[i, 0] - lo0) * span + (b[i, 1] - lo1)
    keys = np.sort(keys)
    cells = np.empty((n, 2))
    m = 0
    run = 0
    for i in range(n):
        run += 1
        if i == n - 1 or keys[i + 1] != keys[i]:
            if run >= min_bin_freq:
                cells[m, 0] = np.float64(keys[i] // span + lo0) * bin_size
                cells[m, 1] = np.float64(keys[i] % span + lo1) * bin_size
                m += 1
            run = 0
    return cells[:m].copy()


@njit(cache=True)
def _climb(points, seeds, bandwidth, max_iter):
    n, dim = points.shape
    # Grid of cell = bandwidth: every point within the bandwidth of x is in the 3x3
    # cells around x's cell.
    lo0 = points[:, 0].min()
    lo1 = points[:, 1].min()
    nx = int((points[:, 0].max() - lo0) / bandwidth) + 1
    ny = int((points[:, 1].max() - lo1) / bandwidth) + 1
    cell = np.empty(n, dtype=np.int64)
    for i in range(n):
        cell[i] = (int((points[i, 0] - lo0) / bandwidth) * ny
                   + int((points[i, 1] - lo1) / bandwidth))
    order = np.argsort(cell, kind="mergesort")
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    sorted_pts = points[order]
    r2 = bandwidth * bandwidth
    stop2 = (1e-3 * bandwidth) ** 2
    m = seeds.shape[0]
    modes = np.empty((m, 2))
    support = np.zeros(m, dtype=np.int64)
    for s in range(m):
        x0 = seeds[s, 0]
        x1 = seeds[s, 1]
        it = 0
        while True:
            cx = int(np.floor((x0 - lo0) / bandwidth))
            cy = int(np.floor((x1 - lo1) / bandwidth))
            s0 = 0.0
            s1 = 0.0
            cnt = 0
            for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
                for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
                    c = gx * ny + gy
                    for k in range(start[c], start[c + 1]):
                        d0 = sorted_pts[k, 0] - x0
                        d1 = sorted_pts[k, 1] - x1
                        if d0 * d0 + d1 * d1 <= r2:
                            s0 += sorted_pts[k, 0]
                            s1 += sorted_pts[k, 1]
                            cnt += 1
            if cnt == 0:
                break
            m0 = s0 / cnt
            m1 = s1 / cnt
            shift2 = (m0 - x0) ** 2 + (m1 - x1) ** 2
            x0 = m0
            x1 = m1
            if shift2 <= stop2 or it == max_iter:
                break
            it += 1
        modes[s, 0] = x0
        modes[s, 1] = x1
        support[s] = cnt
    return modes, support


@njit(cache=True)
def _nearest_mode(points, modes, max_distance):
    """Index of the nearest mode of each point (the first on a tie), -1 when it is
    farther than ``max_distance``; the distance is computed as scipy's k-d tree does
    (``sqrt(dx^2 + dy^2)``), so the cut agrees with it to the bit."""
    n = points.shape[0]
    labels = np.empty(n, dtype=np.int64)
    for i in range(n):
        best = np.inf
        arg = -1
        for m in range(modes.shape[0]):
            d0 = points[i, 0] - modes[m, 0]
            d1 = points[i, 1] - modes[m, 1]
            d2 = d0 * d0 + d1 * d1
            if d2 < best:
                best = d2
                arg = m
        labels[i] = arg if np.sqrt(best) <= max_distance else -1
    return labels


@njit(cache=True)
def _distinct_modes(modes, support, bandwidth):
    """The converged points with support, each distinct one once (with the support of
    its first seed, as ``np.unique(axis=0, return_index=True)`` picks), ordered as
    scikit-learn orders them: by support, then by coordinates, descending; then those
    within ``bandwidth`` of a mode of larger support dropped (the squared distance
    against the squared radius, as scipy's ``query_ball_point`` compares them).  One
    kernel: the few dozen modes made numpy's and scipy's calls the cost."""
    keep = np.nonzero(support > 0)[0]
    # Stable sorts, last key first: rows by (x, y), equal rows by seed.
    by = keep[np.argsort(modes[keep, 1], kind="mergesort")]
    by = by[np.argsort(modes[by, 0], kind="mergesort")]
    first = np.empty(by.shape[0], dtype=np.int64)
    m = 0
    for t in range(by.shape[0]):
        i = by[t]
        if m == 0 or not (modes[i, 0] == modes[first[m - 1], 0]
                          and modes[i, 1] == modes[first[m - 1], 1]):
            first[m] = i
            m += 1
    first = first[:m]
    order = first[np.argsort(-modes[first, 1], kind="mergesort")]
    order = order[np.argsort(-modes[order, 0], kind="mergesort")]
    order = order[np.argsort(-support[order], kind="mergesort")]
    r2 = bandwidth * bandwidth
    unique = np.ones(m, dtype=np.bool_)
    for a in range(m):
        if not unique[a]:
            continue
        i = order[a]
        for b in range(m):
            j = order[b]
            d0 = modes[j, 0] - modes[i, 0]
            d1 = modes[j, 1] - modes[i, 1]
            if d0 * d0 + d1 * d1 <= r2:
                unique[b] = False
        unique[a] = True
    kept = order[unique]
    out = np.empty((kept.shape[0], 2))
    for a in range(kept.shape[0]):
        out[a, 0] = modes[kept[a], 0]
        out[a, 1] = modes[kept[a], 1]
    return out, support[kept]


def mean_shift(points: np.ndarray, bandwidth: float, seeds: np.ndarray | None = None,
               min_bin_freq: int = 1, max_iter: int = 300,
               max_label_distance: float = np.inf) -> MeanShiftResult:
    """Flat-kernel mean shift of 2-D ``points`` (N, 2) with radius ``bandwidth``.

    ``seeds`` defaults to :func:`bin_seeds` with bins of ``bandwidth`` and
    ``min_bin_freq``.  Modes closer than ``bandwidth`` to a mode of larger support are
    dropped; each point is labelled with its nearest remaining mode (-1 beyond
    ``max_label_distance``).

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Ground points, metres.
    bandwidth : float
        Kernel radius, metres.
    seeds : array_like, shape (S, 2), optional
        Starting points.
    min_bin_freq : int, optional
        Fewest points of a seed bin.
    max_iter : int, optional
        Most iterations per seed.
    max_label_distance : float, optional
        Farthest a point may be from its mode.

    Returns
    -------
    MeanShiftResult
        Modes, supports and labels.

    Raises
    ------
    ValueError
        If ``points`` is not (N, 2) or ``bandwidth`` not positive.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"mean_shift takes (N, 2) points, got shape {pts.shape}")
    if not bandwidth > 0:
        raise ValueError(f"bandwidth must be positive, got {bandwidth!r}")
    if len(pts) == 0:
        return MeanShiftResult(np.empty((0, 2)), np.empty(0, dtype=np.int64),
                               np.empty(0, dtype=np.int64))
    if seeds is None:
        seeds = bin_seeds(pts, bandwidth, min_bin_freq)
    seeds = np.ascontiguousarray(seeds, dtype=np.float64).reshape(-1, 2)
    modes, support = _climb(pts, seeds, float(bandwidth), int(max_iter))
    modes, support = _distinct_modes(modes, support, float(bandwidth))
    # A few dozen modes: a direct scan beats building and querying a tree.
    labels = _nearest_mode(pts, np.ascontiguousarray(modes), float(max_label_distance))
    return MeanShiftResult(modes, support, labels)
