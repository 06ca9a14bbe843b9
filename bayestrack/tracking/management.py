"""Track management: birth, confirmation, loss, deletion and re-identification.

A :class:`Track` goes through :class:`TrackState`:

Limits are declared in seconds and counted in frames of the recording's rate.

``TENTATIVE`` -- started from an unassociated detection; not reported.  After
``confirm_time`` of associated detections, or ``confirm_detections`` of them if
that is sooner, it becomes ``CONFIRMED``; after
``tentative_time`` of consecutive misses first it is discarded as a false alarm
(Munaro & Menegatti's "fake" tracks).

``CONFIRMED`` -- reported every frame, also while coasting through up to
``coast_time`` of consecutive misses (short occlusions, missed detections).  One
more miss and it is ``LOST``.

``LOST`` -- not reported, still predicted and associable (a hit makes it
``CONFIRMED`` again); after ``delete_time`` of consecutive misses it is
``DELETED``.

A track that becomes lost leaves its appearance in an :class:`AppearanceGallery`
for ``gallery_time``.  A tentative track that is confirmed first looks its
appearance up there: if the nearest entry is closer than ``reid_threshold``
(Bhattacharyya distance) it takes that entry's id, and the old track, if it is still
lost, is retired.  The :class:`TrackManager` contract is what the tracker calls.
"""
from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from bayestrack.errors import UsageError

__all__ = ["TrackState", "Track", "AppearanceGallery", "GalleryEntry", "TrackManager",
           "HitMissManager"]


class TrackState(enum.Enum):
    """Life cycle of a track: tentative until confirmed, lost while coasting without
    detections, deleted at the end."""

    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"
    LOST = "lost"
    DELETED = "deleted"


@dataclass(eq=False)
class Track:
    """One tracked person.  ``key`` is an internal serial number; ``id`` is the
    public identity, given when the track is confirmed (``None`` before).

    Parameters
    ----------
    key : int
        Internal serial number.
    filter : TrackFilter
        The track's state estimate.
    first_frame : int
        Frame of the detection that started it.
    state : TrackState, optional
        Its life-cycle state.
    id : int, optional
        Public identity, once confirmed.
    hits, misses : int, optional
        Consecutive frames with and without an associated detection.
    last_frame : int, optional
        Last frame with a detection.
    score : float, optional
        Score of its last detection.
    appearance : numpy.ndarray, optional
        Running appearance descriptor.
    height : float, optional
        Tallest top of its detections, metres.
    area : float, optional
        Surface in view of its last detection, square metres.
    """

    key: int
    filter: object
    first_frame: int
    state: TrackState = TrackState.TENTATIVE
    id: int | None = None
    hits: int = 1
    misses: int = 0
    last_frame: int = 0
    score: float = 1.0
    appearance: np.ndarray | None = None
    height: float | None = None
    """Tallest top of the person's detections so far (metres), when they carry one."""
    area: float | None = None
    """Surface of the person in view at their last detection (square metres), when
    detections carry one: a moving rig reports the people it sees by it."""
    crown_cut: bool = False
    """Whether the person ran off the top of the image at their last detection (the
    crown not in view): a moving rig does not report them, as the annotation."""

    @property
    def alive(self) -> bool:
        return self.state is not TrackState.DELETED

    @property
    def reported(self) -> bool:
        return self.state is TrackState.CONFIRMED


@dataclass
class GalleryEntry:
    """A lost track's appearance in the gallery.

    Parameters
    ----------
    id : int
        The track's public identity.
    descriptor : numpy.ndarray
        Its appearance descriptor.
    frame : int
        Frame it was lost in.
    track : Track, optional
        The track itself, revived on re-identification.
    """
    id: int
    descriptor: np.ndarray
    frame: int
    track: Track | None = None


