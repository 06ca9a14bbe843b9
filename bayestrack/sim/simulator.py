"""The simulator: a room, a rig, walking people, and the recording they make.

:func:`simulate` writes a recording in the layout of FORMAT.md.  The pieces it is made
of are public so tests of other engines can build scenes in memory without files::

    cfg = SimulationConfig(people=2, frames=20)
    scene = build_scene(cfg, rng=1)              # rig, room, trajectories, colours
    frame = scene.render(0, rng=2)               # noisy depth (+ rgb) of every camera
    ids, xy, shapes = scene.trajectories.frame(0)

By default people are articulated bodies (:mod:`bayestrack.sim.bodies`: ellipsoids
and capsules, adults and children, walking), not the model's cylinders, the room has
chairs and a bin besides the table and cabinet, and the sensor noise is
``0.002 + 0.0025 z^2`` with flying pixels at edges: data the model was not made
from (issue 13).  ``SimulationConfig(ideal=True)`` draws today's cylinder people
from the model's own family, in the plain room, with the old ``0.002 z^2`` noise, for
teaching and for tests of the model against itself.

Randomness: one generator is split into independent streams for the walkers, their
looks and the sensor noise, so switching the noise off (or on) leaves the people
walking exactly the same way.
"""
from __future__ import annotations

import re
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bayestrack.errors import UsageError
from bayestrack.geometry import Area, Rig
from bayestrack.io import RecordingWriter
from bayestrack.random import as_generator
from bayestrack.sim.bodies import ArticulatedBodies, gait_states, render_bodies
from bayestrack.sim.motion import MotionConfig, Trajectories, simulate_trajectories
from bayestrack.sim.noise import DepthNoise
from bayestrack.sim.people import SHIRT, SKIN, TROUSERS, BodyVariation, sample_appearance
from bayestrack.sim.scene import Box, Room, make_rig, realistic_furniture
from bayestrack.sim.shading import background_rgb, people_rgb, shade

#: Walkers of a crowded scene: weak, short-range repulsion and a 6 cm gap, so
#: neighbours stand 0.45-0.6 m apart (body centres) instead of keeping a metre.
CROWD_MOTION = MotionConfig(person_strength=0.4, person_range=0.08, gap=0.06,
                            goal_min_distance=0.8, goal_margin=0.05, anisotropy=0.6)

__all__ = ["SimulationConfig", "SimulatedScene", "FrameImages", "build_scene", "simulate",
           "prepare_output", "walkers_scene", "mode_noise", "mode_bodies"]


def mode_noise(noise: DepthNoise | None, ideal: bool) -> DepthNoise:
    """The sensor noise of a simulation: ``noise`` when given, else the mode's default
    (the realistic stereo noise; the old ``0.002 z^2`` one when ``ideal``).  The one
    rule of the static rooms and the robots alike.

    Parameters
    ----------
    noise : DepthNoise or None
        The configured noise.
    ideal : bool
        The model's own family (teaching) instead of realistic data.

    Returns
    -------
    DepthNoise
        The sensor model.
    """
    if noise is not None:
        return noise
    return DepthNoise() if ideal else DepthNoise.realistic()


def mode_bodies(bodies: BodyVariation | ArticulatedBodies | None, ideal: bool,
                mismatch: bool = False, heights: tuple[float, float] | None = None
                ) -> BodyVariation | ArticulatedBodies:
    """How a simulation's bodies are drawn: ``bodies`` when given, else the mode's
    default (articulated people, statures uniform over ``heights`` when given; the
    model's cylinders when ``ideal`` or ``mismatch``), far from the default shape
    with ``mismatch``.  The one rule of the static rooms and the robots alike.

    Parameters
    ----------
    bodies : BodyVariation or ArticulatedBodies or None
        The configured bodies.
    ideal, mismatch : bool
        The modes (:class:`SimulationConfig`).
    heights : tuple of float, optional
        A uniform stature range of articulated people, metres.

    Returns
    -------
    BodyVariation or ArticulatedBodies
        How bodies are drawn.
    """
    if bodies is None:
        if not (ideal or mismatch):
            return ArticulatedBodies(heights=heights)
        bodies = BodyVariation()
    return replace(bodies, mismatch=True) if mismatch else bodies


