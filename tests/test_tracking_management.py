"""Track states, hit/miss rules and the re-identification gallery."""
from __future__ import annotations

import numpy as np
import pytest

from bayestrack.errors import UsageError
from bayestrack.tracking import (AppearanceGallery, DetectionTracker, HitMissManager,
                                 KalmanFilterFactory, TrackState, bhattacharyya_distance)
from bayestrack.tracking.management import Track

RED, GREEN = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])


def new(manager, frame=0, appearance=None):
    return manager.new_track(object(), frame, 0.9, appearance)


def test_tentative_track_is_confirmed_after_enough_hits():
    m = HitMissManager(confirm_time=0.3)
    t = new(m)
    tracks = m.maintain([t], 0)
    assert t.state is TrackState.TENTATIVE and t.id is None
    m.hit(t, 1, 0.8)
    m.maintain(tracks, 1)
    assert t.state is TrackState.TENTATIVE
    m.hit(t, 2, 0.8)
    m.maintain(tracks, 2)
    assert t.state is TrackState.CONFIRMED and t.id == 0 and t.reported


def test_tentative_track_dies_after_misses():
    m = HitMissManager(tentative_time=0.2)
    t = new(m)
    m.miss(t, 1)
    assert t.state is TrackState.TENTATIVE
    m.miss(t, 2)
    assert t.state is TrackState.DELETED
    assert m.maintain([t], 2) == []
    assert len(m.gallery) == 0  # false alarms leave nothing to re-identify


def confirmed(m, appearance=None, frame=0):
    t = new(m, frame, appearance)
    for f in range(1, m.confirm_hits):
        m.hit(t, frame + f, 0.9)
    m.maintain([t], frame + m.confirm_hits - 1, bhattacharyya_distance)
    assert t.state is TrackState.CONFIRMED
    return t


def test_confirmed_track_coasts_then_is_lost_then_deleted():
    m = HitMissManager(coast_time=0.2, delete_time=0.5)
    t = confirmed(m, RED)
    m.miss(t, 3)
    m.miss(t, 4)
    assert t.state is TrackState.CONFIRMED and t.reported  # coasting
    m.miss(t, 5)
    assert t.state is TrackState.LOST and not t.reported
    assert t.id in m.gallery.entries
    m.miss(t, 6)
    m.miss(t, 7)
    assert t.state is TrackState.DELETED
    assert t.id in m.gallery.entries  # kept for re-identification


def test_lost_track_recovers_on_a_hit():
    m = HitMissManager(coast_time=0)
    t = confirmed(m, RED)
    m.miss(t, 3)
    assert t.state is TrackState.LOST
    m.hit(t, 4, 0.9)
    assert t.state is TrackState.CONFIRMED and t.misses == 0
    assert len(m.gallery) == 0


def test_reidentification_gives_the_old_id_back_and_retires_the_lost_track():
    m = HitMissManager(coast_time=0, reid_threshold=0.3)
    a = confirmed(m, RED)
    b = confirmed(m, GREEN)
    m.miss(a, 3)
    assert a.state is TrackState.LOST
    c = confirmed(m, RED * 0.95 + GREEN * 0.05, frame=10)
    assert c.id == a.id and a.state is TrackState.DELETED
    assert m.reidentified == 1 and len(m.gallery) == 0
    d = confirmed(m, np.array([0.0, 0.0, 1.0]), frame=20)  # nobody seen before
    assert d.id not in (a.id, b.id)


def test_gallery_expires_and_thresholds():
    g = AppearanceGallery(max_frames=10, threshold=0.3)
    t = Track(1, None, 0, state=TrackState.LOST, id=7, appearance=RED)
    g.add(t, frame=5)
    assert g.match(RED, bhattacharyya_distance).id == 7
    assert g.match(GREEN, bhattacharyya_distance) is None
    assert g.match(None, bhattacharyya_distance) is None
    g.expire(15)
    assert len(g) == 1
    g.expire(16)
    assert len(g) == 0


def test_bad_counts_are_usage_errors():
    with pytest.raises(UsageError):
        HitMissManager(confirm_time=0)
    with pytest.raises(UsageError):
        HitMissManager(coast_time=3.0, delete_time=3.0)
    with pytest.raises(UsageError, match="same number of frames"):
        HitMissManager(coast_time=0.29, delete_time=0.31, fps=10)
    with pytest.raises(UsageError):
        HitMissManager(fps=0)
    with pytest.raises(UsageError, match="confirm_detections"):
        HitMissManager(confirm_detections=0)


