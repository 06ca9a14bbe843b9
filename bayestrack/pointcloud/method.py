"""The ``pointcloud`` method: point-cloud people detection and tracking by detection
(Munaro & Menegatti, "Fast RGB-D people tracking for service robots").

``detect`` runs :class:`~bayestrack.pointcloud.detection.PointCloudDetector` frame by
frame; ``track`` feeds its detections to a
:class:`~bayestrack.tracking.DetectionTracker` (particle filter per person, GNN
association on motion + colour, hit/miss track management with re-identification).

Options (keyword arguments, e.g. from the command line) are the declared settings
of the parts, by name:

- tracking: ``n_particles``, ``velocity_std``, ``resampler``, ``ess_threshold``
  (:class:`~bayestrack.tracking.ParticleFilterFactory`); ``acceleration_density``
  (:class:`~bayestrack.tracking.ConstantVelocityModel`); ``measurement_std``
  (:class:`~bayestrack.tracking.PositionMeasurementModel`); ``gate_probability``,
  ``appearance_std``, ``appearance_gate``, ``detector_weight``
  (:class:`~bayestrack.tracking.JointLikelihood`); ``confirm_time``,
  ``tentative_time``, ``coast_time``, ``delete_time``, ``min_init_score``,
  ``reid_threshold``, ``gallery_time`` (seconds, counted in frames at the recording's
  rate), ``confirm_detections`` (:class:`~bayestrack.tracking.HitMissManager`);
  ``bins``, ``colour_space``, ``spatial_bandwidth``, ``depth_bandwidth``, ``learning_rate``, ``min_pixels``
  (:class:`~bayestrack.tracking.DepthWeightedHistogram`); ``appearance=False`` tracks
  on motion alone; ``filter="kalman"`` uses Kalman filters instead of particles;
- anything else is a field of the detector's ``DetectorConfig``.
"""
from __future__ import annotations

import numpy as np

import dataclasses
from dataclasses import dataclass, field

from bayestrack.errors import UsageError
from bayestrack.inference.base import FrameEstimate
from bayestrack.methods import Method, register
from bayestrack.models.moving import MIN_VISIBLE_AREA
from bayestrack.pointcloud.detection import DetectorConfig
from bayestrack.random import as_generator
from bayestrack.tracking import (ConstantVelocityModel, DepthWeightedHistogram,
                                 DetectionTracker, GNNAssociator, HitMissManager,
                                 JointLikelihood, KalmanFilterFactory, ParticleFilterFactory,
                                 PositionMeasurementModel)

__all__ = ["detect", "track", "build_tracker", "build_detector", "in_view", "METHOD"]

_PARTS = {
    "filter": ParticleFilterFactory,
    "motion": ConstantVelocityModel,
    "association": JointLikelihood,
    "manager": HitMissManager,
    "appearance": DepthWeightedHistogram,
}
_ALIASES = {"measurement_std": ("measurement", "std")}


def _scalar_fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)
            if f.init and f.name not in ("motion", "measurement")}


def _split_options(opts: dict) -> tuple[dict[str, dict], dict, dict]:
    """Tracking options per part, switches (``appearance``, ``filter``) and the rest
    (detector options)."""
    parts: dict[str, dict] = {name: {} for name in (*_PARTS, "measurement")}
    switches, rest = {}, {}
    for key, value in opts.items():
        if key in ("appearance", "filter"):
            switches[key] = value
            continue
        if key in _ALIASES:
            part, name = _ALIASES[key]
            parts[part][name] = value
            continue
        owners = [part for part, cls in _PARTS.items() if key in _scalar_fields(cls)]
        if owners:
            parts[owners[0]][key] = value
        else:
            rest[key] = value
    return parts, switches, rest


def _make(cls, kwargs: dict):
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise UsageError(f"bad option for {cls.__name__}: {exc}") from None


