"""A simulated mobile robot: RGB-D cameras on a driving base (issue 16).

The robot's base drives a path (``corridor``: down the middle of a long corridor;
``loop``: a closed loop round a room) at a constant speed; one or two cameras are
mounted on it about 1.2 m up, pitched down.  People walk in the corridor or room
with the simulator's walkers (:func:`~bayestrack.sim.motion.simulate_trajectories`),
passing the robot and each other.  Each frame is rendered by the simulator's own
:class:`~bayestrack.sim.simulator.SimulatedScene` with that frame's cameras, so the
people, depth noise, dropouts and colours are those of the static rooms: by default
articulated walking bodies of varied statures and the realistic stereo noise;
``RobotConfig(ideal=True)`` draws the model's own cylinders with the old noise.

A recording written by :func:`simulate_robot` is a moving rig (FORMAT.md): ``rig.yaml``
holds the mountings on the base, ``odometry.csv`` the true pose of the base,
``odometry_noisy.csv`` what a wheel odometer would report (a scale error, a yaw bias
per metre and a random walk, integrated, so it drifts), and ``gt.csv`` only the
people the cameras see in that frame, as robot data sets are annotated.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from bayestrack.errors import UsageError
from bayestrack.geometry import Area, Camera, Rig
from bayestrack.io import Odometry, RecordingWriter
from bayestrack.io.odometry import rig_at_pose
from bayestrack.models.moving import MIN_VISIBLE_AREA, surface_by_id
from bayestrack.random import as_generator
from bayestrack.sim.bodies import ArticulatedBodies
from bayestrack.sim.motion import MotionConfig, simulate_trajectories
from bayestrack.sim.noise import DepthNoise
from bayestrack.sim.people import BodyVariation
from bayestrack.sim.scene import Room
from bayestrack.sim.simulator import (FrameImages, SimulatedScene, mode_bodies, mode_noise,
                                      prepare_output, walkers_scene)

__all__ = ["ROBOT_PATHS", "RobotConfig", "OdometryNoise", "RobotScene", "build_robot_scene",
           "simulate_robot", "robot_mounting"]

ROBOT_PATHS = ("corridor", "loop")


@dataclass(frozen=True)
class OdometryNoise:
    """Drift of a wheel odometer, integrated from the true motion increments.

    Per run, a distance scale error ~ N(0, ``scale_std``) and a yaw bias ~
    N(0, ``yaw_bias_std``) radians per metre driven (unequal wheel radii); per
    step, a yaw random walk of ``yaw_walk`` radians per square-root metre and a
    distance noise of ``distance_walk`` metres per square-root metre.  The defaults
    (1 %, 0.05 deg/m, 0.2 deg/sqrt(m)) are a well-calibrated differential-drive base
    on a smooth floor.

    Parameters
    ----------
    scale_std : float, optional
        Distance scale error's standard deviation.
    yaw_bias_std : float, optional
        Yaw bias' standard deviation, radians per metre.
    yaw_walk : float, optional
        Yaw random walk, radians per square-root metre.
    distance_walk : float, optional
        Distance noise, metres per square-root metre.
    """

    scale_std: float = 0.01
    yaw_bias_std: float = float(np.radians(0.05))
    yaw_walk: float = float(np.radians(0.2))
    distance_walk: float = 0.005

    def apply(self, poses: np.ndarray, rng) -> np.ndarray:
        """Noisy poses (N, 3) from the true ``poses`` (N, 3) ``x, y, yaw``; the first
        pose is exact (odometry starts at the known pose)."""
        rng = as_generator(rng)
        poses = np.asarray(poses, dtype=np.float64)
        scale = 1.0 + rng.normal(0.0, self.scale_std)
        bias = rng.normal(0.0, self.yaw_bias_std)
        out = poses.copy()
        for i in range(1, len(poses)):
            # The increment in the base frame of the previous pose, as encoders see it.
            d = poses[i, :2] - poses[i - 1, :2]
            c, s = np.cos(poses[i - 1, 2]), np.sin(poses[i - 1, 2])
            forward, side = c * d[0] + s * d[1], -s * d[0] + c * d[1]
            dist = float(np.hypot(forward, side))
            dyaw = _wrap(poses[i, 2] - poses[i - 1, 2])
            root = np.sqrt(dist)
            forward = forward * scale + self.distance_walk * root * rng.standard_normal()
            side = side * scale
            dyaw = dyaw + bias * dist + self.yaw_walk * root * rng.standard_normal()
            c, s = np.cos(out[i - 1, 2]), np.sin(out[i - 1, 2])
            out[i, 0] = out[i - 1, 0] + c * forward - s * side
            out[i, 1] = out[i - 1, 1] + s * forward + c * side
            out[i, 2] = out[i - 1, 2] + dyaw
        return out


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class RobotConfig:
    """A simulated robot recording.

    ``path`` is ``corridor`` or ``loop``; ``speed`` the base's speed in m/s (drawn
    from ``speed_range`` when ``None``), ``cameras`` 1 (looking ahead) or 2 (ahead
    and behind), mounted ``camera_height`` metres up (drawn from
    ``height_range``) pitched down by ``camera_tilt`` radians (drawn from
    ``tilt_range``); on the loop the first camera is turned ``loop_camera_heading``
    to the left, into the loop.  ``size`` is ``(width, height)`` pixels with ``focal`` pixels of
    focal length (default: a Kinect's 58 x 45 degree field of view).  ``people``
    walkers stay in the corridor or room the whole time.

    Parameters
    ----------
    path : {"corridor", "loop"}, optional
        The base's path.
    people, frames : int, optional
        Walkers and frames.
    fps : float, optional
        Frame rate.
    cameras : {1, 2}, optional
        Cameras ahead (and behind).
    size : tuple of int, optional
        Image ``(width, height)``, pixels.
    focal : float, optional
        Focal length, pixels.
    speed, camera_height, camera_tilt : float, optional
        Fixed values of what is otherwise drawn from the ranges below.
    speed_range, height_range, tilt_range : tuple of float, optional
        Ranges of the base speed (m/s), mounting height (m) and tilt (radians).
    corridor_width, loop_radius : float, optional
        The path's geometry, metres.
    room_size : tuple of float, optional
        The loop's room, metres.
    loop_camera_heading : float, optional
        See the attribute.
    rgb : bool, optional
        Write colour images.
    first_frame : int, optional
        Number of the first frame.
    noise : bayestrack.sim.noise.DepthNoise, optional
        Sensor noise (default: the realistic stereo noise, the old one with ``ideal``).
    odometry_noise : OdometryNoise, optional
        Drift of the noisy odometry.
    bodies : BodyVariation or ArticulatedBodies, optional
        Body shapes (default: articulated bodies, cylinders with ``ideal``).
    ideal : bool, optional
        The model's own family, as ``SimulationConfig(ideal=True)``: cylinder people
        and the old ``0.002 z^2`` noise (teaching, and tests of the machinery).
    motion : bayestrack.sim.motion.MotionConfig, optional
        Walker parameters.
    min_visible_area, max_visible_depth : float, optional
        When gt.csv lists a person (attributes below).
    """

    path: str = "corridor"
    people: int = 5
    frames: int = 300
    fps: float = 30.0
    cameras: int = 1
    size: tuple[int, int] = (320, 240)
    focal: float | None = None
    speed: float | None = None
    speed_range: tuple[float, float] = (0.3, 1.0)
    camera_height: float | None = None
    height_range: tuple[float, float] = (1.1, 1.3)
    camera_tilt: float | None = None
    tilt_range: tuple[float, float] = (float(np.radians(3.0)), float(np.radians(10.0)))
    corridor_width: float = 3.0
    room_size: tuple[float, float] = (8.0, 7.0)
    loop_radius: float = 2.0
    loop_camera_heading: float = float(np.radians(60.0))
    """On the loop, the first camera's heading left of the direction of travel."""
    rgb: bool = True
    first_frame: int = 0
    noise: DepthNoise | None = None
    odometry_noise: OdometryNoise = field(default_factory=OdometryNoise)
    bodies: BodyVariation | ArticulatedBodies | None = None
    ideal: bool = False
    motion: MotionConfig = field(default_factory=MotionConfig)
    min_visible_area: float = MIN_VISIBLE_AREA
    """Square metres of a person's surface that must be visible for gt.csv to list
    them (:data:`~bayestrack.models.moving.MIN_VISIBLE_AREA`, the rule the engines
    report people by)."""
    max_visible_depth: float = 8.0
    """Farthest z-depth that counts as seen (the depth sensor's useful range)."""

    def __post_init__(self):
        if self.path not in ROBOT_PATHS:
            raise UsageError(f"robot path must be one of {', '.join(ROBOT_PATHS)}, got "
                             f"{self.path!r}", field="--robot")
        if self.cameras not in (1, 2):
            raise UsageError(f"a robot carries 1 or 2 cameras, got {self.cameras}",
                             field="--cameras")
        if self.frames < 1 or self.people < 0 or not self.fps > 0:
            raise UsageError("need frames >= 1, people >= 0 and a positive fps",
                             field="frames")

    @property
    def sensor_noise(self) -> DepthNoise:
        """The sensor noise: :attr:`noise`, else the mode's default (the static
        rooms' rule, :func:`~bayestrack.sim.simulator.mode_noise`)."""
        return mode_noise(self.noise, self.ideal)

    @property
    def body_variation(self) -> BodyVariation | ArticulatedBodies:
        """How body shapes are drawn: :attr:`bodies`, else the mode's default (the
        static rooms' rule, :func:`~bayestrack.sim.simulator.mode_bodies`)."""
        return mode_bodies(self.bodies, self.ideal)

    @property
    def focal_length(self) -> float:
        # A Kinect v1: 525 px at 640 wide.
        return float(self.focal) if self.focal is not None else 525.0 * self.size[0] / 640.0

    def area_and_room(self, length: float) -> tuple[Area, Room]:
        if self.path == "corridor":
            area = Area(0.0, length, 0.0, self.corridor_width)
        else:
            area = Area(0.0, self.room_size[0], 0.0, self.room_size[1])
        return area, Room(area, furniture=(), walls=True, wall_margin=0.4)


def robot_mounting(name: str, size: tuple[int, int], focal: float, height: float,
                   tilt: float, heading: float = 0.0) -> Camera:
    """A camera on the base (base frame: x forward, y left, z up, origin on the floor):
    ``height`` metres up, looking along the base's ``heading`` (radians from +x),
    pitched down by ``tilt``.  Its ``R``, ``t`` map the base frame to the camera.

    Parameters
    ----------
    name : str
        The camera's name.
    size : tuple of int
        ``(width, height)``, pixels.
    focal : float
        Focal length, pixels.
    height : float
        Height above the floor, metres.
    tilt : float
        Downward pitch, radians.
    heading : float, optional
        Direction on the base, radians from its +x axis.

    Returns
    -------
    bayestrack.geometry.Camera
        The mounting.
    """
    w, h = size
    c, s = np.cos(tilt), np.sin(tilt)
    ch, sh = np.cos(heading), np.sin(heading)
    forward = np.array([c * ch, c * sh, -s])
    right = np.array([sh, -ch, 0.0])
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    K = np.array([[focal, 0.0, (w - 1) / 2], [0.0, focal, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera(name, w, h, K, R, -R @ np.array([0.0, 0.0, height]))


def _base_path(cfg: RobotConfig, speed: float) -> tuple[np.ndarray, float]:
    """True base poses (frames, 3) and the corridor length."""
    t = np.arange(cfg.frames) / cfg.fps
    s = speed * t
    if cfg.path == "corridor":
        # Start 1 m in, end 1 m before the far end, with 4 m of corridor beyond the
        # cameras' view ahead so people stay visible and room to walk.
        length = max(12.0, float(s[-1]) + 6.0)
        y = 0.5 * cfg.corridor_width
        poses = np.column_stack([1.0 + s, np.full_like(s, y), np.zeros_like(s)])
        return poses, length
    cx, cy = 0.5 * cfg.room_size[0], 0.5 * cfg.room_size[1]
    r = cfg.loop_radius
    phi = s / r
    poses = np.column_stack([cx + r * np.cos(phi), cy + r * np.sin(phi), phi + np.pi / 2])
    return poses, 0.0


@dataclass
class RobotScene:
    """A robot simulation in memory: the mountings (``rig``), the true and noisy base
    poses, the room, the walkers and the scene pieces the renderer needs.

    Parameters
    ----------
    rig : bayestrack.geometry.Rig
        The cameras' mountings on the base.
    poses, noisy_poses : numpy.ndarray, shape (frames, 3)
        True and odometry ``(x, y, yaw)`` per frame.
    room : bayestrack.sim.scene.Room
        The room.
    scene : bayestrack.sim.simulator.SimulatedScene
        The walkers and their rendering.
    config : RobotConfig
        The configuration simulated.
    """

    rig: Rig
    poses: np.ndarray
    noisy_poses: np.ndarray
    room: Room
    scene: SimulatedScene
    config: RobotConfig

    @property
    def frames(self) -> list[int]:
        return self.scene.frames

    def rig_at(self, t: int) -> Rig:
        """World-to-camera rig at frame index ``t`` (true pose)."""
        return rig_at_pose(self.rig, self.poses[t])

    def render(self, t: int) -> FrameImages:
        """Frame index ``t`` rendered by the simulator with that frame's cameras."""
        return self.scene.seen_by(self.rig_at(t)).render(t)

    def visible(self, t: int, images: FrameImages) -> np.ndarray:
        """Ids of the people the cameras see in frame index ``t``: at least
        ``min_visible_area`` square metres of their surface in view within
        ``max_visible_depth`` metres, and the top of the head inside the image (as an
        annotator marks a person: someone cut at the chest by the image border is
        not annotated, and no detector of whole people can find them)."""
        cfg = self.config
        ids_t, pos, shapes = self.scene.trajectories.frame(t)
        tops = {int(p): np.array([xy[0], xy[1], hb + 2 * rh])
                for p, xy, (_, hb, rh) in zip(ids_t, pos, shapes)}
        seen = set()
        for cam, ids, clean in zip(self.rig_at(t).cameras, images.ids, images.clean):
            for pid, a in zip(*surface_by_id(cam, clean, ids, cfg.max_visible_depth)):
                if a < cfg.min_visible_area:
                    continue
                uv, z = cam.project(tops[int(pid)])
                if z > 0 and 0 <= uv[0] <= cam.width - 1 and 0 <= uv[1] <= cam.height - 1:
                    seen.add(int(pid))
        return np.array(sorted(seen), dtype=np.int64)


def build_robot_scene(config: RobotConfig | None = None, rng=None) -> RobotScene:
    """The robot, its path, the room and the walkers of ``config`` (no images yet).

    ``rng`` is split into independent streams: the robot's draws (speed, mounting,
    odometry noise), the walkers, their looks, the sensor noise and the walkers' gait
    phases.

    Parameters
    ----------
    config : RobotConfig, optional
        The robot recording (default: its defaults).
    rng : numpy.random.Generator or int or None, optional
        The simulation's randomness.

    Returns
    -------
    RobotScene
        The scene, ready to render.
    """
    cfg = config or RobotConfig()
    # a fifth stream after the four of before, which keep their draws
    robot_rng, walk_rng, looks_rng, sensor_rng, gait_rng = as_generator(rng).spawn(5)
    speed = cfg.speed if cfg.speed is not None else float(robot_rng.uniform(*cfg.speed_range))
    height = (cfg.camera_height if cfg.camera_height is not None
              else float(robot_rng.uniform(*cfg.height_range)))
    tilt = (cfg.camera_tilt if cfg.camera_tilt is not None
            else float(robot_rng.uniform(*cfg.tilt_range)))
    poses, length = _base_path(cfg, speed)
    area, room = cfg.area_and_room(length)
    # Down a corridor the cameras look ahead (and behind); round a loop the people
    # are inside it, so the first camera looks ahead-left, into the loop, and the
    # second the opposite way.
    heading = 0.0 if cfg.path == "corridor" else cfg.loop_camera_heading
    mounts = [robot_mounting("cam0", cfg.size, cfg.focal_length, height, tilt, heading)]
    if cfg.cameras == 2:
        mounts.append(robot_mounting("cam1", cfg.size, cfg.focal_length, height, tilt,
                                     heading + np.pi))
    rig = Rig(tuple(mounts), area, cfg.fps)
    noisy = cfg.odometry_noise.apply(poses, robot_rng)
    traj = simulate_trajectories(room, cfg.frames, cfg.people, cfg.fps, walk_rng, cfg.motion,
                                 cfg.body_variation, False)
    scene = walkers_scene(rig, room, traj, (looks_rng, sensor_rng, gait_rng),
                          cfg.sensor_noise, cfg.body_variation, cfg.first_frame, cfg.rgb)
    return RobotScene(rig, poses, noisy, room, scene, cfg)


def simulate_robot(out_path: str | Path, config: RobotConfig | None = None, rng=None,
                   overwrite: bool = False,
                   progress: Callable[[Iterable, int], Iterable] | None = None) -> Path:
    """Simulate a robot recording and write it to ``out_path``: ``rig.yaml`` (the
    mountings), ``camN/depth`` and ``camN/rgb`` per frame, ``odometry.csv`` (true
    poses), ``odometry_noisy.csv`` (drifting wheel odometry) and ``gt.csv`` (the people
    in view).  There is no ``background.png``: the background moves with the robot.
    The same ``rng`` seed gives identical files.

    Parameters
    ----------
    out_path : str or pathlib.Path
        The recording folder to write.
    config : RobotConfig, optional
        The robot recording.
    rng : numpy.random.Generator or int or None, optional
        The simulation's randomness.
    overwrite : bool, optional
        Replace an existing recording.
    progress : callable, optional
        ``progress(iterable, total)`` wrapping the frame loop.

    Returns
    -------
    pathlib.Path
        ``out_path``.
    """
    cfg = config or RobotConfig()
    out = Path(out_path)
    prepare_output(out, overwrite)
    for name in ("odometry.csv", "odometry_noisy.csv"):
        (out / name).unlink(missing_ok=True)
    robot = build_robot_scene(cfg, rng)
    writer = RecordingWriter(out, robot.rig)
    steps: Iterable[int] = range(cfg.frames)
    if progress is not None:
        steps = progress(steps, cfg.frames)
    traj = robot.scene.trajectories
    rows = []
    for t in steps:
        images = robot.render(t)
        for i, cam in enumerate(robot.rig.cameras):
            writer.write_depth(images.frame, cam.name, writer.to_raw(images.depth[i], i))
            if images.rgb is not None:
                writer.write_rgb(images.frame, cam.name, images.rgb[i])
        ids, pos, shapes = traj.frame(t)
        seen = set(robot.visible(t, images).tolist())
        for pid, xy, (_, hb, rh) in zip(ids, pos, shapes):
            if int(pid) in seen and robot.rig.area.contains(xy):
                rows.append((images.frame, int(pid), float(xy[0]), float(xy[1]), hb + 2 * rh))
    frames = np.array(robot.frames)
    writer.write_odometry(Odometry(frames, robot.poses))
    writer.write_odometry(Odometry(frames, robot.noisy_poses), "odometry_noisy.csv")
    gt = pd.DataFrame(rows, columns=["frame", "id", "x", "y", "height"])
    writer.write_ground_truth(gt.astype({"frame": np.int64, "id": np.int64}))
    return out
