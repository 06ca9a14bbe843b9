"""The simulated robot: a moving rig with true and drifting odometry, gt of the
people in view."""
import numpy as np
import pytest

from bayestrack.cli import main
from bayestrack.io import load_recording, read_odometry
from bayestrack.sim.robot import OdometryNoise, RobotConfig, build_robot_scene, simulate_robot


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    path = tmp_path_factory.mktemp("robot") / "corridor"
    simulate_robot(path, RobotConfig(path="corridor", frames=12, fps=30.0, size=(96, 72),
                                     people=4, cameras=2), rng=5)
    return path


def test_recording_is_a_moving_rig(corridor):
    rec = load_recording(corridor)
    assert rec.moving and rec.frames == list(range(12)) and rec.rig.fps == 30.0
    poses = rec.odometry.poses
    speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) * 30.0
    assert np.all((speed >= 0.3 - 1e-9) & (speed <= 1.0 + 1e-9))
    for cam in rec.rig.cameras:
        assert 1.1 <= cam.center[2] <= 1.3  # the mounting's height on the base
        assert cam.R[2, 2] < -np.sin(np.radians(2))  # optical axis pitched down
    # The two cameras look ahead and behind.
    first = rec.cameras_at(0)
    assert first[0].R[2] @ first[1].R[2] < -0.9
    noisy = read_odometry(corridor / "odometry_noisy.csv")
    assert np.array_equal(noisy.frames, rec.odometry.frames)
    assert np.allclose(noisy.poses[0], poses[0])
    assert not np.allclose(noisy.poses[1:], poses[1:], atol=1e-6)


def test_gt_lists_only_people_in_view(corridor):
    rec = load_recording(corridor)
    gt = rec.ground_truth()
    robot = build_robot_scene(RobotConfig(path="corridor", frames=12, fps=30.0,
                                          size=(96, 72), people=4, cameras=2), rng=5)
    traj = robot.scene.trajectories
    assert len(gt) > 0
    total = sum(len(ids) for ids in traj.ids)
    assert len(gt) < total  # somebody is out of view at some point
    for r in gt.itertuples():
        top = np.array([r.x, r.y, r.height])
        assert any(np.all(np.isfinite(cam.project(top)[0])) and cam.project(top)[1] > 0
                   for cam in rec.cameras_at(r.frame))


def test_same_seed_same_files(tmp_path, corridor):
    again = tmp_path / "again"
    simulate_robot(again, RobotConfig(path="corridor", frames=12, fps=30.0, size=(96, 72),
                                      people=4, cameras=2), rng=5)
    for name in ("odometry.csv", "odometry_noisy.csv", "gt.csv", "cam1/depth/000007.png"):
        assert (again / name).read_bytes() == (corridor / name).read_bytes()


@pytest.mark.parametrize("seed", [0, 1])
def test_default_robot_is_realistic_and_ideal_the_cylinders(seed):
    """Robots draw what the static rooms draw by default (articulated walkers of
    varied statures with a gait phase of their own, the realistic stereo noise), and
    the model's own cylinders with the old noise when ``ideal``; the robot's own
    draws (speed, mounting, odometry) are the same in both."""
    from bayestrack.sim import DepthNoise

    cfg = dict(path="corridor", frames=4, fps=30.0, size=(96, 72), people=4, rgb=False)
    real = build_robot_scene(RobotConfig(**cfg), rng=seed)
    ideal = build_robot_scene(RobotConfig(**cfg, ideal=True), rng=seed)
    assert real.scene.articulated and not ideal.scene.articulated
    assert real.scene.noise == DepthNoise.realistic() and ideal.scene.noise == DepthNoise()
    assert np.array_equal(real.poses, ideal.poses)
    assert np.array_equal(real.noisy_poses, ideal.noisy_poses)
    phases = real.scene.gait(0)[:, 1]
    assert len(phases) >= 2 and np.ptp(phases) > 0.5  # not everyone in step
    # statures from the adult/child mixture, not the cylinders' 1.75 m body
    statures = real.scene.trajectories.shapes[:, 1] + 2 * real.scene.trajectories.shapes[:, 2]
    assert np.ptp(statures) > 0.05
    a, b = real.render(2), ideal.render(2)
    assert not np.array_equal(a.clean[0], b.clean[0])
    # each frame is the static renderer's image of that frame's cameras
    again = real.scene.seen_by(real.rig_at(2)).render(2, rng=0)
    assert np.array_equal(again.clean[0], a.clean[0]) and np.array_equal(again.ids[0], a.ids[0])


def test_odometry_noise_drifts_like_a_wheel_odometer():
    # A straight 10 m drive: the end-point error grows with the distance driven, on
    # the order of the scale error (1 %), and is zero with the noise off.
    s = np.linspace(0, 10, 301)
    poses = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    errors = []
    for seed in range(20):
        noisy = OdometryNoise().apply(poses, seed)
        errors.append(np.hypot(*(noisy[-1, :2] - poses[-1, :2])))
    assert 0.02 < np.median(errors) < 0.3
    exact = OdometryNoise(0, 0, 0, 0).apply(poses, 0)
    assert np.allclose(exact, poses)


def test_cli_simulate_robot(tmp_path, capsys):
    out = tmp_path / "loop"
    assert main(["simulate", str(out), "--robot", "loop", "--frames", "3", "--fps", "30",
                 "--size", "64x48", "--people", "2"]) == 0
    rec = load_recording(out)
    assert rec.moving and len(rec.rig.cameras) == 1
    # --ideal: the same robot and walkers with the model's cylinders
    assert main(["simulate", str(tmp_path / "ideal"), "--robot", "loop", "--frames", "3",
                 "--fps", "30", "--size", "64x48", "--people", "2", "--ideal"]) == 0
    assert (tmp_path / "ideal" / "odometry.csv").read_bytes() == \
        (out / "odometry.csv").read_bytes()
    assert (tmp_path / "ideal" / "cam0" / "depth" / "000001.png").read_bytes() != \
        (out / "cam0" / "depth" / "000001.png").read_bytes()
    assert main(["info", str(out)]) == 0
    assert main(["simulate", str(tmp_path / "bad"), "--robot", "loop", "--cameras",
                 "3"]) == 2
    assert "--cameras" in capsys.readouterr().err
    # options the robot's walkers do not take are refused by name, nothing written
    for extra in (["--heights", "1.0,1.5"], ["--crowd"], ["--mismatch"], ["--enter-leave"]):
        assert main(["simulate", str(tmp_path / "refused"), "--robot", "loop", *extra]) == 2
        assert extra[0] in capsys.readouterr().err
        assert not (tmp_path / "refused").exists()