def build_detector(**opts):
    """A ``PointCloudDetector`` with ``DetectorConfig(**opts)``.

    Parameters
    ----------
    **opts
        :class:`~bayestrack.pointcloud.detection.DetectorConfig` fields.

    Returns
    -------
    PointCloudDetector
        The detector.

    Raises
    ------
    bayestrack.errors.UsageError
        For an unknown option.
    """
    from bayestrack.pointcloud.detection import DetectorConfig, PointCloudDetector

    known = {f.name for f in dataclasses.fields(DetectorConfig)}
    unknown = sorted(set(opts) - known)
    if unknown:
        raise UsageError(f"unknown option(s) {', '.join(unknown)} for method pointcloud",
                         field=unknown[0])
    return PointCloudDetector(_make(DetectorConfig, opts))


def build_tracker(rec, people: int | None = None, rng=None, detector=None,
                  **opts) -> DetectionTracker:
    """The tracker for ``rec`` (its frame rate), reporting at most ``people`` tracks,
    with options as in the module docstring.

    Parameters
    ----------
    rec : bayestrack.io.Recording
        The recording.
    people : int, optional
        At most this many tracks.
    rng : numpy.random.Generator or int or None, optional
        The tracker's generator.
    detector : PointCloudDetector, optional
        A detector to use (then ``opts`` must not hold detector options).
    **opts
        Options as in the module docstring.

    Returns
    -------
    bayestrack.tracking.DetectionTracker
        The tracker.

    Raises
    ------
    bayestrack.errors.UsageError
        For an unknown option or a negative ``people``.
    """
    parts, switches, rest = _split_options(opts)
    if people is not None and people < 0:
        raise UsageError(f"people must not be negative, got {people}", field="--people")
    if detector is None:
        detector = build_detector(**rest)
    elif rest:
        raise UsageError(f"unknown option(s) {', '.join(sorted(rest))}", field=next(iter(rest)))
    motion = _make(ConstantVelocityModel, parts["motion"])
    measurement = _make(PositionMeasurementModel, parts["measurement"])
    kind = switches.get("filter", "particle")
    if kind == "particle":
        factory = _make(ParticleFilterFactory, {**parts["filter"], "motion": motion,
                                                "measurement": measurement})
    elif kind == "kalman":
        kf_opts = {k: v for k, v in parts["filter"].items() if k == "velocity_std"}
        factory = _make(KalmanFilterFactory, {**kf_opts, "motion": motion})
    else:
        raise UsageError(f"filter must be 'particle' or 'kalman', got {kind!r}", field="filter")
    appearance = None
    if switches.get("appearance", True):
        appearance = _make(DepthWeightedHistogram, parts["appearance"])
    visible = None
    if getattr(rec, "moving", False):
        dcfg = detector.config

        def visible(frame, xy):
            return in_view(rec.cameras_at(frame), xy, dcfg.min_depth, dcfg.max_depth)
    return DetectionTracker(
        detector=detector,
        associator=GNNAssociator(_make(JointLikelihood, parts["association"])),
        manager=_make(HitMissManager, {**parts["manager"], "fps": rec.rig.fps}),
        filter_factory=factory, appearance_model=appearance, measurement=measurement,
        rng=as_generator(rng), fps=rec.rig.fps, max_tracks=people, in_view=visible)


def _inside(rows: list[dict], area, report_outside: bool) -> list[dict]:
    # The cameras see beyond the area, and people are tracked there so that they keep
    # their identity when they step back in; results, like the ground truth and the
    # counts of FORMAT.md, are about the people inside it.
    if report_outside:
        return rows
    return [r for r in rows if area.contains(np.array([r["x"], r["y"]]))]


