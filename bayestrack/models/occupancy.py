"""Ground occupancy of back-projected foreground: the data-driven proposal.

Foreground pixels of every camera are lifted to 3D with their depth and dropped onto
the ground plane; where people stand, points pile up.  The resulting map, smoothed and
mixed with a uniform density over the area, is the one place where engines get
positions from the data: initial positions for MAP, births for RJMCMC and the
particle filter.  It never looks at ground truth.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage

from bayestrack.geometry import Area
from bayestrack.render.pack import CameraPack

__all__ = ["OccupancyMap", "occupancy_map", "evidence_bound", "point_heights", "free_above",
           "CLEARANCES", "HeightMap", "height_map", "cells_at", "CELL", "SMOOTHING"]


@dataclass
class OccupancyMap:
    """A normalised density on a grid over the area (cells of ``cell`` metres),
    ``uniform_weight`` of it spread evenly so every point of the area stays possible.

    Parameters
    ----------
    area : bayestrack.geometry.Area
        The area.
    cell : float
        Cell side, metres.
    density : numpy.ndarray, shape (ny, nx)
        The normalised density.
    evidence : numpy.ndarray, shape (ny, nx)
        Smoothed point weights before normalising.
    uniform_weight : float
        The uniform share.
    """

    area: Area
    cell: float
    density: np.ndarray  # (ny, nx), sums to 1 over cells
    evidence: np.ndarray  # (ny, nx) smoothed point counts before normalising
    uniform_weight: float
    _cdf: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.density.shape

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.shape
        xs = self.area.xmin + (np.arange(nx) + 0.5) * self.cell
        ys = self.area.ymin + (np.arange(ny) + 0.5) * self.cell
        return xs, ys

    def _cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        ix = np.floor((xy[:, 0] - self.area.xmin) / self.cell).astype(int)
        iy = np.floor((xy[:, 1] - self.area.ymin) / self.cell).astype(int)
        inside = (ix >= 0) & (iy >= 0) & (ix < self.shape[1]) & (iy < self.shape[0])
        return ix, iy, inside

    def log_density(self, xy: np.ndarray) -> np.ndarray:
        """Log density (per m^2) of the proposal at ground points (n, 2); ``-inf``
        outside the area."""
        ix, iy, inside = self._cell_of(xy)
        out = np.full(len(ix), -np.inf)
        p = self.density[iy[inside], ix[inside]]
        out[inside] = np.log(p / self.cell ** 2)
        return out

    def sample(self, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        """``n`` ground points (n, 2): a cell by its probability, uniform within it."""
        # Samplers draw one birth at a time, thousands of times per frame: the
        # cumulative table is built once, not per draw as rng.choice(p=...) would.
        if self._cdf is None:
            self._cdf = np.cumsum(self.density.ravel())
            self._cdf /= self._cdf[-1]
        idx = np.minimum(np.searchsorted(self._cdf, rng.random(n), side="right"),
                         self._cdf.size - 1)
        iy, ix = np.unravel_index(idx, self.shape)
        jitter = rng.random((n, 2))
        return np.column_stack([self.area.xmin + (ix + jitter[:, 0]) * self.cell,
                                self.area.ymin + (iy + jitter[:, 1]) * self.cell])

    def peaks(self, min_separation: float = 0.5, min_evidence: float | None = None,
              max_peaks: int | None = None) -> np.ndarray:
        """Local maxima of the evidence (n, 2), strongest first, at least
        ``min_separation`` apart; ``min_evidence`` defaults to a quarter of the
        strongest peak."""
        ev = self.evidence
        if not np.any(ev > 0):
            return np.zeros((0, 2))
        size = max(3, int(round(min_separation / self.cell)) | 1)
        local = (ev == ndimage.maximum_filter(ev, size=size, mode="constant")) & (ev > 0)
        threshold = 0.25 * ev.max() if min_evidence is None else min_evidence
        iy, ix = np.nonzero(local & (ev >= threshold))
        order = np.argsort(-ev[iy, ix], kind="stable")
        xs, ys = self.cell_centers()
        chosen: list[np.ndarray] = []
        for k in order:
            p = np.array([xs[ix[k]], ys[iy[k]]])
            if all(np.hypot(*(p - q)) >= min_separation for q in chosen):
                chosen.append(p)
            if max_peaks is not None and len(chosen) >= max_peaks:
                break
        return np.array(chosen).reshape(-1, 2)


#: :func:`occupancy_map`'s default cell side and smoothing, metres
CELL, SMOOTHING = 0.1, 0.15


def _smoothed(counts: np.ndarray, cell: float, smoothing: float) -> np.ndarray:
    """The occupancy's Gaussian smoothing of per-cell counts."""
    return ndimage.gaussian_filter(counts, smoothing / cell, mode="constant")


