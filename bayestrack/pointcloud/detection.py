"""Ground-based people detection in RGB-D point clouds (the second paper's stage).

The pipeline follows Munaro & Menegatti's ground-based detector for mobile robots
(as in PCL's ``GroundBasedPeopleDetectionApp``), with the clustering and scoring the
issue asks for:

1. voxel grid of the camera-frame cloud (pass-through on depth fused in, one numba
   pass over the pixels; optional background subtraction when the recording has an
   empty-scene depth image) -- everything after this works on the voxels;
2. ground plane by RANSAC constrained to the prior (the rig's z = 0, or a camera
   height and tilt), refitted every frame; ground points, points above
   ``max_point_height`` and a low ceiling plane are removed, then statistical outliers;
3. projection onto the ground and flat-kernel mean shift (modes of the Epanechnikov
   density), one cluster per mode;
4. per cluster, plan-view occupancy and height maps scored by Gaussians on the
   silhouette area and the height, hard gates on size and height, and rejection of
   furniture-like shapes (planes, flat or box tops);
5. with several cameras, detections in the world frame fused across cameras.

:class:`PersonDetection` is the contract the trackers consume.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from bayestrack.errors import FrameError, UsageError
from bayestrack.geometry import Camera
from bayestrack.models.moving import pixel_surface
from bayestrack.pointcloud.cloud import cloud_to_depth, read_pcd
from bayestrack.pointcloud.clustering import MeanShiftResult, mean_shift
from bayestrack.pointcloud.filters import (VoxelGrid, depth_voxel_grid, hole_z2,
                                           pixels_of_voxel_groups, statistical_outlier_removal)
from bayestrack.pointcloud.fusion import fuse_detections
from bayestrack.pointcloud.ground import Plane, height_tilt_pose, ransac_plane
from bayestrack.pointcloud.planview import (ClusterFeatures, PlanViewMaps, cluster_features,
                                            expected_occupancy, furniture_reason,
                                            gaussian_score, plan_view_maps)
from bayestrack.random import as_generator

__all__ = ["PersonDetection", "DetectorConfig", "PointCloudDetector", "DetectionStages",
           "ClusterStage"]


@dataclass
class PersonDetection:
    """One detected person.

    ``xy`` is the world ground position (metres), ``score`` in [0, 1] (higher = more
    person-like), ``height`` the top of the cluster above the ground, ``camera`` the
    camera that saw it (for fused detections the best-scoring one), ``pixels`` the
    (N, 2) int32 rows ``(v, u)`` of the image pixels of its points in that camera,
    ``depths`` their (N,) camera-frame z-depths, ``cov`` the (2, 2) measurement
    covariance of ``xy`` when known and ``area`` the surface of the person in view of
    ``camera`` (the cluster's pixels by
    :func:`~bayestrack.models.moving.pixel_surface`, the measure a moving rig's
    annotation sees people by; for fused detections the largest of the cameras').

    Parameters
    ----------
    xy : numpy.ndarray, shape (2,)
        World ground position, metres.
    score : float
        Person-likeness in [0, 1].
    height : float
        Top of the cluster above the ground, metres.
    camera : str
        The camera that saw it.
    pixels : numpy.ndarray of int32, shape (N, 2)
        Its image pixels ``(v, u)``.
    depths : numpy.ndarray, shape (N,)
        Their z-depths, metres.
    cov : numpy.ndarray, shape (2, 2), optional
        Covariance of ``xy``.
    area : float, optional
        Surface in view, square metres (``None``: unknown).
    crown_cut : bool, optional
        Whether the body runs off the top of ``camera``'s image (its pixels fill at
        least two of the image's top row), so the crown is not in view.
    """

    xy: np.ndarray
    score: float
    height: float
    camera: str
    pixels: np.ndarray
    depths: np.ndarray
    cov: np.ndarray | None = None
    area: float | None = None
    crown_cut: bool = False


@dataclass
class DetectorConfig:
    """Every parameter of :class:`PointCloudDetector` (metres, radians, m^2).

    Defaults: the sensor range and noise of a Kinect v1 / structured-light camera, the
    6 cm voxels of PCL's ground-based people detector, and an adult's silhouette and
    height (about 0.45 m x 1.7 m seen from the front or side, gaps included).
    """

    # -- cloud ---------------------------------------------------------------
    min_depth: float = 0.5
    """Pass-through filter: nearest usable z-depth (Kinect v1 minimum range)."""
    max_depth: float = 8.0
    """Pass-through filter: farthest usable z-depth (the sensor's range)."""
    voxel_size: float = 0.06
    """Voxel-grid leaf (PCL ground-based people detection's default)."""
    use_background: bool = True
    """Drop pixels within ``background_tolerance`` of the recording's empty-scene depth
    (when it has one) before anything else."""
    background_tolerance: float = 0.10
    """Metres within the empty scene's depth that a pixel counts as background."""
    background_sigmas: float = 3.0
    """A pixel is background when within ``background_tolerance`` or this many noise
    standard deviations (``depth_noise * z^2``) of the empty scene's depth."""
    # -- ground and ceiling ----------------------------------------------------
    use_rig_ground: bool = True
    """Prior ground = the rig's world plane z = 0.  When False (camera not calibrated
    to the ground) the camera pose is replaced by ``camera_height`` and ``camera_tilt``
    and detections are in that robot frame (origin on the floor under the camera,
    y forward)."""
    camera_height: float = 1.27
    """Prior camera height above the floor when ``use_rig_ground`` is False."""
    camera_tilt: float = 0.0
    """Prior downward pitch of the optical axis when ``use_rig_ground`` is False."""
    ground_threshold: float = 0.03
    """RANSAC inlier distance for the ground plane."""
    ground_iterations: int = 100
    """RANSAC hypotheses for the ground plane."""
    ground_max_angle: float = float(np.radians(10.0))
    """Refitted ground normal must be within this of the prior's."""
    ground_max_offset: float = 0.3
    """Refitted ground must be within this of the prior's height."""
    ground_clearance: float = 0.10
    """Points lower than this above the fitted ground are removed as floor."""
    max_point_height: float = 2.3
    """Points higher than this above the ground are removed (the ceiling, lamps)."""
    ceiling_search_height: float = 1.9
    """A horizontal plane is searched among the points higher than this; found (with at
    least ``ceiling_min_points`` inliers), everything above it minus
    ``ceiling_margin`` is removed, for ceilings lower than ``max_point_height``."""
    ceiling_min_points: int = 300
    """Fewest inliers of a ceiling plane (``ceiling_search_height``)."""
    ceiling_margin: float = 0.10
    """Points within this of a found ceiling are removed with it."""
    outlier_k: int = 8
    """Statistical outlier removal: neighbours per point."""
    outlier_std: float = 2.0
    """Statistical outlier removal: threshold in standard deviations."""
    # -- clustering ------------------------------------------------------------
    bandwidth: float = 0.25
    """Mean-shift radius on the ground; two people closer than this merge."""
    min_bin_freq: int = 3
    """Mean-shift seeds: ground bins (of ``bandwidth``) with at least this many voxels."""
    cluster_radius: float = 0.3
    """Voxels farther than this from every mode belong to no cluster."""
    # -- person model ------------------------------------------------------------
    min_points: int = 30
    """Fewest voxels of a person (PCL's default minimum cluster size at 6 cm)."""
    max_points: int = 5000
    """Most voxels of a person cluster (larger ones are furniture or walls)."""
    min_height: float = 0.8
    """Lowest top of a person cluster above the ground."""
    max_height: float = 2.3
    """Highest top of a person cluster above the ground."""
    max_width: float = 1.0
    """Largest 5-95 % ground extent of a person cluster."""
    mu_o: float = 0.55
    """Mean silhouette area of an adult seen horizontally, from the front or side
    (m^2; measured 0.50-0.58 on the PCL frame).  The expected area at elevation angle
    e is ``mu_o cos(e) + mu_o_top sin(e)``."""
    mu_o_top: float = 0.15
    """Mean silhouette area of an adult seen from straight above (head and shoulders)."""
    sigma_o: float = 0.20
    """Standard deviation of the silhouette area in the score (m^2)."""
    mu_h: float = 1.70
    """Mean adult height (top of the head)."""
    area_by_height: bool = True
    """The expected area is that of a person of the cluster's height: ``mu_o`` and
    ``mu_o_top`` times ``(height / mu_h)^2`` (a body's height and width both scale
    with the stature).  Without it a child's smaller silhouette scored as a small
    adult's: on the simulated robot (160x120, 15 % children) children of 1.36-1.37 m
    scored 0.02-0.16 and were never detected (min_score 0.2)."""
    sigma_h: float = 0.25
    """Standard deviation of the height in the score."""
    min_score: float = 0.2
    """Clusters scoring less are not people."""
    hole_neighbours: int = 2
    """A cluster's surface (the score's area and a detection's ``area``) counts the
    pixels inside its silhouette that the sensor did not measure there, each at its
    neighbours' depth: pixels not the cluster's with at least this many of their
    4-neighbours in it (dropouts and flying pixels at the body's depth edges; 0: its
    measured pixels alone).  A stereo sensor drops or misplaces a share of the edge
    pixels, and at low resolution most of a person's pixels are near an edge: on the
    simulated robot at 160x120 the measured pixels alone held 0.64-0.75 of the body's
    surface in view, with these 0.85-1.00 (median per seed, seeds 11-16), and the
    point-cloud tracker's people were reported by the annotation's rule
    (MIN_VISIBLE_AREA) on a surface a third too small."""
    plan_cell: float = 0.06
    """Plan-view map cell."""
    head_band: float = 0.20
    """Top band of a cluster compared with its middle for the box-top test."""
    flat_tolerance: float = 0.05
    """Cells within this of the top count as flat top."""
    max_flat_top_area: float = 0.08
    """A larger flat top is furniture (a head's is 0.01-0.04 m^2)."""
    max_top_width_ratio: float = 0.75
    """A top band at least this wide relative to the middle is furniture (a person's
    head over shoulders is 0.3-0.6, a box 0.9-1)."""
    plane_tolerance: float = 0.03
    """RANSAC inlier distance of the plane test (``max_plane_fraction``)."""
    max_plane_fraction: float = 0.7
    """A cluster with at least this share of its voxels on one plane is furniture or
    a wall (people: 0.35-0.5)."""
    center_offset: float = 0.10
    """The camera sees the near side of a body: the position is pushed this far
    away from the camera along the ground (about 2 r / pi for a 0.2 m radius)."""
    # -- measurement covariance and fusion ----------------------------------------
    position_sigma: float = 0.08
    """Standard deviation of the position across the line of sight."""
    depth_noise: float = 1.5e-3
    """z-depth noise coefficient: sigma_z = depth_noise * z^2 (Kinect v1)."""
    fusion_radius: float = 0.4
    """Detections of different cameras closer than this are the same person."""
    source: str = "depth"
    """``detect_frame`` input: "depth" images, or "pcd" files where present."""
    seed: int | None = 0
    """Seed of the detector's RANSAC generator (when no ``rng`` is given)."""

    _POSITIVE = ("voxel_size", "ground_threshold", "bandwidth", "cluster_radius",
                 "sigma_o", "sigma_h", "plan_cell", "head_band", "fusion_radius",
                 "position_sigma", "max_depth", "max_point_height", "max_height")

    def __post_init__(self):
        for name in self._POSITIVE:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise UsageError(f"must be a positive number, got {value!r}", field=name)
        for lo, hi in (("min_depth", "max_depth"), ("min_height", "max_height"),
                       ("min_points", "max_points")):
            if not getattr(self, lo) < getattr(self, hi):
                raise UsageError(f"must be less than {hi} ({getattr(self, hi)!r}), got "
                                 f"{getattr(self, lo)!r}", field=lo)
        if self.outlier_k < 1 or self.ground_iterations < 1:
            raise UsageError("outlier_k and ground_iterations must be at least 1",
                             field="outlier_k" if self.outlier_k < 1 else "ground_iterations")
        if self.hole_neighbours not in range(5):
            raise UsageError(f"must be 0-4 (of a pixel's 4 neighbours), got "
                             f"{self.hole_neighbours!r}", field="hole_neighbours")
        if self.source not in ("depth", "pcd"):
            raise UsageError(f"must be 'depth' or 'pcd', got {self.source!r}", field="source")


@dataclass
class ClusterStage:
    """One mean-shift cluster: its mode, voxels (indices into the stage's voxels),
    plan-view maps, features, surface in view, score and the verdict (``reason`` why
    not a person).

    Parameters
    ----------
    mode : numpy.ndarray, shape (2,)
        The mean-shift mode.
    voxels : numpy.ndarray
        Its voxel indices.
    maps : bayestrack.pointcloud.planview.PlanViewMaps, optional
        Its plan-view maps.
    features : bayestrack.pointcloud.planview.ClusterFeatures, optional
        Its features.
    area : float, optional
        Surface of its pixels in view, square metres.
    score : float, optional
        The person score.
    accepted : bool, optional
        Whether it is a person.
    reason : str, optional
        Why not.
    """

    mode: np.ndarray
    voxels: np.ndarray
    maps: PlanViewMaps | None = None
    features: ClusterFeatures | None = None
    area: float = 0.0
    score: float = 0.0
    accepted: bool = False
    reason: str | None = None


@dataclass
class DetectionStages:
    """What each stage produced for one camera, for notebooks and debugging.

    ``voxels`` is the :class:`~bayestrack.pointcloud.filters.VoxelGrid` (camera-frame
    centroids); ``points`` their world coordinates and ``pixels`` the representative
    pixel ``(v, u)`` of each (computed when read: the detection does not need it);
    ``ground_plane`` / ``ceiling_plane`` world-frame planes; ``ground_inliers``,
    ``kept`` (after ground, height, ceiling and outlier removal) masks over the voxels;
    ``heights`` above the fitted ground; ``ground_xy`` the ground projections of the
    kept voxels, ``clustering`` the mean-shift result on them, ``clusters`` the scored
    clusters and ``timings`` seconds per stage.

    Parameters
    ----------
    camera : str
        The camera's name.
    voxels : bayestrack.pointcloud.filters.VoxelGrid, optional
        The voxel grid.
    points, heights, ground_xy : numpy.ndarray, optional
        Per voxel, as above.
    image_width : int, optional
        Width of the camera's image (to turn flat pixel indices into ``pixels``).
    ground_plane, ceiling_plane : bayestrack.pointcloud.ground.Plane, optional
        The planes found.
    ground_inliers, kept : numpy.ndarray of bool, optional
        Masks over the voxels.
    clustering : bayestrack.pointcloud.clustering.MeanShiftResult, optional
        The mean-shift result.
    clusters : list of ClusterStage, optional
        The scored clusters.
    detections : list of PersonDetection, optional
        The camera's detections.
    timings : dict of str to float, optional
        Seconds per stage.
    """

    camera: str
    voxels: VoxelGrid | None = None
    points: np.ndarray | None = None
    image_width: int | None = None
    ground_plane: Plane | None = None
    ground_inliers: np.ndarray | None = None
    ceiling_plane: Plane | None = None
    heights: np.ndarray | None = None
    kept: np.ndarray | None = None
    ground_xy: np.ndarray | None = None
    clustering: MeanShiftResult | None = None
    clusters: list[ClusterStage] = field(default_factory=list)
    detections: list[PersonDetection] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def pixels(self) -> np.ndarray | None:
        """The (M, 2) int32 representative pixel ``(v, u)`` of each voxel."""
        if self.voxels is None:
            return None
        rep = self.voxels.representative
        return np.column_stack([rep // self.image_width,
                                rep % self.image_width]).astype(np.int32)


class PointCloudDetector:
    """People detector on depth images / point clouds of calibrated cameras.

    ``detect_cloud(camera, depth)`` runs one camera; ``detect_frame(rec, frame)`` all
    cameras of a recording's rig (dropouts skipped) with cross-camera fusion.  After
    each call ``stages`` maps camera name to its :class:`DetectionStages`.

    Parameters
    ----------
    config : DetectorConfig, optional
        The detector's parameters (default: their defaults).
    rng : numpy.random.Generator or int or None, optional
        The RANSAC generator (default: seeded with ``config.seed``).
    """

    def __init__(self, config: DetectorConfig | None = None, rng=None):
        self.config = config or DetectorConfig()
        self.rng = as_generator(self.config.seed if rng is None else rng)
        self.stages: dict[str, DetectionStages] = {}

    # -- single camera -----------------------------------------------------------
    def prior_camera(self, camera: Camera) -> Camera:
        """The camera whose world frame carries the ground prior: ``camera`` itself
        when ``use_rig_ground``, else the same intrinsics at the configured height and
        tilt."""
        if self.config.use_rig_ground:
            return camera
        R, t = height_tilt_pose(self.config.camera_height, self.config.camera_tilt)
        return Camera(camera.name, camera.width, camera.height, camera.K, R, t,
                      camera.depth_scale, camera.dist)

    def detect_cloud(self, camera: Camera, depth: np.ndarray, rgb: np.ndarray | None = None,
                     background: np.ndarray | None = None) -> list[PersonDetection]:
        """People seen by one camera in its z-depth image ``depth`` (metres, (H, W),
        0 = no measurement), in the world frame.  ``background`` (the empty scene's
        depth) removes the static scene when ``use_background``; ``rgb`` is accepted for
        interface symmetry and not used (the detector is geometric)."""
        cfg = self.config
        cam = self.prior_camera(camera)
        st = DetectionStages(cam.name)
        self.stages[cam.name] = st
        clock = _Clock(st.timings)
        depth = np.asarray(depth)
        if depth.shape != cam.shape:
            raise ValueError(f"depth is {depth.shape}, camera {cam.name} is {cam.shape}")
        if background is not None and cfg.use_background:
            bg = np.asarray(background, dtype=np.float32)
            # The sensor's noise grows as z^2: far background needs a wider band.
            tol = np.maximum(np.float32(cfg.background_tolerance),
                             np.float32(cfg.background_sigmas * cfg.depth_noise) * bg * bg)
            depth = np.where((bg > 0) & (np.abs(depth - bg) <= tol), np.float32(0), depth)
            clock("background")
        vg = depth_voxel_grid(depth, cam.normalized_coordinates, cfg.voxel_size,
                              cfg.min_depth, cfg.max_depth)
        st.voxels = vg
        st.image_width = cam.width
        pts = cam.camera_to_world(vg.centroids)
        st.points = pts
        clock("voxel_grid")
        if len(pts) == 0:
            return []

        ground, st.ground_inliers = self._ground(pts)
        st.ground_plane = ground
        h = ground.distance(pts)
        st.heights = h
        clock("ground")
        keep = (h > cfg.ground_clearance) & (h < cfg.max_point_height)
        ceiling = self._ceiling(pts, h, ground)
        st.ceiling_plane = ceiling
        if ceiling is not None:
            keep &= ceiling.distance(pts) > cfg.ceiling_margin
        clock("ceiling")
        idx = np.nonzero(keep)[0]
        if len(idx) > cfg.outlier_k:
            idx = idx[statistical_outlier_removal(pts[idx], cfg.outlier_k, cfg.outlier_std)]
        keep = np.zeros(len(pts), dtype=bool)
        keep[idx] = True
        st.kept = keep
        clock("outliers")

        xy = ground.project(pts[idx])[:, :2]
        st.ground_xy = xy
        ms = mean_shift(xy, cfg.bandwidth, min_bin_freq=cfg.min_bin_freq,
                        max_label_distance=cfg.cluster_radius)
        st.clustering = ms
        clock("mean_shift")

        areas = pixel_surface(cam, vg.z2_sum)
        holes = self._holes(cam, vg, idx, ms, depth)
        accepted = []
        # Members of every cluster at once: a stable sort keeps each cluster's points
        # ascending, as np.nonzero(labels == k) lists them.
        by_label = np.argsort(ms.labels, kind="stable")
        bounds = np.searchsorted(ms.labels[by_label], np.arange(len(ms.modes) + 1))
        for k, mode in enumerate(ms.modes):
            members = by_label[bounds[k]:bounds[k + 1]]
            cl = ClusterStage(mode, idx[members])
            st.clusters.append(cl)
            self._judge(cl, cam, pts[cl.voxels], xy[members], h[cl.voxels], areas[cl.voxels],
                        holes[k])
            if cl.accepted:
                accepted.append(cl)
        clock("scoring")

        st.detections = self._detections(cam, depth, vg, accepted)
        clock("output")
        return st.detections

    def detect_pcd(self, camera: Camera, path) -> list[PersonDetection]:
        """:meth:`detect_cloud` on an organised PCD file of ``camera`` (camera frame):
        its z values are the depth image."""
        cloud = read_pcd(path)
        if cloud.shape != camera.shape:
            raise FrameError(f"organised cloud is {cloud.shape[1]}x{cloud.shape[0]}, "
                             f"camera {camera.name} is {camera.width}x{camera.height}", path)
        return self.detect_cloud(camera, cloud_to_depth(cloud))

    # -- all cameras ------------------------------------------------------------
    def detect_frame(self, rec, frame: int) -> list[PersonDetection]:
        """Fused detections of every camera of ``rec`` at ``frame`` (cameras whose image
        is missing are left out, with the recording's dropout warning)."""
        cfg = self.config
        self.stages = {}
        # On a moving rig the cameras of this frame (mountings composed with its
        # odometry): the ground prior z = 0 is then the plane the mounting expects,
        # and detections come out in the world frame.
        cams = rec.cameras_at(frame) if hasattr(rec, "cameras_at") else rec.rig.cameras
        pcds = [rec.pcd_path(frame, c.name) if cfg.source == "pcd" else None for c in cams]
        depths = ([None] * len(cams) if all(p is not None for p in pcds)
                  else rec.depth_frame(frame))
        found = []
        for cam, depth, pcd in zip(cams, depths, pcds):
            if pcd is not None:
                found.extend(self.detect_pcd(cam, pcd))
            elif depth is not None:
                bg = rec.background(cam.name) if cfg.use_background else None
                found.extend(self.detect_cloud(cam, depth, background=bg))
        return fuse_detections(found, cfg.fusion_radius)

    # -- stages -------------------------------------------------------------------
    def _ground(self, pts: np.ndarray):
        cfg = self.config
        prior = Plane(np.array([0.0, 0.0, 1.0]), 0.0)
        near = np.nonzero(np.abs(pts[:, 2]) <= cfg.ground_max_offset + cfg.ground_threshold)[0]
        plane, inl = ransac_plane(pts[near], cfg.ground_threshold, rng=self.rng,
                                  iterations=cfg.ground_iterations, prior=prior,
                                  max_angle=cfg.ground_max_angle,
                                  max_offset=cfg.ground_max_offset)
        inliers = np.zeros(len(pts), dtype=bool)
        if plane is None:
            # Nothing like a floor in view: keep the prior.
            plane = prior
            inliers[np.abs(pts[:, 2]) <= cfg.ground_threshold] = True
        else:
            inliers[near[inl]] = True
        return plane, inliers

    def _ceiling(self, pts: np.ndarray, h: np.ndarray, ground: Plane):
        cfg = self.config
        # A ceiling only matters when it comes below the height cut, so it is looked
        # for in the band between the search height and just above the cut.
        lo, hi = cfg.ceiling_search_height, cfg.max_point_height + cfg.ceiling_margin
        cand = np.nonzero((h > lo) & (h < hi))[0]
        if len(cand) < cfg.ceiling_min_points:
            return None
        # Normal pointing down: the distance to the ceiling is positive below it.
        prior = Plane(-ground.normal, 0.5 * (lo + hi) - ground.offset)
        plane, inl = ransac_plane(pts[cand], cfg.ground_threshold, rng=self.rng,
                                  iterations=cfg.ground_iterations, prior=prior,
                                  max_angle=cfg.ground_max_angle, max_offset=0.5 * (hi - lo))
        if plane is None or inl.sum() < cfg.ceiling_min_points:
            return None
        return plane

    def expected_area(self, cam: Camera, mode: np.ndarray, top: float) -> float:
        """The silhouette area (m^2) a person standing at ground point ``mode`` with
        their top ``top`` metres up shows ``cam``: the side and top views mixed by the
        elevation of the line of sight to the middle of the body
        (:func:`~bayestrack.pointcloud.planview.expected_occupancy`), scaled to the
        person's height with ``area_by_height``."""
        cfg = self.config
        dist = _length(mode - cam.center[:2])
        elevation = np.arctan2(cam.center[2] - 0.5 * top, dist)
        mu_o = expected_occupancy(elevation, cfg.mu_o, cfg.mu_o_top)
        if cfg.area_by_height:
            # a silhouette's height and width both scale with the stature
            mu_o *= (top / cfg.mu_h) ** 2
        return mu_o

    def _holes(self, cam: Camera, vg, idx, ms, depth) -> np.ndarray:
        """Each cluster's surface inside its silhouette that the sensor did not measure
        there (:func:`~bayestrack.pointcloud.filters.hole_z2`), square metres."""
        n = len(ms.modes)
        if self.config.hole_neighbours == 0 or n == 0:
            return np.zeros(n)
        label = np.full(len(vg), -1, dtype=np.int64)
        label[idx] = ms.labels
        return pixel_surface(cam, hole_z2(vg, label, n, depth, self.config.hole_neighbours))

    def _judge(self, cl: ClusterStage, cam: Camera, pts, xy, h, areas,
               holes: float = 0.0) -> None:
        # Cheapest tests first: most clusters are walls and clutter.
        cfg = self.config
        n = len(cl.voxels)
        if n < cfg.min_points:
            cl.reason = "too few points"
            return
        if n > cfg.max_points:
            cl.reason = "too many points"
            return
        top = float(h.max())
        if not cfg.min_height <= top <= cfg.max_height:
            cl.reason = "height"
            return
        mu_o = self.expected_area(cam, cl.mode, top)
        cl.area = float(areas.sum()) + float(holes)
        cl.score = gaussian_score(cl.area, top, mu_o, cfg.sigma_o, cfg.mu_h, cfg.sigma_h)
        if cl.score < cfg.min_score:
            cl.reason = "score"
            return
        cl.reason = self.shape_reason(cl, cam, pts, xy, h, areas)
        cl.accepted = cl.reason is None

    def shape_reason(self, cl: ClusterStage, cam: Camera, pts, xy, h, areas) -> str | None:
        """The shape tests of a cluster (its voxels' world points ``pts``, ground
        projections ``xy``, heights ``h`` and silhouette ``areas``): ``"too wide"``, a
        furniture reason of :func:`~bayestrack.pointcloud.planview.furniture_reason`, or
        ``None``; fills ``cl.maps`` and ``cl.features``."""
        cfg = self.config
        sight = cl.mode - cam.center[:2]
        dist = _length(sight)
        cl.maps = plan_view_maps(xy, h, areas, cfg.plan_cell)
        # Widths across the line of sight are silhouette widths; straight below the
        # camera there is no line of sight on the ground and the principal axis is used.
        across = np.array([-sight[1], sight[0]]) / dist if dist > 0.3 else None
        f = cluster_features(xy, h, cl.maps, across, cfg.head_band, cfg.flat_tolerance)
        cl.features = f
        if f.width > cfg.max_width:
            return "too wide"
        return furniture_reason(pts, f, self.rng, cfg.max_plane_fraction,
                                cfg.plane_tolerance, cfg.max_top_width_ratio,
                                cfg.max_flat_top_area)

    def _detections(self, cam: Camera, depth, vg, accepted) -> list[PersonDetection]:
        cfg = self.config
        if not accepted:
            return []
        # Voxel -> detection label, then one gather over the pixels finds every pixel
        # of every detection.
        label = np.full(len(vg), -1, dtype=np.int64)
        for k, cl in enumerate(accepted):
            label[cl.voxels] = k
        groups = pixels_of_voxel_groups(vg, label, len(accepted), depth)
        center = cam.center[:2]
        out = []
        for cl, (pixels, z) in zip(accepted, groups):
            view = cl.mode - center
            dist = _length(view)
            along = view / dist if dist > 0 else np.array([0.0, 1.0])
            xy = cl.mode + cfg.center_offset * along
            zmed = float(_median(z)) if len(z) else dist
            s_along = np.hypot(cfg.position_sigma, cfg.depth_noise * zmed ** 2)
            across = np.array([-along[1], along[0]])
            cov = (s_along ** 2 * np.outer(along, along)
                   + cfg.position_sigma ** 2 * np.outer(across, across))
            # a body that fills the top row runs off the image: the crown is not seen
            # (the annotation's rule, as models.moving.crown_cut's for the model's
            # bodies; such a cluster's height is where the image ends)
            cut = int(np.count_nonzero(pixels[:, 0] == 0)) >= 2
            out.append(PersonDetection(xy, float(cl.score), float(cl.features.height),
                                       cam.name, pixels, z, cov, cl.area, cut))
        return out


@njit(cache=True)
def _median(values):
    """``np.median`` of a detection's depths: numba's selects the same order
    statistics (and averages the middle two alike), at a fraction of numpy's cost on
    the tens of thousands of pixels of a person."""
    return np.median(values)


def _length(v: np.ndarray) -> float:
    """``np.linalg.norm(v)`` of a vector by its own arithmetic (``sqrt(v . v)``),
    without its overhead (it is called per cluster)."""
    return float(np.sqrt(v.dot(v)))


class _Clock:
    """Accumulates the seconds since the previous call under each stage name.
    ``clock`` is wall time; a benchmark on a shared machine sets it to the process's
    CPU time (``time.process_time``)."""

    clock = staticmethod(time.perf_counter)

    def __init__(self, timings: dict):
        self.timings = timings
        self.last = self.clock()

    def __call__(self, name: str) -> None:
        now = self.clock()
        self.timings[name] = self.timings.get(name, 0.0) + now - self.last
        self.last = now