def in_view(cameras, xy: np.ndarray, min_depth: float, max_depth: float,
            body_height: float = 0.9, head_height=1.6) -> np.ndarray:
    """Boolean mask of the ground positions ``xy`` (N, 2) of people a moving rig sees
    in this frame: in at least one of ``cameras``, the body centre (``body_height``
    up) projects into the image between ``min_depth`` and ``max_depth`` and so does
    the top of the head (``head_height`` up, one value or one per person, by default
    a short adult's; ``None`` skips it).
    The head matters on a robot: a person close to a camera 1.2 m up is cut at the
    chest, and annotations (and a detector of whole people) leave them out.

    Parameters
    ----------
    cameras : iterable of bayestrack.geometry.Camera
        The frame's cameras.
    xy : array_like, shape (N, 2)
        Ground positions, metres.
    min_depth, max_depth : float
        The useful depth range, metres.
    body_height : float, optional
        Height of the body centre, metres.
    head_height : float or array_like or None, optional
        Height of the top of the head, metres.

    Returns
    -------
    numpy.ndarray of bool, shape (N,)
        The mask.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    heights = [body_height] + ([head_height] if head_height is not None else [])
    seen = np.zeros(len(xy), dtype=bool)
    for cam in cameras:
        ok = np.ones(len(xy), dtype=bool)
        for h in heights:
            h = np.broadcast_to(np.asarray(h, dtype=float), (len(xy),))
            uv, z = cam.project(np.column_stack([xy, h]))
            with np.errstate(invalid="ignore"):
                ok &= ((uv[:, 0] >= 0) & (uv[:, 0] <= cam.width - 1) & (uv[:, 1] >= 0)
                       & (uv[:, 1] <= cam.height - 1) & (z >= min_depth) & (z <= max_depth))
        seen |= ok
    return seen


def _in_view_rows(rec, frame: int, rows: list[dict], tracker) -> list[dict]:
    # On a moving rig results are about the people the cameras see (FORMAT.md), by
    # the annotation's rule: in view (the top of the head the tallest the track's
    # detections have been) and MIN_VISIBLE_AREA of the body's surface seen, measured
    # on the track's cluster of this frame.  A track coasting without one has no
    # surface in view: what hides a person from the detector (someone in front, the
    # image border) mostly hides them from the annotation too (corridor and loop,
    # seeds 0-2, 1800 frames: reporting coasting tracks made 97 more false positives
    # and 66 fewer misses).
    # A track not seen stays in the tracker, for re-identification, but is not
    # reported.
    if not rows or not getattr(rec, "moving", False):
        return rows
    cfg = tracker.detector.config
    by_id = {t.id: t for t in tracker.tracks if t.id is not None}
    xy = np.array([[r["x"], r["y"]] for r in rows])
    heads = np.array([by_id[r["id"]].height or 1.6 for r in rows])
    seen = in_view(rec.cameras_at(frame), xy, cfg.min_depth, cfg.max_depth,
                   head_height=heads)
    areas = np.array([_surface_seen(by_id[r["id"]], frame) for r in rows])
    seen &= areas >= MIN_VISIBLE_AREA
    # nor one whose crown is above the image (the annotation needs the head top in
    # it; the track's height is then where the image ends, so the test above passes)
    seen &= ~np.array([by_id[r["id"]].crown_cut for r in rows], dtype=bool)
    return [r for r, s in zip(rows, seen) if s]


def _surface_seen(track, frame: int) -> float:
    if track.last_frame != frame:
        return 0.0
    return np.inf if track.area is None else track.area  # detections without a surface


def detect(rec, frames, report_outside: bool = False, **opts):
    """Yield ``(frame, [{"x", "y", "score", "height"}, ...])`` (height: the plan-view
    height of the cluster, its top above the ground) for each of ``frames`` (only
    detections inside the rig's area unless ``report_outside``).

    Parameters
    ----------
    rec : bayestrack.io.Recording
        The recording.
    frames : iterable of int
        The frames.
    report_outside : bool, optional
        Also report detections outside the area.
    **opts
        :class:`~bayestrack.pointcloud.detection.DetectorConfig` fields.

    Yields
    ------
    frame : int
        The frame.
    rows : list of dict
        Its detections.
    """
    detector = build_detector(**opts)
    for frame in frames:
        rows = [{"x": float(d.xy[0]), "y": float(d.xy[1]), "score": float(d.score),
                 "height": float(d.height)}
                for d in detector.detect_frame(rec, frame)]
        yield frame, _inside(rows, rec.rig.area, report_outside)


def track(rec, frames, people=None, rng=None, report_outside: bool = False, **opts):
    """Yield ``(frame, rows)`` with rows ``{id, x, y, sxx, sxy, syy, score}`` of the
    confirmed tracks inside the rig's area (all of them with ``report_outside``), for
    each of ``frames``.

    Parameters
    ----------
    rec : bayestrack.io.Recording
        The recording.
    frames : iterable of int
        The frames.
    people : int, optional
        At most this many tracks.
    rng : numpy.random.Generator or int or None, optional
        The tracker's generator.
    report_outside : bool, optional
        Also report tracks outside the area.
    **opts
        Options as in the module docstring.

    Yields
    ------
    frame : int
        The frame.
    rows : list of dict
        Its tracks.
    """
    tracker = build_tracker(rec, people=people, rng=rng, **opts)
    for frame, rows in tracker.track(rec, frames):
        if not report_outside:
            rows = _in_view_rows(rec, frame, rows, tracker)
        yield frame, _inside(rows, rec.rig.area, report_outside)


# -- the registered method ------------------------------------------------------------
@dataclass(frozen=True)
class PointCloudConfig:
    """Every setting of the ``pointcloud`` method, as declared by its parts:
    ``detector``, ``filter`` (``"particle"`` or ``"kalman"``), ``particles`` (the
    filters' factory with its ``motion`` and ``measurement`` models), ``association``,
    ``manager``, ``appearance`` (``False``: motion alone) with ``histogram``, and
    ``report_outside``.  A field name alone is a key where it is unique
    (``engine.n_particles``, ``engine.acceleration_density``)."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    filter: str = "particle"
    particles: ParticleFilterFactory = field(default_factory=ParticleFilterFactory)
    association: JointLikelihood = field(default_factory=JointLikelihood)
    manager: HitMissManager = field(default_factory=HitMissManager)
    appearance: bool = True
    histogram: DepthWeightedHistogram = field(default_factory=DepthWeightedHistogram)
    report_outside: bool = False

    def __post_init__(self):
        if self.filter not in ("particle", "kalman"):
            raise UsageError(f"filter must be 'particle' or 'kalman', got {self.filter!r}",
                             field="filter")

    def options(self) -> dict:
        """The settings as the keyword options of :func:`build_tracker` (module
        docstring), the detector's included."""
        def own(obj, skip=()):
            return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)
                    if f.init and f.name not in skip}

        p = self.particles
        return {**own(self.detector), **own(p, ("motion", "measurement")), **own(p.motion),
                "measurement_std": p.measurement.std, **own(self.association),
                **own(self.manager), **own(self.histogram), "appearance": self.appearance,
                "filter": self.filter}