@functools.lru_cache(maxsize=None)
def _peak_weight(cell: float, smoothing: float) -> float:
    """The largest weight of :func:`_smoothed`: the share of a cell's count its own
    cell keeps."""
    reach = int(np.ceil(4 * smoothing / cell)) + 1  # beyond the filter's truncation
    return float(_smoothed(np.pad([[1.0]], reach), cell, smoothing)[reach, reach])


def evidence_bound(raw: np.ndarray, foreground: np.ndarray, cell: float = CELL,
                   smoothing: float = SMOOTHING) -> float:
    """A bound no cell of :func:`occupancy_map`'s evidence of ``foreground`` exceeds
    (with the same ``cell`` and ``smoothing``): the smoothing's peak weight times the
    points' summed depth^2, reached by a single point.  Below a floor, no map need be
    made to know that it has no peak above it.

    Parameters
    ----------
    raw : numpy.ndarray
        Flat measured depth.
    foreground : numpy.ndarray of bool
        Flat foreground mask.
    cell, smoothing : float, optional
        As :func:`occupancy_map` takes them.

    Returns
    -------
    float
        The bound.
    """
    return _peak_weight(float(cell), float(smoothing)) * float(np.sum(raw[foreground] ** 2))


def occupancy_map(pack: CameraPack, raw: np.ndarray, foreground: np.ndarray, area: Area,
                  cell: float = CELL, smoothing: float = SMOOTHING, min_height: float = 0.2,
                  max_height: float = 2.3, uniform_weight: float = 0.1,
                  surface_offset: float = 0.0) -> OccupancyMap:
    """Occupancy of the foreground pixels ``foreground`` (flat, with flat depth
    ``raw``) of all cameras of ``pack``: points between ``min_height`` and
    ``max_height`` above the ground, binned in ``cell`` squares, smoothed with a
    Gaussian of ``smoothing`` metres.  Each point is weighted by its depth squared, the
    ground area a pixel covers, so near and far people count alike.

    A camera sees the near side of a person, so the points pile up in front of the
    person's axis, not on it.  ``surface_offset`` (m) moves each point that far on,
    horizontally along its ray, towards where the axis is: for a cylinder of radius r
    the visible surface lies on average ``pi r / 4`` in front of the axis along the
    ray (see :meth:`~bayestrack.models.SceneModel.occupancy`).

    Parameters
    ----------
    pack : bayestrack.render.CameraPack
        The cameras.
    raw : numpy.ndarray
        Flat measured depth.
    foreground : numpy.ndarray of bool
        Flat foreground mask.
    area : bayestrack.geometry.Area
        The area.
    cell, smoothing : float, optional
        Cell side and smoothing, metres.
    min_height, max_height : float, optional
        Heights of the points counted, metres.
    uniform_weight : float, optional
        The uniform share.
    surface_offset : float, optional
        Horizontal shift of each point along its ray, metres.

    Returns
    -------
    OccupancyMap
        The map.
    """
    nx = max(1, int(np.ceil((area.xmax - area.xmin) / cell)))
    ny = max(1, int(np.ceil((area.ymax - area.ymin) / cell)))
    counts = np.zeros((ny, nx))
    for ci, cam in enumerate(pack.cameras):
        sl = slice(pack.offsets[ci], pack.offsets[ci + 1])
        fg = foreground[sl]
        if not fg.any():
            continue
        z = raw[sl][fg]
        rays = pack.rays[sl][fg]
        pts = cam.center + z[:, None] * rays
        keep = (pts[:, 2] >= min_height) & (pts[:, 2] <= max_height)
        pts, z = pts[keep], z[keep]
        if surface_offset:
            ray = rays[keep][:, :2]
            norm = np.hypot(ray[:, 0], ray[:, 1])
            ok = norm > 1e-9  # a vertical ray: no horizontal direction to move along
            pts[ok, :2] += surface_offset * ray[ok] / norm[ok, None]
        ix = np.floor((pts[:, 0] - area.xmin) / cell).astype(int)
        iy = np.floor((pts[:, 1] - area.ymin) / cell).astype(int)
        ok = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
        np.add.at(counts, (iy[ok], ix[ok]), z[ok] ** 2)
    evidence = _smoothed(counts, cell, smoothing)
    total = evidence.sum()
    uniform = np.full((ny, nx), 1.0 / (nx * ny))
    if total > 0:
        density = (1 - uniform_weight) * evidence / total + uniform_weight * uniform
    else:
        density = uniform
    return OccupancyMap(area, cell, density / density.sum(), evidence, uniform_weight)


