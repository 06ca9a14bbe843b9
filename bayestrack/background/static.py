"""The depth of the empty scene, when a recording has no ``background.png``: a
quantile over many frames (:func:`estimate_background`), or from a single frame the
static structure no person can be (:func:`static_background`)."""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage
from scipy.spatial import cKDTree

from bayestrack.errors import UsageError
from bayestrack.geometry import Camera
from bayestrack.models.noise_fit import nanquantile_columns
from bayestrack.pointcloud.detection import DetectorConfig, PointCloudDetector
from bayestrack.pointcloud.ground import ransac_plane

__all__ = ["estimate_background", "recording_backgrounds", "static_background", "static_rules",
           "StaticSceneConfig", "NON_HUMAN_REASONS", "MIN_BACKGROUND_FRAMES"]

# Fewer frames than this cannot give a background estimate without the people in it
# (with a single frame the estimate is the frame itself, hiding everyone).
MIN_BACKGROUND_FRAMES = 10


def estimate_background(recording, camera: int | str, max_frames: int = 60,
                        quantile: float = 0.8) -> np.ndarray | None:
    """Per-pixel background depth (metres, 0 where never measured) from up to
    ``max_frames`` frames spread over the recording.

    People are nearer than what they hide, so a high quantile of each pixel's valid
    depths recovers the background even where someone stood in most of the frames
    the median would be fooled by.  ``None`` when no frame of the camera is readable.

    Parameters
    ----------
    recording : bayestrack.io.Recording
        The recording.
    camera : int or str
        The camera's index or name.
    max_frames : int, optional
        How many frames, evenly spread, to read.
    quantile : float, optional
        The per-pixel quantile of the valid depths taken as background.

    Returns
    -------
    numpy.ndarray of float32, shape (H, W), or None
        The background depth.
    """
    frames = recording.frames
    if not frames:
        return None
    pick = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).astype(int))
    stack = []
    for k in pick:
        try:
            d = recording.depth(frames[k], camera)
        except ValueError:  # FrameError: a dropout, skip it
            continue
        stack.append(np.where(d > 0, d, np.nan))
    if not stack:
        return None
    stack = np.stack(stack)
    bg = nanquantile_columns(stack.reshape(len(stack), -1), quantile).reshape(stack.shape[1:])
    return np.nan_to_num(bg, nan=0.0).astype(np.float32)


def recording_backgrounds(recording, static: StaticSceneConfig | None = None
                          ) -> list[np.ndarray | None]:
    """Each camera's empty-scene depth (metres, 0 = unknown: the ground plane there).

    The rule, per camera:

    1. ``background.png`` when the recording has one;
    2. else, with at least ``MIN_BACKGROUND_FRAMES`` frames, :func:`estimate_background`
       (people move, so a high quantile over the frames sees past them);
    3. else (too few frames to see past anyone) the static structure of each frame,
       :func:`static_background` with ``static``, combined by the per-pixel maximum
       (people are nearer than what they hide); ``None`` when no frame of the camera
       is readable, for which models use the ground plane.

    Parameters
    ----------
    recording : bayestrack.io.Recording
        The recording.
    static : StaticSceneConfig, optional
        The rules of :func:`static_background` (default: its defaults).

    Returns
    -------
    list of numpy.ndarray or None
        One background depth image (H, W) per camera of the rig, in the rig's order.
    """
    out = []
    for cam in recording.rig.cameras:
        bg = recording.background(cam.name)
        if bg is None and len(recording.frames) >= MIN_BACKGROUND_FRAMES:
            bg = estimate_background(recording, cam.name)
        elif bg is None:
            bg = _static_from_frames(recording, cam, static)
        out.append(bg)
    return out


def _static_from_frames(recording, camera: Camera, config: StaticSceneConfig | None
                        ) -> np.ndarray | None:
    bg = None
    for frame in recording.frames:
        try:
            d = recording.depth(frame, camera.name)
        except ValueError:  # FrameError: a dropout, skip it
            continue
        # Seeded by the frame, so the model of a recording does not change between runs.
        s = static_background(camera, d, config, rng=int(frame))
        bg = s if bg is None else np.maximum(bg, s)
    return bg