def _estimates(rows_by_frame):
    nan = float("nan")
    for frame, rows in rows_by_frame:
        n = len(rows)
        cov = np.array([[[r.get("sxx", nan), r.get("sxy", nan)],
                         [r.get("sxy", nan), r.get("syy", nan)]] for r in rows])
        yield FrameEstimate(frame, np.array([[r["x"], r["y"]] for r in rows]).reshape(n, 2),
                            [r.get("id", k) for k, r in enumerate(rows)], cov.reshape(n, 2, 2),
                            [r.get("score", nan) for r in rows])


class PointCloudAdapter:
    """The ``pointcloud`` method behind the :class:`~bayestrack.inference.base.Engine`
    protocol (:func:`track` for ``run``, :func:`detect` for ``detect``); built from the
    recording, as the method has no scene model."""

    def __init__(self, rec, config: PointCloudConfig = PointCloudConfig(), rng=None):
        self.rec = rec
        self.config = config
        self.rng = rng

    def run(self, frames, people: int | None = None):
        opts = self.config.options()
        return _estimates(track(self.rec, frames, people, self.rng,
                                report_outside=self.config.report_outside, **opts))

    def detect(self, frames, people: int | None = None):
        if people is not None:  # each frame's clusters decide; a known count would be ignored
            raise UsageError("the point-cloud detector works without a known count",
                             field="--people")
        detector_opts = {f.name: getattr(self.config.detector, f.name)
                         for f in dataclasses.fields(self.config.detector)}
        return _estimates(detect(self.rec, frames, report_outside=self.config.report_outside,
                                 **detector_opts))


METHOD = register(Method(
    name="pointcloud",
    description="point-cloud people detection, particle-filter tracking by detection "
                "with GNN association and colour re-identification (Munaro & Menegatti)",
    engine=PointCloudAdapter, config=PointCloudConfig, roles=("detect", "track"),
    uses_model=False, moving=True))
