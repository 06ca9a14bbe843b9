"""The generative engines on a moving rig: the posed camera pack, each frame's empty
scene, world-frame tracks of the people in view, and a clear refusal by the methods
that cannot run there."""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from bayestrack.cli import main
from bayestrack.errors import UsageError
from bayestrack.geometry import Area, Rig
from bayestrack.io import load_recording
from bayestrack.io.odometry import camera_at_pose, rig_at_pose
from bayestrack.models import PersonShape
from bayestrack.methods import get_method
from bayestrack.models.moving import MIN_VISIBLE_AREA, crown_cut, visible_area, viewing_pose
from bayestrack.pointcloud.method import in_view
from bayestrack.render.pack import CameraPack, SceneRenderer
from bayestrack.render.posing import pose_pack
from bayestrack.sim.robot import RobotConfig, robot_mounting, simulate_robot

_ARRAYS = ("rays", "ray_xyz", "centers", "basis", "proj", "row_planes")


def _mountings() -> Rig:
    ahead = robot_mounting("cam0", (64, 48), 52.0, 1.2, np.radians(8.0))
    behind = robot_mounting("cam1", (64, 48), 52.0, 1.1, np.radians(5.0), np.pi)
    return Rig((ahead, behind), Area(-6.0, 6.0, -6.0, 6.0), 30.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_posed_pack_is_the_pack_of_the_posed_cameras(seed):
    rng = np.random.default_rng(seed)
    rig = _mountings()
    mounts, pack = CameraPack(rig), CameraPack(rig)
    for _ in range(3):  # posed again and again in place, never drifting
        pose = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi)])
        pose_pack(pack, mounts, pose)
    rebuilt = CameraPack(rig_at_pose(rig, pose))
    for name in _ARRAYS:
        np.testing.assert_allclose(getattr(pack, name), getattr(rebuilt, name), atol=1e-10,
                                   err_msg=name)
    # A renderer built before the poses draws what one of the posed cameras draws.
    people = np.array([[pose[0] + 2.0 * np.cos(pose[2]), pose[1] + 2.0 * np.sin(pose[2])],
                       [pose[0] - 2.5 * np.cos(pose[2]), pose[1] - 2.5 * np.sin(pose[2])]])
    a = SceneRenderer(pack, PersonShape(), capacity=2)
    b = SceneRenderer(rebuilt, PersonShape(), capacity=2)
    a.set_people(people)
    b.set_people(people)
    assert (a.ids >= 0).sum() > 50  # both people seen
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_allclose(a.depth, b.depth, atol=1e-9)


def test_posed_pack_negative_control():
    """The check above can fail: a pack posed at another heading is not that pack."""
    rig = _mountings()
    mounts, pack = CameraPack(rig), CameraPack(rig)
    pose_pack(pack, mounts, (1.0, 2.0, 0.3))
    other = CameraPack(rig_at_pose(rig, (1.0, 2.0, 0.31)))
    assert not np.allclose(pack.rays, other.rays, atol=1e-4)


def test_viewing_pose_looks_at_the_point():
    mount = robot_mounting("cam0", (160, 120), 130.0, 1.2, np.radians(6.0), np.radians(60))
    target = np.array([4.0, 3.5])
    cam = camera_at_pose(mount, viewing_pose(mount, target, 3.0))
    uv, z = cam.project(np.array([[*target, 0.0]]))
    assert abs(uv[0, 0] - (cam.width - 1) / 2) < 1e-6
    assert np.hypot(*(cam.center[:2] - target)) == pytest.approx(3.0)


def _queue(gap):
    """A camera of the corridor robot at the origin looking along +x, a person 3 m
    ahead and one ``gap`` metres behind them, on the same line of sight."""
    cam = camera_at_pose(robot_mounting("cam0", (160, 120), 131.0, 1.2, np.radians(6.0)),
                         (0.0, 0.0, 0.0))
    shape = PersonShape()
    return cam, shape.as_array(2), np.array([[3.0, 0.0], [3.0 + gap, 0.0]])


