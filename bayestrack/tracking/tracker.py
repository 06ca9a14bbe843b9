"""Tracking by detection, composed from parts (Stone Soup style).

:class:`DetectionTracker` owns no algorithm of its own: a detector finds people in a
frame, an appearance model describes them, a data associator pairs them with the
predicted tracks, a filter factory starts a filter per new person and a track
manager decides births, confirmations, losses, deletions and re-identifications.
Each part can be swapped for another with the same contract.

Per frame: predict every live track to the frame time; describe the detections;
associate in two tiers (confirmed and lost tracks first, then tentative ones with
the detections left, so a young track cannot steal an established track's
detection); update the associated tracks' filters and appearances; count misses;
start tentative tracks on the detections left; let the manager confirm (with
re-identification) and delete.  Rows for the confirmed tracks are returned.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from bayestrack.errors import FrameError, UsageError
from bayestrack.random import as_generator, spawn
from bayestrack.tracking.appearance import AppearanceModel, DepthWeightedHistogram
from bayestrack.tracking.association import Candidate, DataAssociator, GNNAssociator
from bayestrack.tracking.filter import ParticleFilterFactory
from bayestrack.tracking.management import HitMissManager, Track, TrackManager, TrackState
from bayestrack.tracking.motion import MeasurementModel, PositionMeasurementModel

__all__ = ["DetectionTracker", "track_rows"]

_TIERS = ((TrackState.CONFIRMED, TrackState.LOST), (TrackState.TENTATIVE,))


def track_rows(tracks: Iterable[Track], max_tracks: int | None = None) -> list[dict]:
    """Output rows ``{id, x, y, sxx, sxy, syy, score}`` of the reported tracks, at most
    ``max_tracks`` of them (those with the most hits), ordered by id.

    Parameters
    ----------
    tracks : iterable of Track
        The tracker's tracks.
    max_tracks : int, optional
        At most this many rows (a known number of people).

    Returns
    -------
    list of dict
        One row per reported track.
    """
    shown = [t for t in tracks if t.reported and t.id is not None]
    if max_tracks is not None and len(shown) > max_tracks:
        shown = sorted(shown, key=lambda t: (-t.hits, t.id))[:max_tracks]
    rows = []
    for t in sorted(shown, key=lambda t: t.id):
        x, y = t.filter.position
        P = t.filter.position_cov
        rows.append({"id": int(t.id), "x": float(x), "y": float(y), "sxx": float(P[0, 0]),
                     "sxy": float(P[0, 1]), "syy": float(P[1, 1]), "score": float(t.score)})
    return rows


def _note_detection(track: Track, cand: Candidate) -> None:
    # The tallest top seen: a body cut by the image border or hidden behind someone
    # only ever looks shorter than it is.  The surface in view is this frame's.
    h = getattr(cand.detection, "height", None)
    if h is not None and np.isfinite(h):
        track.height = float(h) if track.height is None else max(track.height, float(h))
    area = getattr(cand.detection, "area", None)
    if area is not None:
        track.area = float(area)
    track.crown_cut = bool(getattr(cand.detection, "crown_cut", False))


class DetectionTracker:
    """Multi-person tracker from per-frame detections.

    Parameters
    ----------
    detector : object, optional
        Anything with ``detect_frame(rec, frame) -> list of detections`` (each with
        ``xy``, ``score``, ``camera``, ``pixels``, ``depths`` and optional ``cov``);
        only needed by :meth:`track`.  :meth:`step` takes detections directly.
    associator : DataAssociator, optional
        A :class:`~bayestrack.tracking.association.DataAssociator` (default GNN on
        the joint likelihood).
    manager : TrackManager, optional
        A :class:`~bayestrack.tracking.management.TrackManager` (default
        :class:`HitMissManager`).
    filter_factory : callable, optional
        ``factory(xy, R, rng) -> TrackFilter`` (default particle filters).
    appearance_model : AppearanceModel or None, optional
        An :class:`AppearanceModel` (default :class:`DepthWeightedHistogram`), or
        ``None`` to track on motion alone.
    measurement : MeasurementModel, optional
        Gives the covariance of detections that carry none.
    rng : numpy.random.Generator or int or None, optional
        Generator, seed or ``None``; every new track's filter gets a child of it.
    fps : float, optional
        Frame rate, turning frame-index gaps into seconds.
    max_tracks : int, optional
        Report at most this many tracks per frame (a known number of people).
    min_separation : float, optional
        Metres.  Two bodies cannot stand closer than about twice their radius, so a
        detection this close to a live track is that person seen twice (two cameras,
        a split cluster), never a new person, and a tentative track this close to an
        older one is a duplicate and is dropped.
    observers : iterable of callable, optional
        Callables ``observer(frame, tracker)`` run after every frame, to gather
        diagnostics (track states, particle ESS, gallery size) without prints.
    in_view : callable, optional
        On a moving rig, ``in_view(frame, xy)``: mask of the ground positions (n, 2)
        the cameras can see at ``frame``.  A lost track out of view is not missed (no
        detector could find the person there), so it is kept for up to the manager's
        ``gallery_time`` and a person who comes back into view resumes their track
        at once, without a new confirmation.
    """

    def __init__(self, detector=None, associator: DataAssociator | None = None,
                 manager: TrackManager | None = None, filter_factory=None,
                 appearance_model: AppearanceModel | None | str = "default",
                 measurement: MeasurementModel | None = None, rng=None, fps: float = 10.0,
                 max_tracks: int | None = None, min_separation: float = 0.3,
                 observers: Iterable = (), in_view=None):
        if not fps > 0:
            raise UsageError(f"fps must be positive, got {fps}", field="fps")
        self.detector = detector
        self.associator = associator or GNNAssociator()
        self.manager = manager or HitMissManager(fps=fps)
        if getattr(self.manager, "fps", fps) != fps:
            # The manager's limits are seconds counted in frames: at another rate they
            # would be other durations.
            raise UsageError(f"the track manager counts frames at {self.manager.fps:g} fps, "
                             f"the tracker runs at {fps:g}", field="fps")
        self.filter_factory = filter_factory or ParticleFilterFactory()
        self.appearance_model = (DepthWeightedHistogram() if appearance_model == "default"
                                 else appearance_model)
        self.measurement = measurement or PositionMeasurementModel()
        self.rng = as_generator(rng)
        self.fps = float(fps)
        self.max_tracks = max_tracks
        self.min_separation = float(min_separation)
        self.observers = list(observers)
        self.in_view = in_view
        self._unseen: dict[int, int] = {}  # track key -> frames lost out of view
        self.tracks: list[Track] = []
        self.last_frame: int | None = None

    # -- one frame ------------------------------------------------------------
    def _candidates(self, detections, images) -> list[Candidate]:
        out = []
        for det in detections:
            descriptor = None
            if self.appearance_model is not None and images:
                image = images.get(getattr(det, "camera", None))
                if image is not None:
                    descriptor = self.appearance_model.describe(det, image)
            out.append(Candidate(np.asarray(det.xy, dtype=float)[:2],
                                 self.measurement.covariance(getattr(det, "cov", None)),
                                 float(getattr(det, "score", 1.0)), descriptor, det))
        return out

    def step(self, frame: int, detections: list, images: dict | None = None) -> list[dict]:
        """Advance to ``frame`` with its ``detections`` and the colour ``images``
        (camera name -> RGB array or ``None``); rows of the confirmed tracks."""
        if self.last_frame is not None:
            if frame <= self.last_frame:
                raise UsageError(f"frames must increase: {frame} after {self.last_frame}",
                                 field="frame")
            dt = (frame - self.last_frame) / self.fps
            for t in self.tracks:
                t.filter.predict(dt)
        self.last_frame = frame
        candidates = self._candidates(detections, images)
        appearance = self.appearance_model
        free = list(range(len(candidates)))
        missed = []
        for states in _TIERS:
            tier = [t for t in self.tracks if t.state in states]
            if not tier:
                continue
            sub = [candidates[j] for j in free]
            result = self.associator.associate(tier, sub, appearance)
            for i, j in result.pairs:
                track, cand = tier[i], sub[j]
                if track.state is TrackState.LOST:
                    # After several frames unseen the predicted velocity means little,
                    # and conditioning a spread-out prediction on one detection gives
                    # an erratic one: restart the filter at the detection instead.
                    track.filter = self.filter_factory(cand.xy, cand.R, spawn(self.rng, 1)[0])
                else:
                    track.filter.update(cand.xy, cand.R)
                if appearance is not None:
                    track.appearance = appearance.blend(track.appearance, cand.descriptor)
                _note_detection(track, cand)
                self.manager.hit(track, frame, cand.score)
            missed.extend(tier[i] for i in result.unassigned_tracks)
            free = [free[j] for j in result.unassigned_detections]
        for track in self._out_of_view(missed, frame):
            self.manager.miss(track, frame)
        for j in free:
            cand = candidates[j]
            if not self.manager.should_initiate(cand.score) or self._near_a_track(cand.xy):
                continue
            child = spawn(self.rng, 1)[0]
            track = self.manager.new_track(self.filter_factory(cand.xy, cand.R, child),
                                           frame, cand.score, cand.descriptor)
            _note_detection(track, cand)
            self.tracks.append(track)
        distance = appearance.distance if appearance is not None else None
        self.tracks = self.manager.maintain(self._without_duplicates(), frame, distance)
        for observer in self.observers:
            observer(frame, self)
        return track_rows(self.tracks, self.max_tracks)

    def _out_of_view(self, missed: list[Track], frame: int) -> list[Track]:
        """The ``missed`` tracks to count a miss for: all of them on a static rig; on a
        moving one not the lost tracks out of view (for at most ``gallery_time``)."""
        lost = [t for t in missed if t.state is TrackState.LOST]
        if self.in_view is None or not lost:
            return missed
        seen = self.in_view(frame, np.array([t.filter.position for t in lost]))
        limit = getattr(self.manager, "gallery_frames", None)
        keep = set()
        for t, s in zip(lost, seen):
            if s:
                self._unseen.pop(t.key, None)
                continue
            n = self._unseen[t.key] = self._unseen.get(t.key, 0) + 1
            if limit is None or n <= limit:
                keep.add(t.key)
        return [t for t in missed if t.key not in keep]

    def _near_a_track(self, xy: np.ndarray) -> bool:
        return any(t.alive and np.hypot(*(t.filter.position - xy)) < self.min_separation
                   for t in self.tracks)

    def _without_duplicates(self) -> list[Track]:
        """The tracks without the tentative ones closer than ``min_separation`` to an
        older track.  Confirmed tracks are never merged: two people passing close, with
        noisy estimates, must keep both identities."""
        kept: list[Track] = []
        for t in sorted(self.tracks, key=lambda t: (-t.hits, t.first_frame, t.key)):
            if t.alive and t.state is TrackState.TENTATIVE and any(
                    k.alive and np.hypot(*(k.filter.position - t.filter.position))
                    < self.min_separation for k in kept):
                continue
            kept.append(t)
        return [t for t in self.tracks if t in kept]

    # -- a recording --------------------------------------------------------------
    def images(self, rec, frame: int, detections) -> dict:
        """Colour images of the cameras that saw a detection (``None`` if absent)."""
        out = {}
        if self.appearance_model is None:
            return out
        for name in {getattr(d, "camera", None) for d in detections}:
            if name is None:
                continue
            try:
                out[name] = rec.rgb(frame, name)
            except FrameError:
                out[name] = None
        return out

    def track(self, rec, frames: Iterable[int]) -> Iterator[tuple[int, list[dict]]]:
        """Run the detector and the tracker over ``frames`` of ``rec``, yielding
        ``(frame, rows)`` as each frame is done."""
        if self.detector is None:
            raise UsageError("this tracker has no detector", field="detector")
        for frame in frames:
            detections = self.detector.detect_frame(rec, frame)
            yield frame, self.step(frame, detections, self.images(rec, frame, detections))