class AppearanceGallery:
    """Appearances of tracks that were lost, kept for re-identification.

    Parameters
    ----------
    max_frames : int
        How long an entry is kept, frames.
    threshold : float
        Largest appearance distance of a re-identification.
    """

    def __init__(self, max_frames: int, threshold: float):
        self.max_frames = max_frames
        self.threshold = threshold
        self.entries: dict[int, GalleryEntry] = {}

    def __len__(self) -> int:
        return len(self.entries)

    def add(self, track: Track, frame: int) -> None:
        if track.id is not None and track.appearance is not None:
            self.entries[track.id] = GalleryEntry(track.id, track.appearance.copy(), frame,
                                                  track)

    def remove(self, id: int) -> GalleryEntry | None:
        return self.entries.pop(id, None)

    def expire(self, frame: int) -> None:
        for id in [i for i, e in self.entries.items() if frame - e.frame > self.max_frames]:
            del self.entries[id]

    def match(self, descriptor: np.ndarray | None, distance) -> GalleryEntry | None:
        """The nearest entry under ``threshold`` by ``distance(a, b)``, or ``None``."""
        if descriptor is None or not self.entries:
            return None
        best, best_d = None, self.threshold
        for entry in self.entries.values():
            d = distance(entry.descriptor, descriptor)
            if d < best_d:
                best, best_d = entry, d
        return best


class TrackManager(ABC):
    """Base contract of track management, called by the tracker once per frame."""

    @abstractmethod
    def hit(self, track: Track, frame: int, score: float) -> None:
        """``track`` was associated with a detection of ``score`` in ``frame``."""

    @abstractmethod
    def miss(self, track: Track, frame: int) -> None:
        """``track`` got no detection in ``frame``."""

    @abstractmethod
    def should_initiate(self, score: float) -> bool:
        """Whether an unassociated detection of ``score`` starts a track."""

    @abstractmethod
    def new_track(self, filter, frame: int, score: float, appearance) -> Track:
        """A tentative track with a fresh internal key."""

    @abstractmethod
    def maintain(self, tracks: list[Track], frame: int, distance=None) -> list[Track]:
        """Apply state changes after a frame; the tracks still alive."""


def frames_for(seconds: float, fps: float) -> int:
    """The whole number of frames closest to ``seconds`` at ``fps`` (at least 1)."""
    return max(1, int(np.floor(seconds * fps + 0.5)))