@dataclass(frozen=True)
class SimulationConfig:
    """Everything that defines a simulated recording except the random seed.

    ``people`` is the number of people present the whole time, or with
    ``enter_leave`` the most present at once (they then come in and go out through
    the area border).  ``ideal`` switches to the model's own family (cylinder
    people, the plain room, the old noise); by default people are articulated
    (:class:`~bayestrack.sim.bodies.ArticulatedBodies`, statures from an
    adult/child mixture, or uniform over ``heights=(lo, hi)``).  ``crowd`` lets
    people walk close together (0.45-0.6 m between body centres).  ``size`` is ``(width, height)`` in pixels, ``focal`` the focal
    length in pixels (default: 250 px at 376 pixels wide, scaled with the width so
    the field of view stays 74 x 51 degrees), ``camera_height`` metres above the
    floor.  ``mismatch`` draws
    body shapes far from the default :class:`~bayestrack.models.PersonShape` (see
    :class:`BodyVariation`); ``noise`` is the sensor model (``DepthNoise.off()`` for
    exact depth); ``rgb`` whether colour images are written.  ``furniture=None``
    places the default table and cabinet, ``()`` none.  Frames are numbered from
    ``first_frame``.

    Parameters
    ----------
    people, frames, cameras : int, optional
        People, frames and cameras.
    size : tuple of int, optional
        ``(width, height)``, pixels.
    fps, focal, camera_height : float, optional
        Frame rate, focal length (pixels) and camera height (metres).
    area : bayestrack.geometry.Area, optional
        The observed area.
    enter_leave, mismatch, rgb, walls, ideal, crowd : bool, optional
        As described above.
    first_frame : int, optional
        Number of the first frame.
    noise : bayestrack.sim.noise.DepthNoise, optional
        The sensor model.
    bodies : BodyVariation or ArticulatedBodies, optional
        How bodies are drawn (default from ``ideal`` and ``mismatch``).
    motion : bayestrack.sim.motion.MotionConfig, optional
        Walker parameters.
    furniture : tuple of bayestrack.sim.scene.Box, optional
        The furniture.
    heights : tuple of float, optional
        A uniform stature range, metres.
    """

    people: int = 3
    frames: int = 100
    cameras: int = 3
    size: tuple[int, int] = (376, 240)
    fps: float = 10.0
    focal: float | None = None
    camera_height: float = 3.0
    area: Area = field(default_factory=lambda: Area(0.0, 6.0, 0.0, 4.0))
    enter_leave: bool = False
    mismatch: bool = False
    rgb: bool = True
    first_frame: int = 0
    noise: DepthNoise | None = None
    bodies: BodyVariation | ArticulatedBodies | None = None
    motion: MotionConfig | None = None
    furniture: tuple[Box, ...] | None = None
    walls: bool = True
    ideal: bool = False
    crowd: bool = False
    heights: tuple[float, float] | None = None

    def __post_init__(self):
        for name in ("people", "frames", "cameras", "first_frame"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value:
                raise UsageError(f"must be an integer, got {value!r}", field=name)
        if self.frames < 1:
            raise UsageError(f"need at least one frame, got {self.frames}", field="frames")
        if self.people < 0:
            raise UsageError(f"must not be negative, got {self.people}", field="people")
        if self.first_frame < 0:
            raise UsageError(f"must not be negative, got {self.first_frame}",
                             field="first_frame")
        if self.ideal and self.heights is not None:
            raise UsageError("heights apply to articulated people, not ideal ones",
                             field="heights")
        if self.mismatch and self.heights is not None:
            raise UsageError("heights apply to articulated people; mismatch draws "
                             "cylinder people", field="heights")

    @property
    def articulated(self) -> bool:
        """Whether people are articulated bodies (the default) or cylinders."""
        return isinstance(self.body_variation, ArticulatedBodies)

    @property
    def body_variation(self) -> BodyVariation | ArticulatedBodies:
        """How body shapes are drawn: :attr:`bodies`, or the default of the mode
        (mismatched cylinders when :attr:`mismatch` is set)."""
        return mode_bodies(self.bodies, self.ideal, self.mismatch, self.heights)

    @property
    def sensor_noise(self) -> DepthNoise:
        """:attr:`noise`, or the default of the mode."""
        return mode_noise(self.noise, self.ideal)

    @property
    def motion_config(self) -> MotionConfig:
        if self.motion is not None:
            return self.motion
        return CROWD_MOTION if self.crowd else MotionConfig()

    def make_room(self) -> Room:
        furniture = self.furniture
        if furniture is None and not self.ideal:
            furniture = realistic_furniture(self.area)
        return Room(self.area, furniture=furniture, walls=self.walls)

    @property
    def focal_length(self) -> float:
        return float(self.focal) if self.focal is not None else 250.0 * self.size[0] / 376.0

    def make_rig(self) -> Rig:
        return make_rig(self.cameras, self.area, self.size, self.focal_length,
                        self.camera_height, self.fps)


@dataclass
class FrameImages:
    """One rendered frame: per camera the measured ``depth`` (float32 metres, 0 = no
    reading), the noise-free ``clean`` depth (float64, ``inf`` where nothing is in
    view), ``ids`` (int32, the person id each pixel sees, -1 for the room) and ``rgb``
    (uint8, or ``None`` when colour is off).

    Parameters
    ----------
    frame : int
        The frame number.
    depth, clean, ids : list of numpy.ndarray
        Per camera, as above.
    rgb : list of numpy.ndarray or None
        Per camera colour images.
    """

    frame: int
    depth: list[np.ndarray]
    clean: list[np.ndarray]
    ids: list[np.ndarray]
    rgb: list[np.ndarray] | None


@dataclass
class SimulatedScene:
    """A simulation in memory: the rig, the room, the people's trajectories and
    colours (``colors`` (n_ids, 3, 3): shirt, trousers, skin), the sensor noise and
    the generator that draws it (``rng``, used when :meth:`render` is given none).

    The empty room's depth and colour per camera are ray-cast once, on first use.

    Parameters
    ----------
    rig : bayestrack.geometry.Rig
        The cameras.
    room : bayestrack.sim.scene.Room
        The room.
    trajectories : bayestrack.sim.motion.Trajectories
        The people.
    colors : numpy.ndarray, shape (n_ids, 3, 3)
        Their colours.
    noise : bayestrack.sim.noise.DepthNoise, optional
        The sensor noise.
    first_frame : int, optional
        Number of the first frame.
    rgb : bool, optional
        Render colour.
    rng : numpy.random.Generator, optional
        The sensor noise's generator.
    articulated : bool, optional
        Render articulated bodies instead of cylinders.
    gait_phase : numpy.ndarray, shape (n_ids,), optional
        Each id's gait phase when first seen, radians (default 0: legs together).
    """

    rig: Rig
    room: Room
    trajectories: Trajectories
    colors: np.ndarray
    noise: DepthNoise = field(default_factory=DepthNoise)
    first_frame: int = 0
    rgb: bool = True
    rng: np.random.Generator | None = None
    articulated: bool = False
    gait_phase: np.ndarray | None = None
    _background: list | None = field(default=None, repr=False)
    _pack: object = field(default=None, repr=False)
    _gait: list | None = field(default=None, repr=False)

    @property
    def frames(self) -> list[int]:
        """The frame numbers of the sequence."""
        return list(range(self.first_frame, self.first_frame + len(self.trajectories)))

    def seen_by(self, rig: Rig) -> "SimulatedScene":
        """The same people, looks, gait and noise generator seen by other cameras
        ``rig`` (a moving rig's cameras of one frame): what is of the cameras (the
        empty room's images, the camera pack) is redone, what is of the people (the
        gait, computed once here) is shared."""
        if self.articulated:
            self.gait(0)
        return replace(self, rig=rig, _background=None, _pack=None)

    def _backgrounds(self):
        if self._background is None:
            out = []
            for cam in self.rig.cameras:
                hits = self.room.raycast(cam.center, cam.rays)
                out.append((hits.depth, background_rgb(self.room, hits) if self.rgb else None))
            self._background = out
        return self._background

    def background_depth(self, cam: int) -> np.ndarray:
        """Noise-free z-depth of the empty room in camera ``cam`` (``inf`` = nothing)."""
        return self._backgrounds()[cam][0]

    def background_measurement(self, cam: int) -> np.ndarray:
        """What ``background.png`` holds: the empty room's depth without noise, with
        the sensor's range limits and rounding (float32 metres, 0 = no reading)."""
        return self.noise.limit(self.background_depth(cam))

    def render(self, t: int, rng=None, noise: DepthNoise | None = None) -> FrameImages:
        """Render frame index ``t`` (0-based) of every camera; ``noise`` overrides the
        scene's sensor model (``DepthNoise.off()`` for exact depth), ``rng`` the
        scene's noise generator."""
        from bayestrack.render import render_depth

        noise = self.noise if noise is None else noise
        if noise.is_random:
            if rng is None:
                if self.rng is None:
                    self.rng = as_generator(None)
                rng = self.rng
            rng = as_generator(rng)
        pids, positions, shapes = self.trajectories.frame(t)
        backgrounds = self._backgrounds()
        if self.articulated:
            return self._render_articulated(t, rng, noise, pids, positions, shapes,
                                            backgrounds)
        if len(pids):
            if self._pack is None:
                from bayestrack.render import CameraPack

                self._pack = CameraPack(self.rig)
            person_depth, person_index = render_depth(self._pack, shapes, positions,
                                                      return_ids=True)
        else:
            person_depth = [np.zeros(c.shape, np.float32) for c in self.rig.cameras]
            person_index = [np.full(c.shape, -1, np.int32) for c in self.rig.cameras]
        depths, cleans, id_maps, rgbs = [], [], [], []
        for cam, (bg, bg_rgb), pd_, pi in zip(self.rig.cameras, backgrounds, person_depth,
                                              person_index):
            # A person pixel wins where the person is in front of the room's surface
            # (furniture can hide a person's legs).
            front = (pi >= 0) & (pd_ < bg)
            clean = np.where(front, pd_.astype(np.float64), bg)
            index = np.where(front, pi, -1).astype(np.int32)
            depths.append(noise.apply(clean, rng))
            cleans.append(clean)
            pid_of = np.append(pids, -1).astype(np.int32)  # index -1 -> id -1
            id_maps.append(pid_of[index])
            if self.rgb:
                img = bg_rgb.copy().reshape(-1, 3)
                flat, colors = people_rgb(cam, pd_, index, positions, shapes,
                                          self.colors[pids])
                img[flat] = colors
                img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
                rgbs.append(img.reshape(cam.shape + (3,)))
        return FrameImages(self.first_frame + t, depths, cleans, id_maps,
                           rgbs if self.rgb else None)

    def fitted_noise(self, max_frames: int = 20, rng=0) -> tuple:
        """Each camera's :class:`~bayestrack.models.noise_fit.SensorNoise` fitted as
        :meth:`SceneModel.from_recording <bayestrack.models.SceneModel.from_recording>`
        would from the written recording: pass it as ``ObservationModel(sensor=...)``
        to in-memory models.  Frames are rendered with their own generator ``rng``
        so the scene's noise stream is left untouched."""
        from bayestrack.models.noise_fit import fit_sensor_noise

        n = len(self.trajectories)
        pick = np.unique(np.linspace(0, n - 1, min(max_frames, n)).astype(int))
        gen = as_generator(rng)
        images = [self.render(int(t), rng=gen).depth for t in pick]
        return tuple(fit_sensor_noise(np.array([im[i] for im in images]),
                                      self.background_measurement(i), cam.depth_scale)
                     for i, cam in enumerate(self.rig.cameras))

    def gait(self, t: int) -> np.ndarray:
        """(n_t, 3) ``[heading, phase, speed]`` of the people at frame index ``t``."""
        if self._gait is None:
            tr = self.trajectories
            self._gait = gait_states(tr.positions, tr.ids, tr.velocities, tr.shapes, tr.fps,
                                     self.gait_phase)
        return self._gait[t]

    def _render_articulated(self, t, rng, noise, pids, positions, shapes, backgrounds):
        gait = self.gait(t)
        part_color = np.array([SKIN, SHIRT, TROUSERS, SHIRT])  # by part code
        depths, cleans, id_maps, rgbs = [], [], [], []
        pid_of = np.append(pids, -1).astype(np.int32)  # index -1 -> id -1
        for cam, (bg, bg_rgb) in zip(self.rig.cameras, backgrounds):
            body = render_bodies(cam, positions, shapes, gait)
            front = (body.index >= 0) & (body.depth < bg)
            clean = np.where(front, body.depth, bg)
            index = np.where(front, body.index, -1).astype(np.int32)
            depths.append(noise.apply(clean, rng))
            cleans.append(clean)
            id_maps.append(pid_of[index])
            if self.rgb:
                img = bg_rgb.copy()
                if front.any():
                    k = index[front]
                    part = body.part[front].astype(np.int64)
                    color = self.colors[pids[k], part_color[part]].astype(np.float64)
                    img[front] = shade(color, body.normal[front])
                rgbs.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        return FrameImages(self.first_frame + t, depths, cleans, id_maps,
                           rgbs if self.rgb else None)

    def ground_truth(self):
        """gt.csv rows (frame, id, x, y, height) of the people inside the area."""
        return self.trajectories.ground_truth(self.rig.area, self.first_frame)


def build_scene(config: SimulationConfig | None = None, rng=None) -> SimulatedScene:
    """The rig, room, trajectories and colours of ``config`` (no images yet).

    ``rng`` is split into independent streams: the walkers, their looks, the sensor
    noise (which the scene keeps for :meth:`SimulatedScene.render`) and the walkers'
    gait phases when first seen.

    Parameters
    ----------
    config : SimulationConfig, optional
        The simulation (default: its defaults).
    rng : numpy.random.Generator or int or None, optional
        The simulation's randomness.

    Returns
    -------
    SimulatedScene
        The scene, ready to render.
    """
    config = config or SimulationConfig()
    # a fourth stream, so that the first three (and the recordings' walkers, looks
    # and noise) are those of a spawn(3)
    walk_rng, looks_rng, sensor_rng, gait_rng = as_generator(rng).spawn(4)
    room = config.make_room()
    rig = config.make_rig()
    traj = simulate_trajectories(room, config.frames, config.people, config.fps, walk_rng,
                                 config.motion_config, config.body_variation,
                                 config.enter_leave)
    return walkers_scene(rig, room, traj, (looks_rng, sensor_rng, gait_rng),
                         config.sensor_noise, config.body_variation, config.first_frame,
                         config.rgb)


def walkers_scene(rig: Rig, room: Room, trajectories: Trajectories, streams,
                  noise: DepthNoise, bodies: BodyVariation | ArticulatedBodies,
                  first_frame: int = 0, rgb: bool = True) -> SimulatedScene:
    """The scene of walkers ``trajectories`` in ``room`` seen by ``rig``: their looks,
    their gait phases and the sensor noise drawn from ``streams`` (looks, sensor, gait
    generators), as :func:`build_scene` and the robot's
    :func:`~bayestrack.sim.robot.build_robot_scene` both build it.

    Parameters
    ----------
    rig : bayestrack.geometry.Rig
        The cameras.
    room : bayestrack.sim.scene.Room
        The room.
    trajectories : bayestrack.sim.motion.Trajectories
        The walkers.
    streams : tuple of numpy.random.Generator
        The looks', sensor noise's and gait phases' generators.
    noise : DepthNoise
        The sensor noise.
    bodies : BodyVariation or ArticulatedBodies
        How the walkers' bodies were drawn: articulated bodies are rendered as such,
        the others as the model's cylinders.
    first_frame : int, optional
        Number of the first frame.
    rgb : bool, optional
        Render colour.

    Returns
    -------
    SimulatedScene
        The scene, ready to render.
    """
    looks_rng, sensor_rng, gait_rng = streams
    colors = sample_appearance(looks_rng, trajectories.n_ids)
    # Everyone in step at phase 0 stood with legs together and arms down on the first
    # frame, the pose nearest the model's cylinder: single-frame tests and benchmarks
    # all measured that frame (the ensemble's 50 % ellipses covered 0.60 there, 0.40-0.50
    # on later frames of the same recordings).
    phase = gait_rng.uniform(0.0, 2 * np.pi, trajectories.n_ids)
    return SimulatedScene(rig, room, trajectories, colors, noise, first_frame, rgb,
                          sensor_rng, articulated=isinstance(bodies, ArticulatedBodies),
                          gait_phase=phase)


_CAM_DIR = re.compile(r"^cam\d+$")


def prepare_output(out: Path, overwrite: bool) -> None:
    """Refuse to write into a non-empty folder unless ``overwrite``; then remove only
    what an earlier simulation wrote there (a folder that is not a recording is never
    touched), so no stale frame outlives the new recording.

    Parameters
    ----------
    out : pathlib.Path
        The recording folder a simulator is about to write.
    overwrite : bool
        Whether an earlier simulated recording there may be replaced.

    Raises
    ------
    UsageError
        ``out`` is a file, or a non-empty folder without ``overwrite``, or a folder
        that is not a recording.
    """
    if out.exists() and not out.is_dir():
        raise UsageError("exists and is not a folder", path=out)
    if not out.is_dir() or not any(out.iterdir()):
        return
    if not overwrite:
        raise UsageError("folder exists and is not empty (pass overwrite=True / "
                         "--overwrite to replace a recording)", path=out)
    if not (out / "rig.yaml").is_file():
        raise UsageError("refusing to overwrite a folder that is not a recording "
                         "(no rig.yaml)", path=out)
    for name in ("rig.yaml", "gt.csv", "gt_counts.csv"):
        (out / name).unlink(missing_ok=True)
    for sub in out.iterdir():
        if sub.is_dir() and _CAM_DIR.match(sub.name):
            for part in ("depth", "rgb"):
                if (sub / part).is_dir():
                    shutil.rmtree(sub / part)
            (sub / "background.png").unlink(missing_ok=True)
            for pcd in sub.glob("*.pcd"):
                pcd.unlink()
            if not any(sub.iterdir()):
                sub.rmdir()


def simulate(out_path: str | Path, config: SimulationConfig | None = None, rng=None,
             overwrite: bool = False,
             progress: Callable[[Iterable, int], Iterable] | None = None) -> Path:
    """Simulate a recording and write it to ``out_path`` (FORMAT.md layout): rig.yaml,
    ``camN/depth/*.png``, ``camN/rgb/*.png`` (unless ``config.rgb`` is off),
    ``camN/background.png`` (the empty room, noise-free) and gt.csv (people inside
    the area).  The same ``rng`` seed gives byte-identical files.

    ``progress(iterable, total)`` may wrap the frame loop (a progress bar).

    Parameters
    ----------
    out_path : str or pathlib.Path
        The recording folder to write.
    config : SimulationConfig, optional
        The simulation.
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
    config = config or SimulationConfig()
    out = Path(out_path)
    prepare_output(out, overwrite)
    scene = build_scene(config, rng)
    writer = RecordingWriter(out, scene.rig)
    for i, cam in enumerate(scene.rig.cameras):
        writer.write_background(cam.name, writer.to_raw(scene.background_measurement(i), i))
    frames: Iterable[int] = range(len(scene.trajectories))
    if progress is not None:
        frames = progress(frames, len(scene.trajectories))
    for t in frames:
        images = scene.render(t)
        for i, cam in enumerate(scene.rig.cameras):
            writer.write_depth(images.frame, cam.name, writer.to_raw(images.depth[i], i))
            if images.rgb is not None:
                writer.write_rgb(images.frame, cam.name, images.rgb[i])
    writer.write_ground_truth(scene.ground_truth())
    return out