# -- the static scene from a single frame ----------------------------------------
#: Detector verdicts (:attr:`ClusterStage.reason`) that no person earns: too many
#: voxels for one body, wider than anyone, mostly one plane (walls, panels, cabinet
#: faces) or a large flat top (tables, cabinets).  Left out: "score" and "too few
#: points" (a person partly hidden by another scores low) and "box top", which
#: compares the widths of the head band and the body and misfires on people seen
#: steeply from above or at low resolution.
NON_HUMAN_REASONS = frozenset({"too many points", "too wide", "plane", "flat top"})


@dataclass(frozen=True)
class StaticSceneConfig:
    """Parameters of :func:`static_background` (metres).

    The person model and every cluster verdict are the point-cloud detector's
    (``detector``, a :class:`~bayestrack.pointcloud.DetectorConfig`): its
    ``max_point_height`` (2.3 m) is the tallest person, its ``min_height`` (0.8 m) the
    lowest top of a standing person's cluster.

    Parameters
    ----------
    detector : bayestrack.pointcloud.DetectorConfig, optional
        The point-cloud detector whose stages and verdicts the rules use.
    column_cell, noise_sigmas, max_column_gap : float, optional
        Rules 2 and 4: columns (each attribute's own description below).
    person_radius, min_plane_width, head_size : float, optional
        Rules 3 and 4: clusters that are not people.
    board_width, board_gap, board_sigmas : float, optional
        Rule 6: boards and walls seen in pieces.
    boards, board_iterations : int, optional
        Rule 6: how many planes, and RANSAC hypotheses per plane.
    large_sigmas : float, optional
        Rule 3: a silhouette larger than any person's.
    """

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    column_cell: float = 0.10
    """Smallest radius of the column rule's vertical cylinders; a person's visible
    surface is at least 0.2 m in front of the wall he leans on."""
    noise_sigmas: float = 2.0
    """The cylinders' radius is at least this many depth-noise standard deviations
    (``detector.depth_noise * z^2``), so a far wall's points, spread along the line of
    sight, stay in one column."""
    max_column_gap: float = 0.30
    """Below a point higher than any person, the points of the same column count as
    the same structure down to the first vertical gap longer than this (a lamp over a
    head leaves a larger one)."""
    person_radius: float = 0.45
    """Rule 4 does not grow into points this close (on the ground) to the mode of a
    cluster lower than the height cut: half the largest person width plus the
    detector's 0.25 m mean-shift bandwidth's slack for a mode off the body centre."""
    min_plane_width: float = 0.30
    """A low-scoring cluster is called a plane (rule 3) only when wider than this
    across the line of sight; narrower strips of people look planar too."""
    head_size: float = 0.25
    """Rule 3: the widest and tallest a head looks (a board's top edge seen alone is
    wider, or shallower than half of it)."""
    board_width: float = 1.0
    """Rule 6: a vertical plane through the points left over whose inliers span more
    than this along it (the detector's ``max_width``, the widest person) is a board
    or wall seen in pieces between people."""
    board_gap: float = 1.0
    """Rule 6: pieces of one plane farther apart along it than this are different
    things (the shadow of a person half way to a board is about this wide)."""
    board_sigmas: float = 3.0
    """Rule 6: a point lies on a board within this many depth-noise deviations (or
    the detector's ``plane_tolerance`` when larger)."""
    boards: int = 4
    """Rule 6 looks for at most this many planes."""
    board_iterations: int = 500
    """RANSAC hypotheses per plane of rule 6 (the pieces are few; more hypotheses
    make the planes found independent of the draw)."""
    large_sigmas: float = 3.0
    """A cluster whose silhouette area exceeds the detector's expected person area by
    this many ``sigma_o`` is larger than any person."""

    def __post_init__(self):
        for name in ("column_cell", "noise_sigmas", "max_column_gap", "person_radius",
                     "min_plane_width", "large_sigmas", "head_size", "board_width",
                     "board_gap", "board_sigmas"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise UsageError(f"must be a positive number, got {value!r}", field=name)
        for name in ("boards", "board_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise UsageError(f"must be a non-negative integer, got {value!r}",
                                 field=name)


def static_background(camera: Camera, depth: np.ndarray,
                      config: StaticSceneConfig | None = None, rng=None) -> np.ndarray:
    """The empty scene's depth where one frame shows structure no person can be.

    ``depth`` is the camera's z-depth image (metres, 0 = no measurement).  Returns a
    float32 (H, W) image holding ``depth`` at the pixels of static structure and 0
    (unknown: models use the ground plane there) everywhere else: the floor, the
    people, and whatever could be a person.  The rules, all on the point-cloud
    detector's stages (its fitted ground, voxels and mean-shift clusters; ``rng``
    seeds its RANSAC):

    1. *above*: points higher than ``detector.max_point_height`` (the tallest adult)
       above the fitted ground, or within ``ceiling_margin`` of a detected ceiling;
    2. *columns*: a point with an *above* point within a vertical cylinder around it
       (radius ``column_cell``, or ``noise_sigmas`` depth-noise deviations when
       larger) and no vertical gap longer than ``max_column_gap`` between them in
       that cylinder -- the lower parts of walls, pillars, tall shelves;
    3. *clusters*: the voxels of a cluster the detector rejects for a reason in
       :data:`NON_HUMAN_REASONS`, for a top below ``detector.min_height``, or for a
       silhouette larger than a person's by ``large_sigmas`` standard deviations; a
       cluster rejected on its score alone is put through the detector's shape tests
       (:meth:`PointCloudDetector.shape_reason`), and is structure when it is a
       plane wider than ``min_plane_width``, has a large flat top, or is all top band
       and wider than ``head_size`` or shallower than half of it (the upper edge of a
       board whose lower part people hide; this test alone also applies to clusters
       with too few points);
    4. *attached*: the non-floor points of plan-view connected components
       (``column_cell`` cells) that hold a point of rules 1-3 or are wider than
       ``detector.max_width`` (a person's largest extent), except within
       ``person_radius`` of a cluster that could be a person (one the detector
       neither accepts nor rule 3 rejects, lower than the height cut);
    5. *floor*: points within ``detector.ground_clearance`` of the fitted ground,
       except within ``detector.cluster_radius`` of a cluster that is or could be a
       person (feet): the floor seen at grazing angles departs from the rig's ground
       plane by more than the foreground margin;
    6. *boards*: up to ``boards`` vertical planes (RANSAC) through the points left,
       within ``board_sigmas`` depth-noise deviations; the pieces on a plane (whole
       clusters, most of whose voxels are on it, and stray points) that form a run
       wider than ``board_width`` along it -- pieces closer than ``board_gap`` or
       separated only by what hides the plane from the camera -- are a board or wall
       seen between people, each piece too small to judge;
    7. a rejected cluster of which rules 1-6 took at least half is taken whole.

    Voxels of clusters the detector accepts as people are never static.  Points
    outside the detector's depth range [``min_depth``, ``max_depth``] only take rule 1.
    :func:`static_rules` tells which rule marked each pixel.

    Parameters
    ----------
    camera : bayestrack.geometry.Camera
        The camera that took ``depth``.
    depth : numpy.ndarray, shape (H, W)
        Its z-depth image, metres (0: no measurement).
    config : StaticSceneConfig, optional
        The rules' parameters (default: their defaults).
    rng : numpy.random.Generator or int or None, optional
        Seeds the detector's RANSAC.

    Returns
    -------
    numpy.ndarray of float32, shape (H, W)
        ``depth`` at static structure, 0 elsewhere.
    """
    rules = static_rules(camera, depth, config, rng)
    return np.where(rules > 0, np.asarray(depth, dtype=np.float32), np.float32(0))


def static_rules(camera: Camera, depth: np.ndarray, config: StaticSceneConfig | None = None,
                 rng=None) -> np.ndarray:
    """int8 (H, W): the rule of :func:`static_background` (1 above, 2 columns,
    3 clusters, 4 attached, 5 floor, 6 boards; a cluster taken whole by rule 7 gets
    the rule that took most of it) that makes each pixel static, 0 for none.

    Parameters
    ----------
    camera : bayestrack.geometry.Camera
        The camera that took ``depth``.
    depth : numpy.ndarray, shape (H, W)
        Its z-depth image, metres (0: no measurement).
    config : StaticSceneConfig, optional
        The rules' parameters.
    rng : numpy.random.Generator or int or None, optional
        Seeds the detector's RANSAC.

    Returns
    -------
    numpy.ndarray of int8, shape (H, W)
        The rule number of each pixel, 0 where none applies.
    """
    cfg = config or StaticSceneConfig()
    dc = cfg.detector
    depth = np.asarray(depth, dtype=np.float32)
    det = PointCloudDetector(dc, rng=rng)
    det.detect_cloud(camera, depth)
    st = det.stages[camera.name]
    valid = (np.isfinite(depth) & (depth > 0)).ravel()
    out = np.zeros(depth.size, dtype=np.int8)
    if st.ground_plane is None:  # nothing in the sensor's range
        return out.reshape(depth.shape)
    cam = det.prior_camera(camera)

    def structure_above(points: np.ndarray) -> np.ndarray:
        h = st.ground_plane.distance(points)
        above = h >= dc.max_point_height
        if st.ceiling_plane is not None:
            above |= st.ceiling_plane.distance(points) <= dc.ceiling_margin
        return above

    vg, pts, h = st.voxels, st.points, st.heights
    rule = np.zeros(len(vg), dtype=np.int8)  # per voxel

    def mark(mask: np.ndarray, k: int) -> None:
        rule[mask & (rule == 0)] = k

    above = structure_above(pts)
    mark(above, 1)
    # The column's radius grows with the depth noise: a far wall's points are spread
    # along the line of sight over more than one cell.
    radius = np.maximum(cfg.column_cell,
                        cfg.noise_sigmas * dc.depth_noise * vg.centroids[:, 2] ** 2)
    gxy = st.ground_plane.project(pts)[:, :2]
    mark(_columns_below(gxy, h, above, radius, cfg.max_column_gap), 2)
    person = np.zeros(len(vg), dtype=bool)
    areas = vg.z2_sum / (cam.K[0, 0] * cam.K[1, 1])
    # Candidates of rule 4: all but the voxels of, and around, the clusters that could
    # be a person standing against a wall (not accepted, not rejected as structure,
    # lower than the height cut).
    loose = np.ones(len(vg), dtype=bool)
    shaped = []
    for cl in st.clusters:
        if cl.accepted:
            person[cl.voxels] = True
        elif _non_human(det, cl, cam, pts, gxy, h, areas, cfg):
            mark(_mask(len(vg), cl.voxels), 3)
        elif h[cl.voxels].max() < dc.max_point_height - dc.voxel_size:
            loose[cl.voxels] = False
            shaped.append(cl.mode)
    if shaped:  # with the stray points around them (outliers, beyond cluster_radius)
        near, _ = cKDTree(np.array(shaped)).query(gxy, distance_upper_bound=cfg.person_radius)
        loose &= ~np.isfinite(near)
    rule[person] = 0
    floor = h <= dc.ground_clearance
    mark(_attached(gxy, ~floor & ~person, rule > 0, cfg.column_cell, dc.max_width) & loose, 4)
    # Rule 5: the floor as seen, but under and around a possible person (feet): the
    # modes of the clusters accepted, or not mostly static by now.
    maybe = [cl.mode for cl in st.clusters
             if cl.accepted or np.mean(rule[cl.voxels] > 0) < 0.5]
    if maybe:
        near, _ = cKDTree(np.array(maybe)).query(gxy, distance_upper_bound=dc.cluster_radius)
        floor &= ~np.isfinite(near)
    mark(floor & ~person, 5)
    # Rule 6: boards and walls seen in pieces, each too small to judge (a strip of a
    # board looks like a strip of a person), found as one vertical plane wider than
    # anyone through the pieces.  A piece goes with the plane as a whole -- a cluster
    # when most of it lies on the plane within the depth noise, or a stray point --
    # so a person in front of a wall, at least 0.2 m off it, is never split.
    label = np.full(len(vg), -1)
    for k, cl in enumerate(st.clusters):
        label[cl.voxels] = k
    tolerance = np.maximum(dc.plane_tolerance, cfg.board_sigmas * dc.depth_noise
                           * vg.centroids[:, 2] ** 2)
    # Pieces already judged structure by their own shape (rules 3, 4) help find the
    # plane; walls (rules 1, 2) would only find themselves.
    rest = np.flatnonzero(((rule == 0) | (rule == 3) | (rule == 4)) & ~person & ~floor)
    for _ in range(cfg.boards):
        if len(rest) < dc.min_points:
            break
        plane, inl = ransac_plane(pts[rest], float(np.median(tolerance[rest])),
                                  rng=det.rng, iterations=cfg.board_iterations)
        if plane is None or inl.sum() < dc.min_points:
            break
        near = np.abs(plane.distance(pts[rest])) <= tolerance[rest]
        if abs(plane.normal @ st.ground_plane.normal) <= np.sin(dc.ground_max_angle):
            lab = label[rest]
            share = np.bincount(lab[lab >= 0], weights=near[lab >= 0].astype(float),
                                minlength=len(st.clusters))
            size = np.bincount(lab[lab >= 0], minlength=len(st.clusters))
            whole = share >= 0.5 * np.maximum(size, 1)
            piece = np.where(lab >= 0, whole[np.maximum(lab, 0)], near)
            q = pts[rest[piece]]
            axis = np.cross(plane.normal, st.ground_plane.normal)
            mark(_mask(len(vg), rest[piece][_wide_runs(
                q, axis, cam, depth, cfg.board_gap, cfg.board_width)]), 6)
        rest = rest[~(inl | near)]
    # Rule 7: a rejected cluster mostly taken by the rules is that structure
    # throughout (the stand under a board, the edge of a wall).
    for cl in st.clusters:
        taken = rule[cl.voxels]
        if not cl.accepted and np.mean(taken > 0) >= 0.5:
            mark(_mask(len(vg), cl.voxels),
                 int(np.bincount(taken[taken > 0]).argmax()))
    inside = np.flatnonzero(vg.inverse >= 0)
    out[inside] = rule[vg.inverse[inside]]
    # Rule 1 on every pixel, since the far end of a room can lie beyond max_depth.
    pix = valid & (out == 0)
    rest = np.flatnonzero(pix)
    out[rest[structure_above(cam.backproject(depth, pix.reshape(depth.shape)))]] = 1
    out[~valid] = 0
    return out.reshape(depth.shape)


def _mask(n: int, index: np.ndarray) -> np.ndarray:
    out = np.zeros(n, dtype=bool)
    out[index] = True
    return out


def _non_human(det, cl, cam: Camera, pts: np.ndarray, ground_xy: np.ndarray,
               heights: np.ndarray, areas: np.ndarray, cfg: StaticSceneConfig) -> bool:
    """Rule 3 of :func:`static_background` on one cluster the detector rejected."""
    dc = cfg.detector
    if cl.reason in NON_HUMAN_REASONS:
        return True
    v = cl.voxels
    h = heights[v]
    if cl.reason == "too few points":
        # Too small for the detector's tests; only a flat edge is told apart.
        if len(v) < 3:
            return False
        det.shape_reason(cl, cam, pts[v], ground_xy[v], h, areas[v])
        return _top_edge(cl.features, h, cfg)
    top = float(h.max())
    if top < dc.min_height:
        return True
    # The detector's expected silhouette of a person of this height there.
    mu_o = det.expected_area(cam, cl.mode, top)
    if float(areas[v].sum()) > mu_o + cfg.large_sigmas * dc.sigma_o:
        return True
    # A low score stops the detector before its shape tests; a part of a person hidden
    # by another scores low too, so the shape decides (a poster board seen between two
    # people is a plane, a strip of a person is not).
    reason = cl.reason
    if reason == "score":
        reason = det.shape_reason(cl, cam, pts[v], ground_xy[v], h, areas[v])
    # The box-top test misfires on people seen steeply: only a top edge counts.
    if reason == "box top":
        return _top_edge(cl.features, h, cfg)
    # A strip of a body narrower than this is as flat as a wall within the detector's
    # plane tolerance (a 0.3 m chord of a 0.2 m radius body bulges 7 cm).
    if reason == "plane" and cl.features.width < cfg.min_plane_width:
        return False
    return reason in NON_HUMAN_REASONS


def _top_edge(features, heights: np.ndarray, cfg: StaticSceneConfig) -> bool:
    """A cluster that is all top band (nothing between 30 % of its height and the
    detector's ``head_band`` under its top) and wider than a head or shallower than
    half of one: the upper edge of a board or shelf whose lower part is hidden.  A
    lone head over someone's shoulder is all top band too, but narrow and round."""
    if np.isfinite(features.top_width_ratio):
        return False
    depth = float(heights.max() - heights.min())
    return features.width > cfg.head_size or depth < 0.5 * cfg.head_size


def _columns_below(xy: np.ndarray, heights: np.ndarray, seeds: np.ndarray,
                   radius: np.ndarray, max_gap: float) -> np.ndarray:
    """Mask of the ``seeds`` and of the points below them: point i is reached when the
    vertical cylinder of ``radius[i]`` around it holds a seed and, from its height up
    to that cylinder's lowest seed, points with no vertical gap over ``max_gap``."""
    out = seeds.copy()
    if not seeds.any() or seeds.all():
        return out
    dist, _ = cKDTree(xy[seeds]).query(xy, distance_upper_bound=float(radius.max()))
    cand = np.flatnonzero((dist <= radius) & ~seeds)
    if not len(cand):
        return out
    balls = cKDTree(xy).query_ball_point(xy[cand], radius[cand])
    sizes = np.fromiter(map(len, balls), dtype=np.int64, count=len(balls))
    starts = np.concatenate([[0], np.cumsum(sizes)])
    flat = np.fromiter(itertools.chain.from_iterable(balls), dtype=np.int64,
                       count=int(starts[-1]))
    out[cand] = _column_reached(cand, starts, flat, np.asarray(heights, dtype=np.float64),
                                seeds, float(max_gap))
    return out


@njit(cache=True)
def _column_reached(cand, starts, flat, heights, seeds, max_gap):
    # Per candidate i (neighbours flat[starts[k]:starts[k+1]]): the heights from its
    # own up to the cylinder's lowest seed leave no gap over max_gap.
    out = np.zeros(cand.shape[0], dtype=np.bool_)
    for k in range(cand.shape[0]):
        nb = flat[starts[k]:starts[k + 1]]
        h0 = heights[cand[k]]
        lowest = np.inf
        for j in nb:
            if seeds[j] and heights[j] < lowest:
                lowest = heights[j]
        band = np.empty(nb.shape[0])
        m = 0
        for j in nb:
            h = heights[j]
            if h >= h0 and h <= lowest:
                band[m] = h
                m += 1
        if m < 2:
            out[k] = True
            continue
        band = np.sort(band[:m])
        gap = 0.0
        for q in range(1, m):
            if band[q] - band[q - 1] > gap:
                gap = band[q] - band[q - 1]
        out[k] = gap <= max_gap
    return out


def _attached(xy: np.ndarray, candidates: np.ndarray, static: np.ndarray, cell: float,
              max_extent: float) -> np.ndarray:
    """Mask of the ``candidates`` in plan-view connected components (8-connected
    cells of ``cell``) that hold a ``static`` point or are wider than ``max_extent``
    in x or y: the parts of a wall or of furniture not reached by the other rules."""
    out = np.zeros(len(xy), dtype=bool)
    idx = np.flatnonzero(candidates)
    if not len(idx):
        return out
    ij = np.floor(xy[idx] / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    grid = np.zeros(tuple(ij.max(axis=0) + 1), dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
    lab = labels[ij[:, 0], ij[:, 1]] - 1
    hit = np.zeros(n, dtype=bool)
    hit[lab[static[idx]]] = True
    lo = np.full((n, 2), np.iinfo(np.int64).max)
    hi = np.full((n, 2), -1)
    for a in range(2):
        np.minimum.at(lo[:, a], lab, ij[:, a])
        np.maximum.at(hi[:, a], lab, ij[:, a])
    wide = ((hi - lo + 1) * cell > max_extent).any(axis=1)
    out[idx] = (hit | wide)[lab]
    return out


def _wide_runs(points: np.ndarray, axis: np.ndarray, cam: Camera, depth: np.ndarray,
               max_gap: float, min_width: float) -> np.ndarray:
    """Mask of the ``points`` of one plane in runs along its horizontal ``axis`` whose
    5-95 % extent exceeds ``min_width``.  Consecutive points belong to one run when
    closer than ``max_gap`` along the axis, or when the plane between them is hidden
    from ``cam`` (``depth`` nearer than the plane there, or unmeasured): pieces of a
    board separated only by the people in front of it are one board."""
    s = points @ axis
    out = np.zeros(len(s), dtype=bool)
    if not len(s):
        return out
    order = np.argsort(s)
    steps = np.diff(s[order])
    linked = steps <= max_gap
    mid = np.median(points, axis=0)
    for i in np.flatnonzero(~linked):
        a, b = s[order[i]], s[order[i + 1]]
        probe = mid + (np.linspace(a, b, max(3, int((b - a) / 0.1)))[1:-1, None]
                       - mid @ axis) * axis
        uv, z = cam.project(probe)
        u = np.rint(uv[:, 0]).astype(int)
        v = np.rint(uv[:, 1]).astype(int)
        inside = (z > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        if not inside.all():
            continue
        seen = depth[v, u]
        linked[i] = bool(np.all((seen <= 0) | (seen < z - np.maximum(0.1, 0.05 * z))))
    run = np.r_[0, np.cumsum(~linked)]
    for r in np.unique(run):
        idx = order[run == r]
        lo, hi = np.percentile(s[idx], [5, 95])
        out[idx] = hi - lo > min_width
    return out
