"""Walking people: goal-directed steering with social-force repulsion.

Each walker heads for a goal at its preferred speed and is pushed away from other
walkers and from furniture by exponential "social forces" (Helbing & Molnar, "Social
force model for pedestrian dynamics", Phys. Rev. E 51, 1995), integrated in a few
substeps per frame.  The soft forces make paths smooth; a hard projection after every
substep guarantees what tests rely on: bodies never overlap each other or furniture,
and nobody leaves the room (or, with a fixed count, the area).

Two regimes (:func:`simulate_trajectories`):

- fixed count: ``people`` walkers start inside the area and wander between random
  goals inside it for the whole sequence;
- ``enter_leave``: walkers appear just outside the area border, visit a few goals
  inside, and leave through the border again; arrivals are a Poisson process capped
  at ``people`` walkers at once, so the count varies between 0 and ``people``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bayestrack.errors import UsageError
from bayestrack.geometry import Area
from bayestrack.random import as_generator
from bayestrack.sim.people import BodyVariation
from bayestrack.sim.scene import Room

__all__ = ["MotionConfig", "Trajectories", "simulate_trajectories"]


@dataclass(frozen=True)
class MotionConfig:
    """Parameters of the walkers (SI units: metres, seconds).

    Preferred speeds are drawn from N(``speed``, ``speed_std``) (indoor walking is
    about 1 m/s), capped at ``max_speed_factor`` times the preferred speed.  The
    driving term relaxes the velocity to the desired one in ``relaxation_time``
    (0.5 s, Helbing & Molnar 1995).  Repulsion between people is
    ``person_strength * exp((r_i + r_j - d) / person_range)``, weighted by
    ``anisotropy`` for people behind (they matter less); furniture and walls push with
    ``obstacle_strength * exp((r_i - d) / obstacle_range)``.  These are softer than the
    paper's (A = 25 m/s^2, B = 0.08 m) because our walkers are few and the hard
    projection keeps ``gap`` metres between bodies anyway.  ``jitter`` is the standard
    deviation of a small random force that keeps paths from looking ruled.

    Goals are drawn uniformly over the area shrunk by ``goal_margin`` plus the body
    radius, at least ``goal_clearance`` plus the radius from furniture, at least
    ``goal_min_distance`` away and in straight sight (so nobody aims through a
    table); walkers slow down over the last ``slowdown_distance``, pause there with
    ``pause_probability`` for a time drawn from ``pause_duration``, and give a goal
    up after ``stuck_time`` without progress.  With people entering and leaving,
    each visits between ``visits[0]`` and ``visits[1]`` goals, arriving and leaving
    ``entry_distance`` outside the area border.

    Parameters
    ----------
    speed, speed_std, max_speed_factor, relaxation_time : float, optional
        Preferred speeds (m/s) and how fast they are reached (s).
    person_strength, person_range, anisotropy : float, optional
        Repulsion between people.
    obstacle_strength, obstacle_range : float, optional
        Repulsion of furniture and walls.
    gap, jitter : float, optional
        Smallest gap between bodies (m) and the random force's spread.
    goal_radius, goal_clearance, goal_margin, goal_min_distance : float, optional
        Where goals are drawn and when one is reached, metres.
    slowdown_distance, pause_probability : float, optional
        Arrival at a goal.
    pause_duration : tuple of float, optional
        Range of a pause, seconds.
    visits : tuple of int, optional
        With people entering and leaving: range of goals each visits.
    stay_time : float, optional
        With people entering and leaving: mean stay, seconds.
    arrival_rate : float, optional
        With people entering and leaving: arrivals per second (default: from ``stay_time``).
    entry_distance, stuck_time : float, optional
        Metres outside the border people enter at; seconds without progress before a
        goal is given up.
    substeps : int, optional
        Integration steps per frame.
    """

    speed: float = 1.0
    speed_std: float = 0.15
    max_speed_factor: float = 1.3
    relaxation_time: float = 0.5
    person_strength: float = 2.0
    person_range: float = 0.3
    anisotropy: float = 0.3
    obstacle_strength: float = 3.0
    obstacle_range: float = 0.2
    gap: float = 0.05
    jitter: float = 0.3
    goal_radius: float = 0.3
    goal_clearance: float = 0.25
    goal_margin: float = 0.15
    goal_min_distance: float = 1.5
    slowdown_distance: float = 0.3
    pause_probability: float = 0.3
    pause_duration: tuple[float, float] = (1.0, 4.0)
    visits: tuple[int, int] = (1, 4)
    stay_time: float = 12.0
    arrival_rate: float | None = None
    entry_distance: float = 0.5
    stuck_time: float = 3.0
    substeps: int = 4

    def rate(self, people: int) -> float:
        """Arrivals per second: ``arrival_rate`` or, by default, the rate that keeps on
        average half of ``people`` walkers in the area (Little's law with a stay of
        ``stay_time`` seconds)."""
        if self.arrival_rate is not None:
            return float(self.arrival_rate)
        return people / (2.0 * self.stay_time)


@dataclass
class Trajectories:
    """The people of a simulation, frame by frame.

    ``positions[t]`` (n_t, 2) ground positions and ``ids[t]`` (n_t,) person ids of
    frame index ``t`` (0-based, relative to the sequence start), ``velocities[t]`` the
    matching velocities (m/s).  ``shapes`` (n_ids, 3) holds each id's
    ``[body_radius, body_height, head_radius]``.  People outside the area (entering or
    leaving) are included; :meth:`ground_truth` keeps only those inside.

    Parameters
    ----------
    fps : float
        Frame rate.
    positions, ids, velocities : list of numpy.ndarray
        Per frame, as above.
    shapes : numpy.ndarray, shape (n_ids, 3)
        Each id's shape row.
    """

    fps: float
    positions: list[np.ndarray]
    ids: list[np.ndarray]
    velocities: list[np.ndarray]
    shapes: np.ndarray

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def n_ids(self) -> int:
        return len(self.shapes)

    def frame(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ids, positions, shapes)`` of the people present at frame index ``t``."""
        ids = self.ids[t]
        return ids, self.positions[t], self.shapes[ids]

    def track(self, pid: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame indices and (k, 2) positions of person ``pid``."""
        frames, pts = [], []
        for t, ids in enumerate(self.ids):
            hit = np.flatnonzero(ids == pid)
            if len(hit):
                frames.append(t)
                pts.append(self.positions[t][hit[0]])
        return np.array(frames, dtype=np.int64), np.array(pts).reshape(-1, 2)

    def ground_truth(self, area: Area, first_frame: int = 0) -> pd.DataFrame:
        """``frame, id, x, y, height`` rows of the people inside ``area`` (FORMAT.md
        gt.csv); ``height`` is the top of the head."""
        rows = []
        for t, (ids, pos) in enumerate(zip(self.ids, self.positions)):
            inside = area.contains(pos)
            for pid, xy in zip(ids[inside], pos[inside]):
                r, hb, rh = self.shapes[pid]
                rows.append((first_frame + t, int(pid), float(xy[0]), float(xy[1]), hb + 2 * rh))
        df = pd.DataFrame(rows, columns=["frame", "id", "x", "y", "height"])
        return df.astype({"frame": np.int64, "id": np.int64})

    def counts(self, area: Area) -> np.ndarray:
        """Number of people inside ``area`` per frame index."""
        return np.array([int(area.contains(p).sum()) for p in self.positions], dtype=np.int64)


@dataclass
class _Crowd:
    """Walker state as parallel arrays (a handful of walkers: plain numpy suffices)."""

    pid: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    vel: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    goal: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pause: np.ndarray = field(default_factory=lambda: np.zeros(0))
    visits: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    leaving: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    paused: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    best: np.ndarray = field(default_factory=lambda: np.zeros(0))
    since: np.ndarray = field(default_factory=lambda: np.zeros(0))

    _FIELDS = ("pid", "pos", "vel", "goal", "radius", "v0", "pause", "visits", "leaving",
               "paused", "best", "since")

    def __len__(self) -> int:
        return len(self.pid)

    def add(self, **values) -> None:
        for name in self._FIELDS:
            cur = getattr(self, name)
            new = np.asarray(values[name], dtype=cur.dtype).reshape((1,) + cur.shape[1:])
            setattr(self, name, np.concatenate([cur, new]))

    def keep(self, mask: np.ndarray) -> None:
        for name in self._FIELDS:
            setattr(self, name, getattr(self, name)[mask])


class _Walk:
    """One run of the walker model; see :func:`simulate_trajectories`."""

    def __init__(self, room: Room, cfg: MotionConfig, rng: np.random.Generator,
                 enter_leave: bool):
        self.room = room
        self.cfg = cfg
        self.rng = rng
        self.enter_leave = enter_leave
        self.area = room.area
        # Where walkers may stand: the area itself with a fixed count, the room inside
        # its walls when people come and go.
        self.limits = room.bounds if enter_leave else room.area
        a, e = room.area, cfg.entry_distance
        if enter_leave and e + 0.3 + cfg.gap > room.wall_margin:
            raise UsageError(f"MotionConfig.entry_distance {e} leaves no room to walk "
                             f"between the area and the walls ({room.wall_margin} m)")
        self.entry = Area(a.xmin - e, a.xmax + e, a.ymin - e, a.ymax + e)
        self.crowd = _Crowd()

    # -- goals and spawn points --------------------------------------------
    def _free_point(self, radius: float, inside: Area, margin: float, tries: int = 200):
        """A point of ``inside`` shrunk by ``margin`` clear of furniture by
        ``goal_clearance``, or ``None``."""
        shrunk = Area(inside.xmin + margin, inside.xmax - margin, inside.ymin + margin,
                      inside.ymax - margin)
        pts = shrunk.sample(self.rng, tries)
        ok = self.room.obstacle_distance(pts) >= radius + self.cfg.goal_clearance
        return pts[ok]

    def _pick_goal(self, start: np.ndarray, radius: float) -> np.ndarray:
        """A goal inside the area reachable from ``start`` in a straight line."""
        cands = self._free_point(radius, self.area, radius + self.cfg.goal_margin)
        for g in cands:
            if (np.linalg.norm(g - start) > self.cfg.goal_min_distance
                    and self.room.segment_clear(start, g, radius)):
                return g
        return cands[0] if len(cands) else np.array(start, dtype=float)

    def _border_point(self, n: int) -> np.ndarray:
        """``n`` points uniformly on the rectangle ``entry_distance`` outside the area."""
        e = self.entry
        w, h = e.xmax - e.xmin, e.ymax - e.ymin
        s = self.rng.uniform(0, 2 * (w + h), size=n)
        pts = np.empty((n, 2))
        for i, si in enumerate(s):
            if si < w:
                pts[i] = (e.xmin + si, e.ymin)
            elif si < w + h:
                pts[i] = (e.xmax, e.ymin + si - w)
            elif si < 2 * w + h:
                pts[i] = (e.xmax - (si - w - h), e.ymax)
            else:
                pts[i] = (e.xmin, e.ymax - (si - 2 * w - h))
        return pts

    def _pick_exit(self, start: np.ndarray, radius: float) -> np.ndarray:
        """The nearest of a few random border points reachable in a straight line."""
        cands = self._border_point(8)
        order = np.argsort(np.linalg.norm(cands - start, axis=1))
        for g in cands[order]:
            if self.room.segment_clear(start, g, radius):
                return g
        return cands[order[0]]

    def _clear_of_people(self, p: np.ndarray, radius: float, extra: float) -> bool:
        c = self.crowd
        if not len(c):
            return True
        d = np.linalg.norm(c.pos - p, axis=1)
        return bool(np.all(d >= c.radius + radius + self.cfg.gap + extra))

    def _add(self, pid: int, pos: np.ndarray, shape: np.ndarray) -> None:
        cfg, rng = self.cfg, self.rng
        r = float(shape[0])
        v0 = float(np.clip(rng.normal(cfg.speed, cfg.speed_std), 0.4 * cfg.speed,
                           1.6 * cfg.speed))
        visits = int(rng.integers(cfg.visits[0], cfg.visits[1] + 1)) if self.enter_leave else -1
        goal = self._pick_goal(pos, r)
        # Already walking, at the preferred speed towards the goal: started from rest,
        # everyone stood still facing +x on the first frame and walked slowly on the
        # next few, the poses nearest the model's cylinders, and every single-frame
        # test and benchmark measured that frame.
        ahead = goal - pos
        dist = float(np.hypot(*ahead))
        vel = ahead * (v0 / dist) if dist > 1e-9 else np.zeros(2)
        self.crowd.add(pid=pid, pos=pos, vel=vel, goal=goal, radius=r, v0=v0,
                       pause=0.0, visits=visits, leaving=False, paused=False,
                       best=np.linalg.norm(goal - pos), since=0.0)

    def place_initial(self, pid: int, shape: np.ndarray) -> bool:
        r = float(shape[0])
        for _ in range(50):
            cands = self._free_point(r, self.area, r + 0.1, tries=50)
            for p in cands:
                if self._clear_of_people(p, r, 0.1):
                    self._add(pid, p, shape)
                    return True
        return False

    def spawn(self, pid: int, shape: np.ndarray) -> bool:
        """Bring a walker in at a border point; ``False`` when no free point is found
        this frame (the arrival waits)."""
        r = float(shape[0])
        for p in self._border_point(10):
            if self.room.obstacle_distance(p) >= r + 0.3 and self._clear_of_people(p, r, 0.3):
                self._add(pid, p, shape)
                return True
        return False

    # -- dynamics ----------------------------------------------------------
    def _limit_push(self, pos, radius, limits: Area) -> np.ndarray:
        m = radius[:, None] + self.cfg.gap
        lo = np.array([limits.xmin, limits.ymin]) + m
        hi = np.array([limits.xmax, limits.ymax]) - m
        return np.clip(pos, lo, hi)

    def _forces(self, c: _Crowd) -> np.ndarray:
        cfg = self.cfg
        n = len(c)
        to_goal = c.goal - c.pos
        dist = np.linalg.norm(to_goal, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            e = np.where(dist[:, None] > 1e-9, to_goal / dist[:, None], 0.0)
        # Slow down over the last stretch instead of overshooting the goal.
        speed = c.v0 * np.minimum(1.0, dist / cfg.slowdown_distance)
        speed[c.pause > 0] = 0.0
        desired = e * speed[:, None]
        f = (desired - c.vel) / cfg.relaxation_time
        if n > 1:
            diff = c.pos[:, None, :] - c.pos[None, :, :]
            d = np.linalg.norm(diff, axis=2)
            np.fill_diagonal(d, np.inf)
            nij = diff / np.where(np.isfinite(d), d, 1.0)[..., None]
            mag = cfg.person_strength * np.exp(
                (c.radius[:, None] + c.radius[None, :] - d) / cfg.person_range)
            # Anisotropy: people ahead (along one's heading) matter more than behind.
            heading = np.where(np.linalg.norm(c.vel, axis=1, keepdims=True) > 0.05,
                               c.vel / np.maximum(np.linalg.norm(c.vel, axis=1, keepdims=True),
                                                  1e-9), e)
            cos_phi = -np.einsum("ijk,ik->ij", nij, heading)
            w = cfg.anisotropy + (1 - cfg.anisotropy) * (1 + cos_phi) / 2
            f += np.einsum("ij,ijk->ik", mag * w, nij)
        for box in self.room.obstacles:
            lo, hi = np.array(box.lo[:2]), np.array(box.hi[:2])
            near = np.clip(c.pos, lo, hi)
            diff = c.pos - near
            d = np.linalg.norm(diff, axis=1)
            nrm = diff / np.maximum(d, 1e-9)[:, None]
            push = cfg.obstacle_strength * np.exp((c.radius - d) / cfg.obstacle_range)
            f += push[:, None] * nrm
        lim = self.limits
        for axis, lo, hi in ((0, lim.xmin, lim.xmax), (1, lim.ymin, lim.ymax)):
            f[:, axis] += cfg.obstacle_strength * (
                np.exp((c.radius - (c.pos[:, axis] - lo)) / cfg.obstacle_range)
                - np.exp((c.radius - (hi - c.pos[:, axis])) / cfg.obstacle_range))
        f += self.rng.normal(0.0, cfg.jitter, size=(n, 2))
        return f

    def _project(self, pos: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Move bodies apart until none overlaps another (plus ``gap``), furniture or
        the limits; a few Gauss-Seidel sweeps suffice for a handful of walkers."""
        gap = self.cfg.gap
        pos = pos.copy()
        n = len(pos)
        for _ in range(20):
            moved = False
            for i in range(n):
                for j in range(i + 1, n):
                    diff = pos[i] - pos[j]
                    d = float(np.hypot(diff[0], diff[1]))
                    need = radius[i] + radius[j] + gap
                    if d < need:
                        nrm = diff / d if d > 1e-9 else np.array([1.0, 0.0])
                        step = (need - d) / 2 + 1e-6
                        pos[i] += step * nrm
                        pos[j] -= step * nrm
                        moved = True
            for box in self.room.obstacles:
                push = box.footprint_push(pos, radius + gap)
                if np.any(push != 0):
                    pos += push
                    moved = True
            clipped = self._limit_push(pos, radius, self.limits)
            if np.any(clipped != pos):
                pos = clipped
                moved = True
            if not moved:
                break
        return pos

    def _update_goals(self, dt: float) -> None:
        cfg, c, rng = self.cfg, self.crowd, self.rng
        c.pause = np.maximum(c.pause - dt, 0.0)
        keep = np.ones(len(c), dtype=bool)
        for i in range(len(c)):
            if c.pause[i] > 0:
                continue
            dist = float(np.linalg.norm(c.goal[i] - c.pos[i]))
            arrived = dist < cfg.goal_radius
            if c.leaving[i] and arrived:
                keep[i] = False
                continue
            if arrived and not c.leaving[i]:
                if not c.paused[i] and rng.random() < cfg.pause_probability:
                    c.pause[i] = rng.uniform(*cfg.pause_duration)
                    c.paused[i] = True
                    continue
                if self.enter_leave:
                    c.visits[i] -= 1
                self._new_goal(i)
                continue
            # Progress means getting 0.3 m closer than ever before; a walker that
            # makes none for ``stuck_time`` (blocked by others or by furniture)
            # picks another goal.
            if dist < c.best[i] - 0.3:
                c.best[i], c.since[i] = dist, 0.0
            else:
                c.since[i] += dt
            if c.since[i] > cfg.stuck_time:
                self._new_goal(i)
        if not keep.all():
            c.keep(keep)

    def _new_goal(self, i: int) -> None:
        c = self.crowd
        if self.enter_leave and (c.leaving[i] or c.visits[i] <= 0):
            c.leaving[i] = True
            c.goal[i] = self._pick_exit(c.pos[i], c.radius[i])
        else:
            c.goal[i] = self._pick_goal(c.pos[i], c.radius[i])
        c.best[i], c.since[i], c.paused[i] = np.linalg.norm(c.goal[i] - c.pos[i]), 0.0, False

    def step(self, dt_frame: float) -> None:
        cfg, c = self.cfg, self.crowd
        if not len(c):
            return
        dt = dt_frame / cfg.substeps
        for _ in range(cfg.substeps):
            f = self._forces(c)
            vel = c.vel + f * dt
            speed = np.linalg.norm(vel, axis=1)
            cap = cfg.max_speed_factor * c.v0
            vel *= np.minimum(1.0, cap / np.maximum(speed, 1e-12))[:, None]
            new = self._project(c.pos + vel * dt, c.radius)
            c.vel = (new - c.pos) / dt
            c.pos = new
        self._update_goals(dt_frame)


def simulate_trajectories(room: Room, frames: int, people: int, fps: float = 10.0, rng=None,
                          config: MotionConfig | None = None,
                          bodies: BodyVariation | None = None,
                          enter_leave: bool = False) -> Trajectories:
    """Walk people through ``room`` for ``frames`` frames at ``fps``.

    With ``enter_leave=False`` exactly ``people`` walkers stay inside the area the
    whole time; with ``enter_leave=True`` up to ``people`` at once come in and go out
    through the area border (a random number between 0 and ``people`` is already
    inside at the first frame).  Body shapes come from ``bodies``
    (:class:`BodyVariation`; pass ``BodyVariation(mismatch=True)`` for shapes far from
    the default model), one row per id in :attr:`Trajectories.shapes`.

    Parameters
    ----------
    room : bayestrack.sim.scene.Room
        The room and its furniture.
    frames : int
        Number of frames, at least 1.
    people : int
        Number of people (the most at once with ``enter_leave``).
    fps : float, optional
        Frame rate.
    rng : numpy.random.Generator or int or None, optional
        The walkers' randomness.
    config : MotionConfig, optional
        Walker parameters.
    bodies : BodyVariation or ArticulatedBodies, optional
        How body shapes are drawn.
    enter_leave : bool, optional
        Let people come and go.

    Returns
    -------
    Trajectories
        The people, frame by frame.

    Raises
    ------
    bayestrack.errors.UsageError
        If ``frames``, ``people`` or ``fps`` is out of range.
    """
    if frames < 1:
        raise UsageError(f"need at least one frame, got {frames}", field="--frames")
    if people < 0:
        raise UsageError(f"the number of people must not be negative, got {people}",
                         field="--people")
    if fps <= 0:
        raise UsageError(f"fps must be positive, got {fps}", field="--fps")
    rng = as_generator(rng)
    cfg = config or MotionConfig()
    bodies = bodies or BodyVariation()
    walk = _Walk(room, cfg, rng, enter_leave)
    shapes: list[np.ndarray] = []

    def new_shape() -> np.ndarray:
        shapes.append(bodies.sample(rng, 1)[0])
        return shapes[-1]

    initial = int(rng.integers(0, people + 1)) if enter_leave else people
    for _ in range(initial):
        pid = len(shapes)
        if not walk.place_initial(pid, new_shape()):
            raise UsageError(f"cannot place {people} people in the area without overlap",
                             field="--people")
    rate = cfg.rate(people) / fps
    waiting = 0
    positions, ids, velocities = [], [], []
    for _t in range(frames):
        c = walk.crowd
        positions.append(c.pos.copy())
        ids.append(c.pid.copy())
        velocities.append(c.vel.copy())
        if enter_leave:
            waiting += int(rng.poisson(rate))
            # Arrivals beyond the cap are turned away rather than queued: the cap is
            # the most people the scene ever holds.
            waiting = min(waiting, max(people - len(c), 0))
            while waiting > 0:
                shape = bodies.sample(rng, 1)[0]
                if not walk.spawn(len(shapes), shape):
                    break
                shapes.append(shape)
                waiting -= 1
        walk.step(1.0 / fps)
    shape_arr = np.array(shapes, dtype=np.float64).reshape(-1, 3)
    return Trajectories(float(fps), positions, ids, velocities, shape_arr)