def test_a_person_behind_another_is_not_seen():
    """The model's surface in view: an adult alone is well over the annotation's
    threshold, the same adult right behind another is not seen (the check can fail
    both ways: offset sideways, both are seen)."""
    cam, shapes, xy = _queue(0.8)
    alone = visible_area([cam], shapes[1:], xy[1:], 8.0)[0, 0]
    both = visible_area([cam], shapes, xy, 8.0)[0]
    assert 0.45 < alone < 0.8  # about an adult's silhouette, square metres
    assert both[0] > MIN_VISIBLE_AREA > both[1]
    assert abs(both[0] - visible_area([cam], shapes[:1], xy[:1], 8.0)[0, 0]) < 1e-9
    side = xy + np.array([[0.0, 0.0], [0.0, 0.9]])  # beside, not behind
    assert np.all(visible_area([cam], shapes, side, 8.0)[0] > MIN_VISIBLE_AREA)
    # Beyond the sensor's range nothing is seen.
    assert visible_area([cam], shapes[1:], xy[1:] + [[6.0, 0.0]], 8.0)[0, 0] == 0.0


def test_a_measured_surface_in_front_hides_a_person():
    """Someone the estimate does not hold (or a wall) hides the person behind them
    when the camera measures them; a measurement behind the body (the floor, the
    person's own surface) does not."""
    cam, shapes, xy = _queue(0.8)
    from bayestrack.render.pack import render_depth

    front = render_depth([cam], shapes[:1], xy[:1])[0]  # the first person, measured
    hidden = visible_area([cam], shapes[1:], xy[1:], 8.0, [front])[0, 0]
    own = render_depth([cam], shapes[1:], xy[1:])[0]
    seen = visible_area([cam], shapes[1:], xy[1:], 8.0, [own + 0.1 * (own > 0)])[0, 0]
    assert hidden < MIN_VISIBLE_AREA < seen
    assert seen == pytest.approx(visible_area([cam], shapes[1:], xy[1:], 8.0)[0, 0])


def test_a_person_running_off_the_top_of_the_image_is_cut():
    """Close to the camera a tall person's crown is above the image: the model's body,
    even at a sunk height whose head top projects inside the image, is cut; the same
    person farther away is not, nor is a short one there (the top row then measures
    the wall behind).  At a side edge the crown is out when less than half the
    measured head is in view."""
    cam = camera_at_pose(robot_mounting("cam0", (160, 120), 131.0, 1.2, np.radians(6.0)),
                         (0.0, 0.0, 0.0))
    shape = PersonShape()
    tall, sunk = shape.for_heights([1.85]), shape.for_heights([1.55])
    from bayestrack.render.pack import render_depth

    def measured(xy, person=tall):  # the true person in front of a wall 6 m away
        d = render_depth([cam], person, xy)[0]
        return np.where(d > 0, d, 6.0)

    near, far = np.array([[1.3, 0.0]]), np.array([[3.0, 0.0]])
    uv, _ = cam.project(np.array([[*near[0], 1.55]]))
    assert uv[0, 1] > 0  # the sunk head top alone says "in the image"
    assert crown_cut([cam], sunk, near, [measured(near)])[0, 0]
    assert not crown_cut([cam], sunk, far, [measured(far)])[0, 0]
    assert not crown_cut([cam], sunk, near, [measured(near, shape.for_heights([1.3]))])[0, 0]
    assert not crown_cut([cam], sunk, near, [None])[0, 0]  # no image, nobody cut
    # at the left edge, 4 m away: the crown just outside, or just inside, the image
    # (u = -2 and +3 px), the estimate drawn 0.1 m inward in both cases
    person = shape.for_heights([1.7])
    def crown_u(y):
        return cam.project(np.array([[4.0, y, 1.7]]))[0][0, 0]

    for u, cut in ((-2.0, True), (3.0, False)):
        y = 2.0
        for _ in range(3):  # the crown's column is nearly linear in y
            y += (u - crown_u(y)) / (crown_u(y + 0.01) - crown_u(y)) * 0.01
        assert crown_u(y) == pytest.approx(u, abs=0.1)
        xy = np.array([[4.0, y]])
        seen = measured(xy, person)
        assert crown_cut([cam], person, xy - [[0.0, 0.1]], [seen])[0, 0] == cut, u


