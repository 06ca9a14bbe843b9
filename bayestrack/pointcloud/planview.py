"""Plan-view maps of a cluster, the Gaussian person score and furniture rejection.

Plan-view statistics follow Harville (2004, "Stereo person tracking with adaptive
plan-view templates of height and occupancy statistics"): points are binned on a grid
of ground cells; the *occupancy* map sums the area each pixel covers on a surface
facing the camera (``z^2 / (fx fy)``, so it does not depend on the distance) and the
*height* map keeps the highest point of each cell.  A cluster's total occupancy is the
area of its silhouette as the camera sees it; with its top height it is scored by two
Gaussians (an adult: about 0.55 m^2 from the side, 0.15 m^2 from above, and 1.70 m).

Furniture is rejected by shape, not by score: a cluster dominated by one plane
(walls, cabinet faces, table tops), one whose top band is as wide as its middle (the
flat top of a table, box or cabinet, a chair back; a person's head is much narrower
than the shoulders), or one with a large flat top (a table seen from above).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from bayestrack.pointcloud.ground import ransac_plane

__all__ = ["PlanViewMaps", "plan_view_maps", "ClusterFeatures", "cluster_features",
           "gaussian_score", "expected_occupancy", "furniture_reason"]


@dataclass
class PlanViewMaps:
    """``occupancy`` (m^2 of silhouette per cell) and ``height`` (highest point per
    cell, 0 where empty) on cells of ``cell`` metres; cell (i, j) covers
    ``origin + [i, j] * cell`` to ``origin + [i + 1, j + 1] * cell`` in ground (x, y).

    Parameters
    ----------
    occupancy, height : numpy.ndarray
        The maps.
    origin : numpy.ndarray, shape (2,)
        Ground corner of cell (0, 0).
    cell : float
        Cell side, metres.
    """

    occupancy: np.ndarray
    height: np.ndarray
    origin: np.ndarray
    cell: float

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` for ``imshow(map.T, origin='lower')``."""
        nx, ny = self.occupancy.shape
        return (self.origin[0], self.origin[0] + nx * self.cell,
                self.origin[1], self.origin[1] + ny * self.cell)


