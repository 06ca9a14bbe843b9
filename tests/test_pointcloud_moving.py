"""The point-cloud pipeline on a moving rig: each frame's cameras, the world frame,
results about the people in view."""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from bayestrack.eval import evaluate_tracks
from bayestrack.eval.comparison import rows_to_tracks
from bayestrack.io import load_recording
from bayestrack.io.odometry import camera_at_pose
from bayestrack.methods import get_method
from bayestrack.pointcloud.method import in_view
from bayestrack.sim.robot import RobotConfig, robot_mounting, simulate_robot


def test_in_view_follows_the_robot():
    mount = robot_mounting("cam0", (160, 120), 130.0, 1.2, np.radians(5))
    ahead = camera_at_pose(mount, (0.0, 0.0, 0.0))
    turned = camera_at_pose(mount, (0.0, 0.0, np.pi))
    xy = np.array([[3.0, 0.0], [-3.0, 0.0], [0.2, 0.0], [3.0, 5.0], [12.0, 0.0]])
    assert in_view([ahead], xy, 0.5, 8.0).tolist() == [True, False, False, False, False]
    assert in_view([turned], xy, 0.5, 8.0).tolist() == [False, True, False, False, False]
    assert in_view([ahead, turned], xy, 0.5, 8.0).tolist() == [True, True, False, False,
                                                                 False]


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    path = tmp_path_factory.mktemp("moving") / "corridor"
    simulate_robot(path, RobotConfig(path="corridor", frames=45, fps=30.0, size=(160, 120),
                                     people=3, speed=0.8), rng=11)
    return path


def test_detections_are_in_the_world_frame(corridor):
    """A detection is near a true position of the frame (the robot has moved up to
    1.2 m over the frames: camera-frame positions would be off by that much)."""
    rec = load_recording(corridor)
    gt = rec.ground_truth()
    method = get_method("pointcloud")
    errors = []
    for frame, rows in method.detect(rec, rec.frames[::4]):
        g = gt[gt.frame == frame][["x", "y"]].to_numpy()
        for r in rows:
            if len(g):
                errors.append(np.min(np.hypot(*(g - [r["x"], r["y"]]).T)))
    assert len(errors) >= 8
    assert np.median(errors) < 0.2


@pytest.mark.slow
def test_tracks_report_only_people_in_view(corridor):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(corridor, odometry="odometry_noisy.csv")
    out = list(get_method("pointcloud").track(rec, rec.frames, rng=0))
    cfg_min, cfg_max = 0.5, 8.0
    for frame, rows in out:
        if rows:
            xy = np.array([[r["x"], r["y"]] for r in rows])
            assert in_view(rec.cameras_at(frame), xy, cfg_min, cfg_max).all()
    m = evaluate_tracks(rec.ground_truth(), rows_to_tracks(out), threshold=0.5)
    print({k: m[k] for k in ("mota", "idf1")})
    assert m["mota"] >= 0.8


def test_in_view_needs_the_head_in_the_image():
    # Level camera 1.2 m up with a 24.6 degree half field of view: the top of a
    # 1.6 m head is in the image beyond 0.4 / tan(24.6 deg) = 0.87 m.
    mount = robot_mounting("cam0", (320, 240), 262.5, 1.2, 0.0)
    cam = camera_at_pose(mount, (0.0, 0.0, 0.0))
    xy = np.array([[0.7, 0.0], [1.0, 0.0]])
    assert in_view([cam], xy, 0.3, 8.0).tolist() == [False, True]
    assert in_view([cam], xy, 0.3, 8.0, head_height=None).tolist() == [True, True]


def test_detection_area_is_the_surface_the_annotation_measures(corridor):
    """A detection's surface in view is its pixels' z^2 / (f_x f_y) (the measure of
    ``models.moving.surface_by_id``), and close to the true body's surface in view
    (the detector misses the floor band, dropouts and stray voxels: median ratio 0.79
    here at 160x120, 0.90 at 320x240 round the loop, seed 1), so one threshold,
    MIN_VISIBLE_AREA, means nearly the same on both."""
    from bayestrack.models.moving import pixel_surface, surface_by_id
    from bayestrack.pointcloud.method import build_detector
    from bayestrack.sim.robot import build_robot_scene

    config = RobotConfig(path="corridor", frames=45, fps=30.0, size=(160, 120), people=3,
                         speed=0.8)
    robot = build_robot_scene(config, rng=11)
    rec = load_recording(corridor)
    detector = build_detector()
    ratios = []
    for t in range(0, 45, 6):
        images = robot.render(t)
        ids, pos, _ = robot.scene.trajectories.frame(t)
        cam = robot.rig_at(t).cameras[0]
        people, areas = surface_by_id(cam, images.clean[0], images.ids[0], 8.0)
        true_area = dict(zip(people.tolist(), areas))
        for d in detector.detect_frame(rec, rec.frames[t]):
            assert d.area == pytest.approx(float(pixel_surface(cam, np.sum(d.depths ** 2))),
                                           rel=1e-9)
            near = np.hypot(*(pos - d.xy).T)
            k = int(np.argmin(near))
            if near[k] < 0.4 and true_area.get(int(ids[k]), 0) > 0:
                ratios.append(d.area / true_area[int(ids[k])])
    assert len(ratios) >= 8
    assert 0.7 < np.median(ratios) < 1.02


def _reported(moving: bool, tracks, frame=5):
    from types import SimpleNamespace

    from bayestrack.pointcloud.detection import DetectorConfig
    from bayestrack.pointcloud.method import _in_view_rows

    mount = robot_mounting("cam0", (160, 120), 130.0, 1.2, np.radians(5))
    rec = SimpleNamespace(moving=moving, cameras_at=lambda f: [camera_at_pose(mount, (0, 0, 0))])
    tracker = SimpleNamespace(detector=SimpleNamespace(config=DetectorConfig()), tracks=tracks)
    rows = [{"id": t.id, "x": 3.0, "y": 0.3 * t.id} for t in tracks]
    return [r["id"] for r in _in_view_rows(rec, frame, rows, tracker)]


def test_a_moving_rig_reports_the_people_it_sees_by_their_surface():
    from bayestrack.tracking.management import Track, TrackState

    def track(id, area, last_frame=5):
        return Track(id, None, 0, TrackState.CONFIRMED, id=id, last_frame=last_frame,
                     height=1.7, area=area)

    tracks = [track(0, 0.40), track(1, 0.20), track(2, 0.40, last_frame=4),
              track(3, None), track(4, 0.26)]
    # Seen: enough surface in this frame's cluster; not: too little, or no cluster
    # this frame (coasting); detections without a surface are not judged by it.
    assert _reported(True, tracks) == [0, 3, 4]
    # Negative control: a static rig reports every confirmed track.
    assert _reported(False, tracks) == [0, 1, 2, 3, 4]