def _range_error(spec, radius, distance=4.0):
    """map's cold-start range error (metres, + too far) on one frame of a robot's camera:
    a cylinder person of body ``radius`` ``distance`` metres ahead in front of a wall
    6 m away, the frame's static structure known everywhere but behind the person (as a
    moving rig's single frame knows it)."""
    from bayestrack.inference.map_engine import MapEngine
    from bayestrack.models import SceneModel
    from bayestrack.render.pack import render_depth

    cam = camera_at_pose(robot_mounting("cam0", (160, 120), 131.0, 1.2, np.radians(6.0)),
                         (0.0, 0.0, 0.0))
    truth = np.array([[distance, 0.3]])
    body = render_depth([cam], np.array([[radius, 1.55, 0.12]]), truth)[0].astype(float)
    ground = cam.ground_depth()
    wall = np.where(np.isfinite(ground), ground, 6.0)
    static = np.where(body > 0, 0.0, wall)
    model = SceneModel(Rig((cam,), Area(0.0, 8.0, -3.0, 3.0), 30.0), spec.shape,
                       spec.observation, spec.prior, [static])
    est = MapEngine(model).fit(model.observe([np.where(body > 0, body, wall)]))
    assert est.n == 1
    return float(np.hypot(*est.positions[0]) - np.hypot(*truth[0]))


def test_map_ranges_people_by_their_depth_on_a_moving_rig():
    """map's model (the robust loss) places a broad and a narrow person on a moving
    rig where their pixels' depth says; the paper's Gaussian loss (the negative
    control) trades range for width (a broad body drawn ~0.9 m too near at 4 m, the
    loop's misranged people), one of the reasons for ``map_engine.MAP_MODEL``."""
    import dataclasses

    method = get_method("map")
    moving = method.default_settings(moving=True).model
    assert moving.observation.loss == "robust"
    for radius in (0.17, 0.24):
        assert abs(_range_error(moving, radius)) < 0.1, radius
    gaussian = dataclasses.replace(moving, observation=dataclasses.replace(
        moving.observation, loss="gaussian"))
    assert _range_error(gaussian, 0.24) < -0.5


def test_moving_model_defaults_are_resolved_for_the_recording(corridor):
    """The recording decides a method's moving-rig model defaults, the command line
    still overrides them.  No registered method differs on a moving rig any more
    (map takes the robust loss everywhere, ``map_engine.MAP_MODEL``), so the
    mechanism is checked on map with a moving-rig default of its own."""
    import argparse
    import dataclasses

    from bayestrack.cli.options import resolve_settings

    assert get_method("map").default_settings().model.observation.loss == "robust"
    method = dataclasses.replace(get_method("map"),
                                 model_defaults={"observation.loss": "gaussian"},
                                 moving_model_defaults={"observation.loss": "robust"})
    assert method.default_settings().model.observation.loss == "gaussian"
    assert method.settings([("model.observation.loss", "gaussian")], moving=True
                           ).model.observation.loss == "gaussian"
    args = argparse.Namespace(recording=str(corridor), odometry=None, config=None, settings=[])
    assert resolve_settings(args, method).model.observation.loss == "robust"
    args.settings = ["model.observation.loss=gaussian"]
    assert resolve_settings(args, method).model.observation.loss == "gaussian"
    static = argparse.Namespace(recording=None, config=None, settings=[])
    assert resolve_settings(static, method).model.observation.loss == "gaussian"
    # and a comparison resolves each recording's settings the same way
    from bayestrack.eval.comparison import method_settings

    both = {"map": method, "pf": get_method("pf")}
    assert method_settings(both, moving=True)["map"].model.observation.loss == "robust"
    assert method_settings(both)["map"].model.observation.loss == "gaussian"


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    path = tmp_path_factory.mktemp("moving-generative") / "corridor"
    # the machinery (world frame, refusals): the model's own people
    simulate_robot(path, RobotConfig(path="corridor", frames=8, fps=30.0, size=(160, 120),
                                     people=2, speed=0.6, ideal=True), rng=3)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("method", ["map", "pf"])