@dataclass
class HitMissManager(TrackManager):
    """Track management by counts of consecutive hits and misses (see module doc).

    Every limit is a duration in seconds, turned into frames with ``fps`` (the
    recording's frame rate), so the same tracker behaves the same at 10 and 30 fps.
    Defaults follow the paper's implementation (tuned at 10 frames per second):
    ``confirm_time`` 0.3 s or ``confirm_detections`` 3, whichever comes first (its
    ``detections_to_validate`` is 3 frames: what validates a track is that many
    agreeing detections, which a 30 fps sensor gives in 0.1 s; measured 9 -> 3
    frames at 30 fps, the room simulator's enter/leave scene, seeds 3-5, made no
    false alarm either way, MOTA 0.972 -> 0.991, and the simulated robots, corridor
    and loop, seeds 0-2, 1800 frames, 2 more false positives, 11 -> 13, for 179
    fewer misses, 461 -> 282), ``delete_time`` 3 s
    (``sec_before_old``), a tentative track dropped after ``tentative_time`` 0.2 s of
    misses (``sec_before_fake``), a confirmed one reported
    while coasting for ``coast_time`` 0.3 s; gallery entries kept ``gallery_time``
    15 s with ``reid_threshold`` 0.4; unassociated detections start tracks when their
    score is at least ``min_init_score`` 0.  The frame counts are the properties
    ``confirm_hits``, ``tentative_misses``, ``coast_misses``, ``delete_misses`` and
    ``gallery_frames``.

    Parameters
    ----------
    confirm_time, tentative_time, coast_time, delete_time, gallery_time : float, optional
        Durations, seconds (above).
    confirm_detections : int, optional
        Consecutive detections that confirm a track sooner than ``confirm_time``.
    min_init_score : float, optional
        Lowest detection score that starts a track.
    reid_threshold : float, optional
        Largest appearance distance of a re-identification.
    fps : float, optional
        The recording's frame rate.
    """

    confirm_time: float = 0.3
    confirm_detections: int = 3
    tentative_time: float = 0.2
    coast_time: float = 0.3
    delete_time: float = 3.0
    min_init_score: float = 0.0
    reid_threshold: float = 0.4
    gallery_time: float = 15.0
    fps: float = 10.0
    gallery: AppearanceGallery = field(init=False, repr=False)
    next_key: int = field(default=0, init=False, repr=False)
    next_id: int = field(default=0, init=False, repr=False)
    reidentified: int = field(default=0, init=False, repr=False)

    def __post_init__(self):
        if not (isinstance(self.fps, (int, float)) and self.fps > 0):
            raise UsageError(f"fps must be positive, got {self.fps!r}", field="fps")
        for name in ("confirm_time", "tentative_time", "delete_time", "gallery_time"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise UsageError(f"{name} must be a positive number of seconds, got "
                                 f"{value!r}", field=name)
        if not (isinstance(self.confirm_detections, (int, np.integer))
                and self.confirm_detections >= 1):
            raise UsageError(f"confirm_detections must be a whole number >= 1, got "
                             f"{self.confirm_detections!r}", field="confirm_detections")
        if not 0 <= self.coast_time < self.delete_time:
            raise UsageError("coast_time must lie in [0, delete_time)", field="coast_time")
        if self.coast_misses >= self.delete_misses:
            raise UsageError(f"coast_time {self.coast_time} s and delete_time "
                             f"{self.delete_time} s are the same number of frames at "
                             f"{self.fps:g} fps", field="coast_time")
        self.gallery = AppearanceGallery(self.gallery_frames, self.reid_threshold)

    @property
    def confirm_hits(self) -> int:
        return min(frames_for(self.confirm_time, self.fps), int(self.confirm_detections))

    @property
    def tentative_misses(self) -> int:
        return frames_for(self.tentative_time, self.fps)

    @property
    def coast_misses(self) -> int:
        return int(np.floor(self.coast_time * self.fps + 0.5))

    @property
    def delete_misses(self) -> int:
        return frames_for(self.delete_time, self.fps)

    @property
    def gallery_frames(self) -> int:
        return frames_for(self.gallery_time, self.fps)

    def should_initiate(self, score: float) -> bool:
        return score >= self.min_init_score

    def new_track(self, filter, frame, score, appearance) -> Track:
        self.next_key += 1
        track = Track(self.next_key, filter, frame, last_frame=frame, score=float(score),
                      appearance=appearance)
        if self.confirm_hits <= 1:
            track.state = TrackState.CONFIRMED  # given its id in maintain()
        return track

    def hit(self, track, frame, score) -> None:
        track.hits += 1
        track.misses = 0
        track.last_frame = frame
        track.score = float(score)
        if track.state is TrackState.LOST:
            track.state = TrackState.CONFIRMED
            self.gallery.remove(track.id)

    def miss(self, track, frame) -> None:
        track.misses += 1
        # A coasting track's confidence fades with the frames it has not been seen.
        track.score *= 0.5
        if track.state is TrackState.TENTATIVE and track.misses >= self.tentative_misses:
            track.state = TrackState.DELETED
        elif track.state is TrackState.CONFIRMED and track.misses > self.coast_misses:
            track.state = TrackState.LOST
            self.gallery.add(track, frame)
        elif track.state is TrackState.LOST and track.misses >= self.delete_misses:
            track.state = TrackState.DELETED

    def _confirm(self, track: Track, frame: int, distance) -> None:
        track.state = TrackState.CONFIRMED
        entry = self.gallery.match(track.appearance, distance) if distance else None
        if entry is None:
            track.id = self.next_id
            self.next_id += 1
            return
        self.gallery.remove(entry.id)
        if entry.track is not None and entry.track.state is TrackState.LOST:
            entry.track.state = TrackState.DELETED
        track.id = entry.id
        self.reidentified += 1

    def maintain(self, tracks, frame, distance=None) -> list[Track]:
        for track in tracks:
            if track.state is TrackState.TENTATIVE and track.hits >= self.confirm_hits:
                self._confirm(track, frame, distance)
            elif track.state is TrackState.CONFIRMED and track.id is None:
                self._confirm(track, frame, distance)
        self.gallery.expire(frame)
        return [t for t in tracks if t.alive]