def point_heights(pack: CameraPack, raw: np.ndarray, foreground: np.ndarray, xy: np.ndarray,
                  radius: float = 0.25, rank: int = 3,
                  max_height: float = 2.3) -> np.ndarray:
    """The height of the back-projected foreground above each ground point ``xy``
    (n, 2): the ``rank``-th highest of the foreground points within ``radius`` metres
    (horizontally) and below ``max_height`` (the lowest of them where there are
    fewer); ``nan`` where there are none.  Where a person stands this is the top of
    the head (the highest surface any camera sees there): the data-driven start of
    each person's height and the stature the engines report
    (:meth:`SceneModel.statures <bayestrack.models.SceneModel.statures>`).  A fixed
    rank, not the maximum, keeps a few noisy or mixed pixels out; not a quantile,
    whose rank grows with the points a body gives, so that the 0.98 quantile sat in
    the head, 2-4 cm below the crown, most for tall people near a camera (realistic
    simulations, people at their true positions, seeds 1-4: median error 0.4-0.7 cm
    with rank 3, 2.0-4.2 cm with the quantile).

    Parameters
    ----------
    pack : bayestrack.render.CameraPack
        The cameras.
    raw : numpy.ndarray
        Flat measured depth.
    foreground : numpy.ndarray of bool
        Flat foreground mask.
    xy : array_like, shape (n, 2)
        Ground points, metres.
    radius : float, optional
        Horizontal radius, metres.
    rank : int, optional
        Which highest point is taken (1: the highest).
    max_height : float, optional
        Highest point counted, metres.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Heights, metres.
    """
    if rank < 1:
        raise ValueError(f"point_heights: rank must be at least 1, got {rank}")
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(xy), np.nan)
    if not len(xy):
        return out
    _ranked_heights(pack.rays, pack.centers, pack.offsets,
                    np.ascontiguousarray(raw, dtype=np.float64),
                    np.ascontiguousarray(foreground, dtype=np.bool_), np.ascontiguousarray(xy),
                    radius * radius, int(rank), float(max_height), out,
                    np.empty((len(xy), int(rank))), np.zeros(len(xy), dtype=np.int64))
    return out


#: Heights above a measured top (metres) at which :func:`free_above` looks for free
#: space: from about a pixel's noise above the crown to well above a head.
CLEARANCES = (0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.5)


def free_above(pack: CameraPack, raw: np.ndarray, xy: np.ndarray, top: np.ndarray,
               clearances=CLEARANCES) -> np.ndarray:
    """The least of ``clearances`` at which some camera sees the space above each
    measured top (:func:`point_heights`) empty: the point above the ground point
    ``xy[k]`` at height ``top[k] + clearance`` projects inside a camera's image (by
    at least its distortion margin, as the projection is the undistorted one) onto a
    measured pixel whose surface is no nearer than the point, less half the
    clearance for depth noise (a camera straight above the person ends its ray on the
    crown, ``clearance`` beyond the point).  The person's crown is then between the
    top and the top plus that clearance.  ``inf`` where no camera sees any of them
    empty: the top is a lower bound only (the crown outside every image, a person at
    the area's edge of whom the cameras show the legs, or hidden behind someone
    nearer), and where ``top`` is ``nan``.  (:func:`bayestrack.models.moving.crown_cut`
    asks another question, of the model's body in each camera: whether a reported
    person's crown is in that image, as a moving rig's annotation requires.)

    Parameters
    ----------
    pack : bayestrack.render.CameraPack
        The cameras (posed, for a moving rig).
    raw : numpy.ndarray
        Flat measured depth (0 where nothing is measured).
    xy : array_like, shape (n, 2)
        Ground points, metres.
    top : array_like, shape (n,)
        Measured tops above them, metres.
    clearances : sequence of float, optional
        Heights above the top to test, metres, ascending.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Metres above the top.
    """
    xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    top = np.ascontiguousarray(np.asarray(top, dtype=np.float64).reshape(-1))
    out = np.full(len(xy), np.inf)
    _free_above(pack.proj, pack.dims, np.ascontiguousarray(raw, dtype=np.float64), xy, top,
                np.ascontiguousarray(clearances, dtype=np.float64), out)
    return out


