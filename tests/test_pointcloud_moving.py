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


#: The corridor of the tests below: 3 walkers, 45 frames at 30 fps, 160x120.
CORRIDOR = dict(path="corridor", frames=45, fps=30.0, size=(160, 120), people=3, speed=0.8)
#: Seeds of the realistic corridors the accuracy tests pool: 11 was the one seed of
#: these tests on the model's own cylinders, 12-16 held out.
SEEDS = (11, 12, 13, 14, 15, 16)


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    """The machinery's corridor: the model's own people (ideal)."""
    path = tmp_path_factory.mktemp("moving") / "corridor"
    simulate_robot(path, RobotConfig(**CORRIDOR, ideal=True), rng=11)
    return path


@pytest.fixture(scope="module")
def realistic(tmp_path_factory):
    """The realistic corridors (the simulator's default) of :data:`SEEDS`."""
    folder = tmp_path_factory.mktemp("moving-realistic")
    paths = {}
    for seed in SEEDS:
        paths[seed] = folder / f"corridor{seed}"
        simulate_robot(paths[seed], RobotConfig(**CORRIDOR), rng=seed)
    return paths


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


def _tracked(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(path, odometry="odometry_noisy.csv")
    return rec, list(get_method("pointcloud").track(rec, rec.frames, rng=0))


@pytest.mark.slow
def test_tracks_report_only_people_in_view(corridor):
    rec, out = _tracked(corridor)
    cfg_min, cfg_max = 0.5, 8.0
    for frame, rows in out:
        if rows:
            xy = np.array([[r["x"], r["y"]] for r in rows])
            assert in_view(rec.cameras_at(frame), xy, cfg_min, cfg_max).all()
    m = evaluate_tracks(rec.ground_truth(), rows_to_tracks(out), threshold=0.5)
    print({k: m[k] for k in ("mota", "idf1")})
    assert m["mota"] >= 0.8


@pytest.mark.slow
def test_tracking_on_realistic_corridors(realistic):
    """The point-cloud tracker on the realistic corridors (articulated walkers, 15 %
    children, stereo noise), CLEAR MOT pooled over the seeds.  Measured MOTA 0.84,
    0.92, 0.73, 0.75, 0.87, 0.79 on seeds 11-16, pooled 0.83 over 382 annotations, no
    false alarm; before the detector counted the pixels the sensor dropped inside a
    silhouette (``DetectorConfig.hole_neighbours``) and expected a child's area of a
    child (``area_by_height``) 0.70, 0.89, 0.53, -0.50, 0.73, 0.76, pooled 0.68
    (children of 1.36-1.37 m never detected), and before people running off the top
    of the image went unreported (``PersonDetection.crown_cut``; the annotation needs
    the crown in the image) seed 14 had 13 false alarms on its 8 annotations (-0.88),
    pooled 0.80."""
    totals = dict.fromkeys(("num_objects", "num_misses", "num_false_positives",
                            "num_switches"), 0)
    for seed, path in realistic.items():
        rec, out = _tracked(path)
        m = evaluate_tracks(rec.ground_truth(), rows_to_tracks(out), threshold=0.5,
                            frames=rec.frames)
        print(seed, {k: m[k] for k in ("mota", "idf1", *totals)})
        for k in totals:
            totals[k] += m[k]
    errors = totals["num_misses"] + totals["num_false_positives"] + totals["num_switches"]
    mota = 1 - errors / totals["num_objects"]
    print("pooled MOTA", mota, totals)
    assert totals["num_objects"] > 350
    assert mota >= 0.8


def test_in_view_needs_the_head_in_the_image():
    # Level camera 1.2 m up with a 24.6 degree half field of view: the top of a
    # 1.6 m head is in the image beyond 0.4 / tan(24.6 deg) = 0.87 m.
    mount = robot_mounting("cam0", (320, 240), 262.5, 1.2, 0.0)
    cam = camera_at_pose(mount, (0.0, 0.0, 0.0))
    xy = np.array([[0.7, 0.0], [1.0, 0.0]])
    assert in_view([cam], xy, 0.3, 8.0).tolist() == [False, True]
    assert in_view([cam], xy, 0.3, 8.0, head_height=None).tolist() == [True, True]


def _area_ratios(path, seed, ideal=False, **detector):
    """Each detection's area over the true body's surface in view (the annotation's
    ``surface_by_id`` on the noise-free image), with the detection, on the corridor
    of ``seed`` written at ``path``."""
    from bayestrack.models.moving import surface_by_id
    from bayestrack.pointcloud.method import build_detector
    from bayestrack.sim.robot import build_robot_scene

    robot = build_robot_scene(RobotConfig(**CORRIDOR, ideal=ideal), rng=seed)
    rec = load_recording(path)
    det = build_detector(**detector)
    out = []
    for t in range(0, 45, 6):
        images = robot.render(t)
        ids, pos, _ = robot.scene.trajectories.frame(t)
        cam = robot.rig_at(t).cameras[0]
        people, areas = surface_by_id(cam, images.clean[0], images.ids[0], 8.0)
        true_area = dict(zip(people.tolist(), areas))
        for d in det.detect_frame(rec, rec.frames[t]):
            near = np.hypot(*(pos - d.xy).T)
            k = int(np.argmin(near))
            if near[k] < 0.4 and true_area.get(int(ids[k]), 0) > 0:
                out.append((d.area / true_area[int(ids[k])], d, cam))
    return out


def test_detection_area_is_the_surface_the_annotation_measures(corridor):
    """A detection's surface in view is its pixels' z^2 / (f_x f_y) (the measure of
    ``models.moving.surface_by_id``) plus the pixels inside its silhouette the sensor
    did not measure there, each at its neighbours' depth (``hole_neighbours``); on the
    model's own people it is close to the true body's surface in view."""
    from bayestrack.models.moving import pixel_surface

    ratios = []
    for ratio, d, cam in _area_ratios(corridor, 11, ideal=True):
        measured = float(pixel_surface(cam, np.sum(d.depths ** 2)))
        assert measured <= d.area <= 1.5 * measured
        ratios.append(ratio)
    assert len(ratios) >= 8
    assert 0.8 < np.median(ratios) < 1.02
    # its own pixels alone (the negative control): less of the true surface
    alone = []
    for ratio, d, cam in _area_ratios(corridor, 11, ideal=True, hole_neighbours=0):
        assert d.area == pytest.approx(float(pixel_surface(cam, np.sum(d.depths ** 2))),
                                       rel=1e-9)
        alone.append(ratio)
    assert np.median(alone) < np.median(ratios) - 0.05


@pytest.mark.slow
def test_detection_area_on_realistic_corridors(realistic):
    """On the realistic corridors a detection's area is close to the true body's
    surface in view, so one threshold, MIN_VISIBLE_AREA, means nearly the same on
    both.  Measured, median per seed 11-16: 0.85, 0.94, 0.91, 1.00, 0.95, 0.90 (pooled
    0.94); its measured pixels alone (the negative control) 0.64-0.75 (the stereo sensor drops
    or misplaces 30 % and 15 % of the edge pixels, and at 160x120 most of a person's
    pixels are near an edge)."""
    ratios = [r for seed, path in realistic.items() for r, *_ in _area_ratios(path, seed)]
    assert len(ratios) >= 40
    assert 0.85 < np.median(ratios) < 1.05
    alone = [r for seed, path in list(realistic.items())[:3]
             for r, *_ in _area_ratios(path, seed, hole_neighbours=0)]
    assert np.median(alone) < 0.8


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

    def track(id, area, last_frame=5, crown_cut=False):
        return Track(id, None, 0, TrackState.CONFIRMED, id=id, last_frame=last_frame,
                     height=1.7, area=area, crown_cut=crown_cut)

    tracks = [track(0, 0.40), track(1, 0.20), track(2, 0.40, last_frame=4),
              track(3, None), track(4, 0.26), track(5, 0.40, crown_cut=True)]
    # Seen: enough surface in this frame's cluster; not: too little, no cluster this
    # frame (coasting), or a cluster running off the top of the image (no crown in
    # view); detections without a surface are not judged by it.
    assert _reported(True, tracks) == [0, 3, 4]
    # Negative control: a static rig reports every confirmed track.
    assert _reported(False, tracks) == [0, 1, 2, 3, 4, 5]


def test_a_detection_running_off_the_top_of_the_image_is_cut():
    """A person 1.2 m ahead of a level camera 1.2 m up fills the image's top row:
    the detection says the crown is cut; 3 m ahead it is whole (the control)."""
    from bayestrack.pointcloud.detection import PointCloudDetector
    from bayestrack.pointcloud.synthetic import render_scene

    mount = robot_mounting("cam0", (160, 120), 130.0, 1.2, 0.0)
    cam = camera_at_pose(mount, (0.0, 0.0, 0.0))
    cut = {}
    for ahead in (1.2, 3.0):
        depth = render_scene(cam, [], np.array([[ahead, 0.0]]), noise=0.0, rng=0)
        found = PointCloudDetector(rng=0).detect_cloud(cam, depth)
        assert len(found) == 1
        cut[ahead] = found[0].crown_cut
    assert cut == {1.2: True, 3.0: False}