def test_generative_tracks_in_the_world_frame(corridor, method):
    """Each person in view is reported near their true world position (the robot moves
    0.16 m over the frames, with drifting odometry), and nobody out of view."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(corridor, odometry="odometry_noisy.csv")
        out = list(get_method(method).track(rec, rec.frames, rng=0))
    gt = rec.ground_truth()
    assert len(gt) >= len(rec.frames)  # somebody in view throughout
    errors, extra = [], 0
    for frame, rows in out[2:]:  # the filter's first frames are its births
        g = gt[gt.frame == frame][["x", "y"]].to_numpy()
        xy = np.array([[r["x"], r["y"]] for r in rows]).reshape(-1, 2)
        if len(xy):
            assert in_view(rec.cameras_at(frame), xy, 0.5, 8.0, head_height=None).all()
        for p in g:
            errors.append(np.min(np.hypot(*(xy - p).T)) if len(xy) else np.inf)
        extra += max(len(xy) - len(g), 0)
    assert np.median(errors) < 0.25, errors
    assert np.mean(np.array(errors) < 0.5) >= 0.8, errors
    assert extra <= len(out)  # at most one false alarm a frame on average


def _realistic_corridor_mota(path, method, seed, robot="corridor", **options):
    """Tracking metrics of `method` (with settings `options`) on a realistic `robot`
    recording (the simulator's default: articulated walkers, 15 % children, stereo
    noise; 5 walkers, 160x120, 30 fps, 20 frames, drifting odometry) of seed `seed`,
    scored against gt.csv (the people the camera sees)."""
    from bayestrack.eval.mot import evaluate_tracks

    simulate_robot(path, RobotConfig(path=robot, frames=20, size=(160, 120),
                                     speed=0.6), rng=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(path, odometry="odometry_noisy.csv")
        rows = [{"frame": f, **r} for f, rs in get_method(method).track(rec, rec.frames, rng=0,
                                                                         **options)
                for r in rs]
    gt = rec.ground_truth()
    assert len(gt)  # somebody in view
    return evaluate_tracks(gt, pd.DataFrame(rows)[["frame", "id", "x", "y"]], frames=rec.frames)


#: The realistic robots the accuracy tests pool (CLEAR MOT over all of them): down the
#: corridor seeds 3-8, round the loop 1, 3 and 4 (corridor 3 and loop 1 were these
#: tests' on the model's own cylinders, the others held out; corridor 9 and loop 2
#: and 5 have nobody in view for long).
ROBOTS = [("corridor", s) for s in range(3, 9)] + [("loop", s) for s in (1, 3, 4)]


def _pooled_mota(folder, method):
    totals = dict.fromkeys(("num_objects", "num_misses", "num_false_positives",
                            "num_switches"), 0)
    for robot, seed in ROBOTS:
        m = _realistic_corridor_mota(folder / f"{robot}{seed}", method, seed, robot)
        print(robot, seed, round(m["mota"], 3), {k: m[k] for k in totals})
        for k in totals:
            totals[k] += m[k]
    errors = totals["num_misses"] + totals["num_false_positives"] + totals["num_switches"]
    return 1 - errors / totals["num_objects"], totals


@pytest.mark.slow
def test_map_mota_on_realistic_robots(tmp_path):
    """Issue 16's target where the cameras see the people, down a corridor and round
    the loop, on the realistic default.  Measured MOTA 0.94, 0.98, 0.96, 0.79, 0.76,
    0.97 down the corridor (seeds 3-8), 1.00, 1.00, 0.94 round the loop, pooled
    0.92; 0.92, 0.98, 0.96, 0.91, 0.28, 0.95 down the corridor before the point-cloud
    detector the moving rig's empty scene is found with
    (:func:`~bayestrack.background.static_background`'s clusters) counted a
    silhouette's dropped pixels and a child's area (seed 7: a 1.46 m child 6.4 m
    ahead and two walkers 7.5-8 m away were lost); on the model's own cylinders
    (ideal, before) 0.93, 0.98, 0.95, 0.98, 0.62, 0.95 and 1.00, 1.00, 0.96.  The
    loop's was 0.5 with the Gaussian loss (a broad person drawn 0.5 m too near, see
    ``map_engine.MAP_MODEL``)."""
    mota, totals = _pooled_mota(tmp_path, "map")
    print("pooled MOTA", mota, totals)
    assert totals["num_objects"] > 400
    assert mota >= 0.9


@pytest.mark.slow
def test_pf_mota_on_realistic_robots(tmp_path):
    """Issue 16's target for the particle filter, on the same robots as map.
    Measured MOTA 0.89, 0.98, 0.91, 0.91, 0.78, 0.97 down the corridor (seeds 3-8),
    0.95, 1.00, 0.94 round the loop, pooled 0.92; 0.70, 0.98, 0.88, 0.66, 0.28, 0.93
    and 0.95, 1.00, 0.82 before a birth's height was at most 0.16 m under the
    measured crown (``particle_likelihood.BIRTH_MAX_DROP``): its 12th highest point
    lay 0.2-0.9 m under the crown of people 6-8 m away, who were born at the height
    range's floor, and short adults and children died within three frames.  On the
    model's own cylinders (ideal, before) 0.96, 0.84, 0.95, 0.98, 0.62, 0.96 and
    1.00, 1.00, 0.98."""
    mota, totals = _pooled_mota(tmp_path, "pf")
    print("pooled MOTA", mota, totals)
    assert totals["num_objects"] > 400
    assert mota >= 0.9


@pytest.mark.parametrize("method", ["batch", "rjmcmc", "ensemble"])
def test_methods_without_moving_rigs_refuse(corridor, method):
    rec = load_recording(corridor)
    with pytest.raises(UsageError, match="moving rig"):
        list(get_method(method).track(rec, rec.frames[:1]))


def test_cli_refuses_with_one_line(corridor, tmp_path, capsys):
    out = tmp_path / "t.csv"
    assert main(["track", str(corridor), "--method", "rjmcmc", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "moving rig" in err[0] and "--method" in err[0]
    assert not out.exists()


def test_person_depth_follows_the_posed_rig(corridor, monkeypatch):
    """With ``noise_depth="person"`` the depth the likelihood's noise is taken at is the
    posed cameras' :func:`person_entry_depth`: computed again each time the rig is
    posed (``place``), once per pose however many frames are observed there, and not
    at all with the default.  (A robot's cameras stand inside the space people fill,
    so on this rig the entry depth is 0 and the noise that of the sensor at 0 m.)"""
    import bayestrack.models.scene as scene_module
    from bayestrack.models import ObservationModel, SceneModel
    from bayestrack.models.noise_fit import SensorNoise
    from bayestrack.models.observation import person_entry_depth

    calls = []

    def counted(pack, area):
        calls.append(pack.centers.copy())
        return person_entry_depth(pack, area)

    monkeypatch.setattr(scene_module, "person_entry_depth", counted)
    rec = load_recording(corridor)
    sensor = tuple(SensorNoise(0.002, 0.0025, None) for _ in rec.rig.cameras)
    model = SceneModel.from_recording(rec, observation=ObservationModel(
        sensor=sensor, noise_depth="person"))
    poses = (rec.frames[0], rec.frames[-1], rec.frames[0])
    for frame in poses:
        model.pose(frame)
        for _ in range(2):
            np.testing.assert_array_equal(model._person_depth(),
                                          person_entry_depth(model.pack, model.area))
    assert len(calls) == len(poses)
    assert not np.array_equal(calls[0], calls[1])  # the rig moved between them
    assert np.all(model._person_depth() == 0)
    plain = SceneModel.from_recording(rec, observation=ObservationModel(sensor=sensor))
    plain.pose(rec.frames[0])
    assert plain._person_depth() is None and len(calls) == len(poses)