@njit(cache=True)
def _free_above(proj, dims, raw, xy, top, clearances, out):
    """``out[k]``: the first of ``clearances`` above ``top[k]`` that some camera
    sees empty (see :func:`free_above`); left as it is where none is."""
    for k in range(xy.shape[0]):
        if not np.isfinite(top[k]):
            continue
        X, Y = xy[k, 0], xy[k, 1]
        for q in range(clearances.shape[0]):
            Z = top[k] + clearances[q]
            free = False
            for c in range(proj.shape[0]):
                P = proj[c]
                w = P[2, 0] * X + P[2, 1] * Y + P[2, 2] * Z + P[2, 3]
                if not w > 0.0:
                    continue
                u = (P[0, 0] * X + P[0, 1] * Y + P[0, 2] * Z + P[0, 3]) / w
                v = (P[1, 0] * X + P[1, 1] * Y + P[1, 2] * Z + P[1, 3]) / w
                iu = int(math.floor(u + 0.5))
                iv = int(math.floor(v + 0.5))
                m = dims[c, 3]
                if iu < m or iv < m or iu >= dims[c, 1] - m or iv >= dims[c, 2] - m:
                    continue
                d = raw[dims[c, 0] + iv * dims[c, 1] + iu]
                if d > 0.0 and d >= w - 0.5 * clearances[q]:
                    free = True
                    break
            if free:
                out[k] = clearances[q]
                break


@njit(cache=True)
def _ranked_heights(rays, centers, offsets, raw, foreground, xy, r2, rank, max_height, out,
                    top, count):
    """For each ground point ``xy[k]``, the ``rank``-th highest z of the foreground's
    back-projected points (``centers[c] + raw rays``, above the ground and at most
    ``max_height``) within ``sqrt(r2)`` horizontally (the lowest where there are
    fewer) into ``out[k]``, which is left as it is where there are none (see
    :func:`point_heights`).

    One pass over the foreground pixels, each point tested against every ground
    point, which keeps its ``rank`` highest z in ``top[k]`` (descending; ``count[k]``
    of them so far): no point array, no sort, where the back-projection in numpy and
    a sort per ground point cost a frame several milliseconds.  Ties hold equal
    values, so the z taken is the one a full sort gives."""
    for c in range(centers.shape[0]):
        cx = centers[c, 0]
        cy = centers[c, 1]
        cz = centers[c, 2]
        for i in range(offsets[c], offsets[c + 1]):
            if not foreground[i]:
                continue
            t = raw[i]
            pz = cz + t * rays[i, 2]
            if not (pz > 0.0 and pz <= max_height):
                continue
            px = cx + t * rays[i, 0]
            py = cy + t * rays[i, 1]
            for k in range(xy.shape[0]):
                dx = px - xy[k, 0]
                dy = py - xy[k, 1]
                if dx * dx + dy * dy > r2:
                    continue
                q = count[k]
                if q < rank:
                    count[k] = q + 1
                elif pz > top[k, rank - 1]:
                    q = rank - 1
                else:
                    continue
                while q > 0 and top[k, q - 1] < pz:  # insertion, descending
                    top[k, q] = top[k, q - 1]
                    q -= 1
                top[k, q] = pz
    for k in range(xy.shape[0]):
        if count[k]:
            out[k] = top[k, min(count[k], rank) - 1]