@pytest.mark.parametrize("fps", [5.0, 10.0, 30.0])
def test_limits_are_seconds_counted_at_the_frame_rate(fps):
    m = HitMissManager(confirm_time=0.3, tentative_time=0.2, coast_time=0.3,
                       delete_time=3.0, gallery_time=15.0, fps=fps)
    # Three detections validate a track (the paper's count) sooner than 0.3 s.
    assert m.confirm_hits == min(max(1, round(0.3 * fps)), 3)
    assert m.tentative_misses == max(1, round(0.2 * fps))
    assert m.coast_misses == round(0.3 * fps)
    assert m.delete_misses == round(3.0 * fps)
    assert m.gallery_frames == m.gallery.max_frames == round(15 * fps)
    # A confirmed track is lost after coast_time and deleted after delete_time of
    # misses, whatever the rate.
    t = confirmed(m, RED)
    frame = m.confirm_hits
    lost_at = deleted_at = None
    while t.state is not TrackState.DELETED:
        frame += 1
        m.miss(t, frame)
        if t.state is TrackState.LOST and lost_at is None:
            lost_at = t.misses / fps
    deleted_at = t.misses / fps
    assert lost_at == pytest.approx(0.3 + 1 / fps, abs=0.5 / fps)
    assert deleted_at == pytest.approx(3.0, abs=0.5 / fps)


def test_tracker_and_manager_must_share_the_rate():
    with pytest.raises(UsageError, match="fps"):
        DetectionTracker(manager=HitMissManager(fps=10), fps=30)
    assert DetectionTracker(fps=30).manager.confirm_hits == 3
    assert HitMissManager(fps=30, confirm_detections=10).confirm_hits == 9


class Det:
    def __init__(self, xy, score=0.9):
        self.xy, self.score, self.camera = np.asarray(xy, float), score, "cam0"
        self.pixels = self.depths = None
        self.cov = None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tracker_single_person_lifecycle(seed):
    """A person walking at 1 m/s is reported from the third frame with one id, is
    coasted through a missed frame and dropped after leaving."""
    rng = np.random.default_rng(seed)
    tracker = DetectionTracker(rng=seed, fps=10, appearance_model=None)
    ids = []
    for f in range(30):
        xy = np.array([1.0 + 0.1 * f, 2.0])
        dets = [] if f in (10, 25, 26, 27, 28, 29) else [Det(xy + rng.normal(0, 0.03, 2))]
        rows = tracker.step(f, dets)
        if f < 2:
            assert rows == []
        elif f < 25:
            assert len(rows) == 1
            assert np.hypot(rows[0]["x"] - xy[0], rows[0]["y"] - xy[1]) < 0.15
            assert rows[0]["sxx"] > 0 and rows[0]["syy"] > 0
            ids.append(rows[0]["id"])
    assert len(set(ids)) == 1
    assert rows == []  # four misses past the coasting allowance


def test_tracker_is_reproducible_and_rejects_going_back():
    def run(seed):
        tr = DetectionTracker(rng=seed, appearance_model=None)
        out = []
        for f in range(8):
            out.append(tr.step(f, [Det([f * 0.1, 0.0]), Det([3.0, f * 0.1])]))
        return out, tr
    a, tr = run(3)
    b, _ = run(3)
    assert a == b and len(a[-1]) == 2
    with pytest.raises(UsageError):
        tr.step(2, [])


def test_observers_see_every_frame():
    seen = []
    tr = DetectionTracker(appearance_model=None, rng=0,
                          observers=[lambda f, t: seen.append((f, len(t.tracks)))])
    for f in range(4):
        tr.step(f, [Det([0.0, 0.0])])
    assert seen == [(0, 1), (1, 1), (2, 1), (3, 1)]


def test_tracker_with_kalman_filters_and_max_tracks():
    tr = DetectionTracker(filter_factory=KalmanFilterFactory(), appearance_model=None,
                          max_tracks=1)
    for f in range(6):
        dets = [Det([0.0, 0.0])] + ([Det([3.0, 3.0])] if f > 0 else [])
        rows = tr.step(f, dets)
    assert len(rows) == 1 and rows[0]["x"] == pytest.approx(0.0, abs=1e-6)