def plan_view_maps(ground_xy: np.ndarray, heights: np.ndarray, areas: np.ndarray,
                   cell: float) -> PlanViewMaps:
    """Occupancy and height maps of points at ``ground_xy`` (N, 2) with ``heights``
    above the ground and silhouette ``areas`` (N,).

    Parameters
    ----------
    ground_xy : array_like, shape (N, 2)
        Ground positions of the points.
    heights : array_like, shape (N,)
        Their heights, metres.
    areas : array_like, shape (N,)
        Their silhouette areas, m^2.
    cell : float
        Cell side, metres.

    Returns
    -------
    PlanViewMaps
        The maps.
    """
    xy = np.ascontiguousarray(ground_xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return PlanViewMaps(np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(2), float(cell))
    occ, hmap, origin = _plan_view(xy, np.ascontiguousarray(heights, dtype=np.float64),
                                   np.ascontiguousarray(areas, dtype=np.float64), float(cell))
    return PlanViewMaps(occ, hmap, origin, float(cell))


@njit(cache=True)
def _plan_view(xy, heights, areas, cell):
    """The maps of :func:`plan_view_maps` in one kernel: numpy's ``bincount`` (sums in
    point order from 0) and ``maximum.at`` (from 0), with its binning arithmetic, so
    the maps are the same to the bit; its dozen calls cost more than a cluster's few
    hundred points."""
    n = xy.shape[0]
    origin = np.empty(2)
    for a in range(2):
        origin[a] = np.floor(xy[:, a].min() / cell) * cell
    ij = np.empty((n, 2), dtype=np.int64)
    shape = np.zeros(2, dtype=np.int64)
    for i in range(n):
        for a in range(2):
            ij[i, a] = np.int64(np.floor((xy[i, a] - origin[a]) / cell))
            shape[a] = max(shape[a], ij[i, a] + 1)
    occ = np.zeros((shape[0], shape[1]))
    hmap = np.zeros((shape[0], shape[1]))
    for i in range(n):
        r, c = ij[i, 0], ij[i, 1]
        occ[r, c] += areas[i]
        hmap[r, c] = np.maximum(hmap[r, c], heights[i])
    return occ, hmap, origin


@dataclass
class ClusterFeatures:
    """What the score and the furniture tests look at.

    ``height`` top of the cluster above the ground; ``occupancy`` silhouette area
    (m^2, the sum of the occupancy map); ``width`` 5-95 % extent along the cluster's
    principal ground axis; ``top_width_ratio`` the same extent for the points within
    ``head_band`` of the top over that of the points below them and above 30 % of the
    height; ``flat_top_area`` plan-view area of the cells whose highest point is within
    ``flat_tolerance`` of the top; ``plane_fraction`` the share of points within
    ``plane_tolerance`` of the best RANSAC plane (NaN when not computed).

    Parameters
    ----------
    n_points : int
        Number of points.
    height, occupancy, width, top_width_ratio, flat_top_area : float
        As above.
    plane_fraction : float, optional
        As above.
    """

    n_points: int
    height: float
    occupancy: float
    width: float
    top_width_ratio: float
    flat_top_area: float
    plane_fraction: float = float("nan")


@njit(cache=True)
def _linear_percentile(ordered, q):
    """numpy's default ("linear") percentile of the sorted ``ordered`` at fraction
    ``q``, with numpy's operations (its two-sided lerp), so that it agrees to the bit."""
    n = ordered.shape[0]
    virtual = (n - 1) * q
    below = np.floor(virtual)
    if virtual >= n - 1:
        return ordered[n - 1]
    a = ordered[int(below)]
    b = ordered[int(below) + 1]
    gamma = virtual - below
    if gamma >= 0.5:
        return b - (b - a) * (1 - gamma)
    return a + (b - a) * gamma


@njit(cache=True)
def _percentile_span(values):
    ordered = np.sort(values)
    return _linear_percentile(ordered, 0.95) - _linear_percentile(ordered, 0.05)


def _extent(values: np.ndarray) -> float:
    """5-95 % extent, ``np.diff(np.percentile(values, [5, 95]))`` (one sort in numba:
    numpy's percentile costs more in overhead than the cluster's few hundred values)."""
    if len(values) < 2:
        return 0.0
    return float(_percentile_span(np.ascontiguousarray(values, dtype=np.float64)))


def cluster_features(ground_xy: np.ndarray, heights: np.ndarray,
                     maps: PlanViewMaps, across: np.ndarray | None = None,
                     head_band: float = 0.20, flat_tolerance: float = 0.05
                     ) -> ClusterFeatures:
    """:class:`ClusterFeatures` of one cluster (``plane_fraction`` left NaN; see
    :func:`furniture_reason`).  Widths are measured along the ground direction
    ``across`` (unit 2-vector; the detector passes the one perpendicular to the line
    of sight, so widths are silhouette widths), by default the principal axis.

    Parameters
    ----------
    ground_xy : array_like, shape (N, 2)
        Ground positions of the cluster's points.
    heights : array_like, shape (N,)
        Their heights.
    maps : PlanViewMaps
        The cluster's maps.
    across : array_like, shape (2,), optional
        Ground direction of the widths.
    head_band, flat_tolerance : float, optional
        As in :class:`~bayestrack.pointcloud.detection.DetectorConfig`.

    Returns
    -------
    ClusterFeatures
        The features.
    """
    xy = np.asarray(ground_xy, dtype=np.float64)
    h = np.asarray(heights, dtype=np.float64)
    top = float(h.max())
    if across is None:
        if len(xy) >= 3:
            c = xy - xy.mean(axis=0)
            _, vecs = np.linalg.eigh(c.T @ c)
            across = vecs[:, 1]
        else:
            across = np.array([1.0, 0.0])
    s = xy @ np.asarray(across, dtype=np.float64)
    head = h >= top - head_band
    # The body below the head band: from the front the torso, from above the shoulders
    # (a steep view sees the side of the torso only as a thin, sparsely sampled band).
    mid = (h >= 0.3 * top) & ~head
    w_mid = _extent(s[mid])
    ratio = _extent(s[head]) / w_mid if w_mid > 0 else np.inf
    occupied = maps.occupancy > 0
    flat = occupied & (maps.height >= top - flat_tolerance)
    return ClusterFeatures(len(h), top, float(maps.occupancy.sum()), _extent(s), float(ratio),
                           float(flat.sum() * maps.cell ** 2))


def expected_occupancy(elevation: float, side: float, top: float) -> float:
    """Silhouette area of a person seen at ``elevation`` radians above the horizontal:
    an upright body projects ``side`` (its area seen from the front) times
    ``cos(elevation)`` plus ``top`` (seen from straight above) times
    ``sin(elevation)``.

    Parameters
    ----------
    elevation : float
        Elevation angle, radians (clipped to [0, pi/2]).
    side, top : float
        Silhouette areas from the side and from above, m^2.

    Returns
    -------
    float
        The expected area, m^2.
    """
    e = float(np.clip(elevation, 0.0, np.pi / 2))
    return side * np.cos(e) + top * np.sin(e)


def gaussian_score(occupancy: float, height: float, mu_o: float, sigma_o: float,
                   mu_h: float, sigma_h: float) -> float:
    """``exp(-(o - mu_o)^2 / 2 sigma_o^2) * exp(-(h - mu_h)^2 / 2 sigma_h^2)`` for a
    cluster's occupancy ``o`` (silhouette area) and height ``h``, in [0, 1].

    Parameters
    ----------
    occupancy, height : float
        The cluster's silhouette area (m^2) and height (m).
    mu_o, sigma_o : float
        Mean and spread of a person's area.
    mu_h, sigma_h : float
        Mean and spread of a person's height.

    Returns
    -------
    float
        The score.
    """
    zo = (occupancy - mu_o) / sigma_o
    zh = (height - mu_h) / sigma_h
    return float(np.exp(-0.5 * (zo * zo + zh * zh)))


def furniture_reason(points: np.ndarray, features: ClusterFeatures, rng,
                     max_plane_fraction: float = 0.7, plane_tolerance: float = 0.03,
                     max_top_width_ratio: float = 0.75, max_flat_top_area: float = 0.08,
                     ransac_iterations: int = 100) -> str | None:
    """Why the cluster looks like furniture (``"flat top"``, ``"box top"``,
    ``"plane"``) or ``None`` when it does not; fills ``features.plane_fraction``.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The cluster's points.
    features : ClusterFeatures
        Its features (``plane_fraction`` is set).
    rng : numpy.random.Generator or int or None
        The RANSAC generator.
    max_plane_fraction, plane_tolerance, max_top_width_ratio, max_flat_top_area : float, optional
        The tests' thresholds (:class:`~bayestrack.pointcloud.detection.DetectorConfig`).
    ransac_iterations : int, optional
        Hypotheses of the plane test.

    Returns
    -------
    str or None
        The reason.
    """
    if features.flat_top_area >= max_flat_top_area:
        return "flat top"
    if features.top_width_ratio >= max_top_width_ratio:
        return "box top"
    _, inliers = ransac_plane(points, plane_tolerance, rng=rng, iterations=ransac_iterations)
    features.plane_fraction = float(inliers.mean()) if len(inliers) else 0.0
    if features.plane_fraction >= max_plane_fraction:
        return "plane"
    return None