@dataclass
class HeightMap:
    """The plan-view height of the foreground: per ground cell of ``cell`` metres,
    the highest back-projected foreground point within about a head's reach of it
    (``nan`` where there is none).  A deterministic function of the frame, so a
    proposal centred on it has a density samplers can evaluate both ways.

    Parameters
    ----------
    area : bayestrack.geometry.Area
        The area.
    cell : float
        Cell side, metres.
    top : numpy.ndarray, shape (ny, nx)
        Highest point per cell, metres.
    cut : numpy.ndarray of bool, shape (ny, nx), optional
        Where no camera sees the space above the cell's top empty (:func:`free_above`):
        the top is then a lower bound of a person's height there.
    cells : numpy.ndarray, shape (ny, nx), optional
        Each cell's own highest point (``nan``: none), before the reach: beside a
        taller person ``top`` is theirs, a cell's own top can be a child's
        (:class:`~bayestrack.inference.moves.HeightProposal`).
    reach : int, optional
        The reach of ``top`` over ``cells``, in cells.
    cells_cut : numpy.ndarray of bool, shape (ny, nx), optional
        ``cut`` of ``cells``: where no camera sees above a cell's own top.
    """

    area: Area
    cell: float
    top: np.ndarray  # (ny, nx) metres, nan where nothing is seen
    cut: np.ndarray | None = None  # (ny, nx) bool: no camera sees above the top
    cells: np.ndarray | None = None  # (ny, nx) metres: each cell's own top
    reach: int = 0
    cells_cut: np.ndarray | None = None  # (ny, nx) bool: no camera sees above it

    def at(self, xy: np.ndarray) -> np.ndarray:
        """The height (n,) of the cells of the ground points ``xy`` (n, 2); ``nan``
        outside the area or where nothing is seen."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.empty(len(xy))
        # samplers ask for one or two points per proposal: one jitted call, not the
        # ~25 us of Python indexing it replaced
        cells_at(np.ascontiguousarray(self.top, dtype=np.float64), float(self.area.xmin),
                  float(self.area.ymin), float(self.cell), xy, out)
        return out


@njit(cache=True, nogil=True)
def cells_at(top, xmin, ymin, cell, xy, out):
    """``out[k]``: the value of the cell of ``top`` (ny, nx) under ground point
    ``xy[k]``, ``nan`` outside the grid (:meth:`HeightMap.at`; the chain kernel's
    deaths look their heights' proposal up with it).

    Parameters
    ----------
    top : numpy.ndarray
        (ny, nx) cell values.
    xmin, ymin, cell : float
        The grid's corner and cell size, metres.
    xy : numpy.ndarray
        (k, 2) ground points.
    out : numpy.ndarray
        (k,) receives the values.
    """
    ny, nx = top.shape
    for k in range(xy.shape[0]):
        ix = math.floor((xy[k, 0] - xmin) / cell)
        iy = math.floor((xy[k, 1] - ymin) / cell)
        out[k] = top[iy, ix] if 0 <= ix < nx and 0 <= iy < ny else np.nan


def height_map(pack: CameraPack, raw: np.ndarray, foreground: np.ndarray, area: Area,
               cell: float = 0.1, reach: float = 0.15, max_height: float = 2.3) -> HeightMap:
    """:class:`HeightMap` of the foreground pixels (flat ``raw`` depth, ``foreground``
    mask) of all cameras of ``pack``: the highest point (below ``max_height``) over
    the cells within ``reach`` metres of each cell.

    Parameters
    ----------
    pack : bayestrack.render.CameraPack
        The cameras.
    raw : numpy.ndarray
        Flat measured depth.
    foreground : numpy.ndarray of bool
        Flat foreground mask.
    area : bayestrack.geometry.Area
        The area.
    cell, reach : float, optional
        Cell side and reach, metres.
    max_height : float, optional
        Highest point counted, metres.

    Returns
    -------
    HeightMap
        The map.
    """
    nx = max(1, int(np.ceil((area.xmax - area.xmin) / cell)))
    ny = max(1, int(np.ceil((area.ymax - area.ymin) / cell)))
    top = np.full((ny, nx), -np.inf)
    for ci, cam in enumerate(pack.cameras):
        sl = slice(pack.offsets[ci], pack.offsets[ci + 1])
        fg = foreground[sl]
        if not fg.any():
            continue
        pts = cam.center + raw[sl][fg][:, None] * pack.rays[sl][fg]
        pts = pts[(pts[:, 2] > 0.0) & (pts[:, 2] <= max_height)]
        ix = np.floor((pts[:, 0] - area.xmin) / cell).astype(int)
        iy = np.floor((pts[:, 1] - area.ymin) / cell).astype(int)
        ok = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
        np.maximum.at(top, (iy[ok], ix[ok]), pts[ok, 2])
    near = int(round(reach / cell))
    cells = np.where(np.isfinite(top), top, np.nan)
    top = ndimage.maximum_filter(top, size=2 * near + 1, mode="constant", cval=-np.inf)
    top = np.where(np.isfinite(top), top, np.nan)

    def bound(grid):  # where no camera sees above the grid's heights (free_above)
        iy, ix = np.nonzero(np.isfinite(grid))
        centres = np.column_stack([area.xmin + (ix + 0.5) * cell, area.ymin + (iy + 0.5) * cell])
        cut = np.zeros(grid.shape, dtype=bool)
        cut[iy, ix] = np.isinf(free_above(pack, raw, centres, grid[iy, ix]))
        return cut

    return HeightMap(area, cell, top, bound(top), cells, near, bound(cells))
