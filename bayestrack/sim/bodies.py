"""Articulated simulated people: ellipsoid head and torso, capsule legs and arms.

The inference models a person as a cylinder under a sphere; a simulator that draws
people from that same family can only ever confirm the model.  These bodies are built
from other shapes (issue 13): an ellipsoid head and torso and four capsule limbs, with
proportions after the usual anthropometric fractions of stature (hip at 0.53 H,
shoulder at 0.82 H, arm 0.40 H), facing their walking direction and swinging legs
and arms in a walking gait.

Each person keeps the enclosing-cylinder row ``[radius, body_height, head_radius]``
of :class:`~bayestrack.sim.people.BodyVariation` so that walkers, ground truth and
colours work unchanged; the articulated shape is rebuilt from that row:
``H = body_height + 2 head_radius`` is the stature and ``radius / (0.23 H / 1.75)``
the build (1 = average shoulders).

Rendering ray-casts every primitive over its own pixel box in a numba kernel and
keeps the nearest hit per pixel (a z-buffer), with its person, part and normal.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from bayestrack.errors import UsageError
from bayestrack.geometry import Camera
from bayestrack.random import as_generator
from bayestrack.render.kernels import shape_height

__all__ = ["ArticulatedBodies", "HEAD", "TORSO", "LEG", "ARM", "body_primitives",
           "render_bodies", "BodyImages", "gait_states", "REFERENCE_HEIGHT",
           "RADIUS_PER_HEIGHT", "HEAD_PER_HEIGHT"]

#: Part codes of :func:`render_bodies` (-1 where no body is seen).
HEAD, TORSO, LEG, ARM = 0, 1, 2, 3

#: Stature of the reference adult the proportions below are given for, metres.
REFERENCE_HEIGHT = 1.75
#: Enclosing-cylinder radius per metre of stature (shoulders plus arms, build 1).
RADIUS_PER_HEIGHT = 0.23 / REFERENCE_HEIGHT
#: Vertical head semi-axis per metre of stature.
HEAD_PER_HEIGHT = 0.115 / REFERENCE_HEIGHT

_KIND_CAPSULE, _KIND_ELLIPSOID = 0, 1


@dataclass(frozen=True)
class ArticulatedBodies:
    """How each simulated person's stature and build are drawn.

    Statures come by default from a mixture: adults N(``adult_mean``, ``adult_std``)
    with probability ``1 - child_fraction``, children uniform over ``child_range``,
    truncated to ``truncate`` (redrawn outside).  ``heights=(lo, hi)`` replaces the
    mixture by a uniform range.  Builds (shoulder width relative to average) are
    N(1, ``build_std``) clipped to 0.8-1.25.

    :meth:`sample` returns enclosing-cylinder rows like
    :meth:`BodyVariation.sample <bayestrack.sim.people.BodyVariation.sample>`, so the
    walkers keep their bodies apart by them.

    Parameters
    ----------
    adult_mean, adult_std : float, optional
        Adults' stature distribution, metres.
    child_fraction : float, optional
        Probability that a person is a child.
    child_range : tuple of float, optional
        Children's stature range, metres.
    truncate : tuple of float, optional
        Statures outside this range are redrawn.
    heights : tuple of float, optional
        A uniform stature range replacing the mixture.
    build_std : float, optional
        Standard deviation of the relative shoulder width.
    """

    adult_mean: float = 1.70
    adult_std: float = 0.09
    child_fraction: float = 0.15
    child_range: tuple[float, float] = (1.0, 1.5)
    truncate: tuple[float, float] = (0.9, 2.1)
    heights: tuple[float, float] | None = None
    build_std: float = 0.08

    def __post_init__(self):
        if self.heights is not None:
            lo, hi = (float(v) for v in self.heights)
            if not 0.5 <= lo <= hi <= 2.5:
                raise UsageError(f"heights need 0.5 <= LO <= HI <= 2.5 metres, got "
                                 f"{lo:g},{hi:g}", field="--heights")
            object.__setattr__(self, "heights", (lo, hi))
        if not 0 <= self.child_fraction <= 1:
            raise UsageError("child_fraction must be in [0, 1]", field="child_fraction")

    def sample_heights(self, rng, n: int) -> np.ndarray:
        """(n,) statures (top of head above the floor), metres."""
        rng = as_generator(rng)
        if self.heights is not None:
            return rng.uniform(self.heights[0], self.heights[1], size=n)
        out = np.empty(n)
        lo, hi = self.truncate
        for i in range(n):
            while True:
                if rng.random() < self.child_fraction:
                    h = rng.uniform(*self.child_range)
                else:
                    h = rng.normal(self.adult_mean, self.adult_std)
                if lo <= h <= hi:
                    break
            out[i] = h
        return out

    def sample(self, rng, n: int) -> np.ndarray:
        """(n, 3) enclosing-cylinder rows ``[radius, body_height, head_radius]``."""
        rng = as_generator(rng)
        h = self.sample_heights(rng, n)
        build = np.clip(rng.normal(1.0, self.build_std, size=n), 0.8, 1.25)
        head = HEAD_PER_HEIGHT * h
        return np.column_stack([RADIUS_PER_HEIGHT * h * build, h - 2 * head, head])


def gait_states(positions: list[np.ndarray], ids: list[np.ndarray],
                velocities: list[np.ndarray], shapes: np.ndarray,
                fps: float, start_phase: np.ndarray | None = None) -> list[np.ndarray]:
    """Per frame an (n_t, 3) array ``[heading, phase, speed]`` of the people present.

    The heading follows the walking direction (kept while standing), the gait phase
    advances by 2 pi per stride of ``0.8 H`` metres walked (two steps), so legs swing
    in step with the distance covered, not with time.

    Parameters
    ----------
    positions, ids, velocities : list of numpy.ndarray
        Per frame, as in :class:`~bayestrack.sim.motion.Trajectories`.
    shapes : numpy.ndarray, shape (n_ids, 3)
        Each id's enclosing-cylinder row.
    fps : float
        Frame rate.
    start_phase : numpy.ndarray, shape (n_ids,), optional
        Each id's phase when first seen (default 0: legs together, arms down).

    Returns
    -------
    list of numpy.ndarray, shape (n_t, 3)
        The gait rows per frame.
    """
    heading: dict[int, float] = {}
    phase: dict[int, float] = {}
    last: dict[int, np.ndarray] = {}
    out = []
    for pos, pid, vel in zip(positions, ids, velocities):
        rows = np.zeros((len(pid), 3))
        for k, (p, v) in enumerate(zip(pos, vel)):
            i = int(pid[k])
            stature = shape_height.py_func(shapes[i, 1], shapes[i, 2])
            speed = float(np.hypot(v[0], v[1]))
            if speed > 0.15 or i not in heading:
                heading[i] = float(np.arctan2(v[1], v[0])) if speed > 1e-6 else 0.0
            walked = float(np.hypot(*(p - last[i]))) if i in last else 0.0
            first = 0.0 if start_phase is None else float(start_phase[i])
            phase[i] = phase.get(i, first) + 2 * np.pi * walked / (0.8 * stature)
            last[i] = p.copy()
            rows[k] = (heading[i], phase[i], speed)
        out.append(rows)
    return out


def body_primitives(positions: np.ndarray, shapes: np.ndarray, gait: np.ndarray):
    """The primitives of the people at ``positions`` (n, 2) with enclosing-cylinder
    rows ``shapes`` (n, 3) and gait ``[heading, phase, speed]`` rows (n, 3).

    Returns ``(kind, params, owner, part, lo, hi)``: kind (m,) capsule or ellipsoid,
    params (m, 12) (capsule: end a, end b, radius; ellipsoid: centre, then the 3x3
    matrix taking a world offset to unit-sphere coordinates), owner (m,) person row,
    part (m,) code, and the world bounding box corners lo, hi (m, 3).

    Parameters
    ----------
    positions : numpy.ndarray, shape (n, 2)
        Ground positions, metres.
    shapes : numpy.ndarray, shape (n, 3)
        Enclosing-cylinder rows ``[body_radius, body_height, head_radius]``.
    gait : numpy.ndarray, shape (n, 3)
        ``[heading, phase, speed]`` rows (:func:`gait_states`).

    Returns
    -------
    kind, params, owner, part, lo, hi : numpy.ndarray
        The primitives, as described above.
    """
    kinds, params, owners, parts, los, his = [], [], [], [], [], []
    for k, ((x, y), (r, hb, rh), (psi, ph, speed)) in enumerate(zip(positions, shapes, gait)):
        H = shape_height.py_func(hb, rh)
        s = H / REFERENCE_HEIGHT
        build = r / (RADIUS_PER_HEIGHT * H)
        fwd = np.array([np.cos(psi), np.sin(psi), 0.0])
        lat = np.array([-np.sin(psi), np.cos(psi), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        base = np.array([x, y, 0.0])
        swing = 0.4 * min(speed / 1.0, 1.0) * np.sin(ph)

        def ellipsoid(centre, semi, part):
            axes = np.stack([fwd, lat, up])  # rows: local axes in world coordinates
            M = axes / np.asarray(semi)[:, None]
            ext = np.sqrt(((axes * np.asarray(semi)[:, None]) ** 2).sum(axis=0))
            kinds.append(_KIND_ELLIPSOID)
            params.append(np.concatenate([centre, M.ravel()]))
            owners.append(k)
            parts.append(part)
            los.append(centre - ext)
            his.append(centre + ext)

        def capsule(a, b, rad, part):
            kinds.append(_KIND_CAPSULE)
            params.append(np.concatenate([a, b, [rad], np.zeros(5)]))
            owners.append(k)
            parts.append(part)
            los.append(np.minimum(a, b) - rad)
            his.append(np.maximum(a, b) + rad)

        ellipsoid(base + up * (H - rh), (0.10 * s, 0.08 * s, rh), HEAD)
        hip, shoulder = 0.53 * H, 0.82 * H
        ellipsoid(base + up * ((hip + shoulder) / 2 + 0.02 * s),
                  (0.12 * s * build, 0.18 * s * build, (shoulder - hip) / 2 + 0.06 * s), TORSO)
        leg_r = 0.065 * s
        leg_len = hip - leg_r
        for side in (-1.0, 1.0):
            a = base + lat * side * 0.09 * s * build + up * hip
            ang = side * swing
            b = a + leg_len * (np.sin(ang) * fwd - np.cos(ang) * up)
            capsule(a, b, leg_r, LEG)
        arm_r = 0.045 * s
        arm_len = 0.40 * H - 2 * arm_r
        for side in (-1.0, 1.0):
            a = base + lat * side * (0.18 * s * build) + up * (shoulder - arm_r)
            ang = -side * 0.8 * swing
            b = a + arm_len * (np.sin(ang) * fwd + 0.08 * side * lat - np.cos(ang) * up)
            capsule(a, b, arm_r, ARM)
    if not kinds:
        z = np.zeros((0, 3))
        return (np.zeros(0, np.int64), np.zeros((0, 12)), np.zeros(0, np.int64),
                np.zeros(0, np.int64), z, z)
    return (np.array(kinds, np.int64), np.array(params), np.array(owners, np.int64),
            np.array(parts, np.int64), np.array(los), np.array(his))


@njit(cache=True)
def _intersect(kind, p, o, d):
    """Nearest ray parameter t > 0 of ``o + t d`` on primitive ``p`` (inf: no hit)."""
    if kind == _KIND_ELLIPSOID:
        ox, oy, oz = o[0] - p[0], o[1] - p[1], o[2] - p[2]
        u0 = p[3] * ox + p[4] * oy + p[5] * oz
        u1 = p[6] * ox + p[7] * oy + p[8] * oz
        u2 = p[9] * ox + p[10] * oy + p[11] * oz
        e0 = p[3] * d[0] + p[4] * d[1] + p[5] * d[2]
        e1 = p[6] * d[0] + p[7] * d[1] + p[8] * d[2]
        e2 = p[9] * d[0] + p[10] * d[1] + p[11] * d[2]
        A = e0 * e0 + e1 * e1 + e2 * e2
        B = u0 * e0 + u1 * e1 + u2 * e2
        C = u0 * u0 + u1 * u1 + u2 * u2 - 1.0
        h = B * B - A * C
        if h < 0.0:
            return np.inf
        t = (-B - np.sqrt(h)) / A
        return t if t > 0.0 else np.inf
    # Capsule (segment a-b, radius r): the infinite cylinder, clipped to the segment,
    # else the sphere at the nearer end (Quilez's formulation, unnormalised ray).
    bax, bay, baz = p[3] - p[0], p[4] - p[1], p[5] - p[2]
    oax, oay, oaz = o[0] - p[0], o[1] - p[1], o[2] - p[2]
    r = p[6]
    baba = bax * bax + bay * bay + baz * baz
    bard = bax * d[0] + bay * d[1] + baz * d[2]
    baoa = bax * oax + bay * oay + baz * oaz
    rdoa = d[0] * oax + d[1] * oay + d[2] * oaz
    oaoa = oax * oax + oay * oay + oaz * oaz
    rdrd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    a = baba * rdrd - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    h = b * b - a * c
    if h < 0.0:
        return np.inf
    if a > 1e-12:
        t = (-b - np.sqrt(h)) / a
        y = baoa + t * bard
        if 0.0 < y < baba:
            return t if t > 0.0 else np.inf
    else:
        y = baoa
    if y <= 0.0:
        cx, cy, cz = oax, oay, oaz
    else:
        cx, cy, cz = o[0] - p[3], o[1] - p[4], o[2] - p[5]
    bb = d[0] * cx + d[1] * cy + d[2] * cz
    cc = cx * cx + cy * cy + cz * cz - r * r
    hh = bb * bb - rdrd * cc
    if hh < 0.0:
        return np.inf
    t = (-bb - np.sqrt(hh)) / rdrd
    return t if t > 0.0 else np.inf


@njit(cache=True)
def _normal(kind, p, q):
    """Unit outward normal of primitive ``p`` at its surface point ``q``."""
    n = np.empty(3)
    if kind == _KIND_ELLIPSOID:
        u = np.empty(3)
        for i in range(3):
            u[i] = (p[3 + 3 * i] * (q[0] - p[0]) + p[4 + 3 * i] * (q[1] - p[1])
                    + p[5 + 3 * i] * (q[2] - p[2]))
        # gradient of |M (q - c)|^2 is M^T M (q - c)
        for j in range(3):
            n[j] = p[3 + j] * u[0] + p[6 + j] * u[1] + p[9 + j] * u[2]
    else:
        bax, bay, baz = p[3] - p[0], p[4] - p[1], p[5] - p[2]
        baba = bax * bax + bay * bay + baz * baz
        s = ((q[0] - p[0]) * bax + (q[1] - p[1]) * bay + (q[2] - p[2]) * baz) / baba
        s = min(max(s, 0.0), 1.0)
        n[0] = q[0] - (p[0] + s * bax)
        n[1] = q[1] - (p[1] + s * bay)
        n[2] = q[2] - (p[2] + s * baz)
    norm = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    if norm > 0:
        n /= norm
    return n


@njit(cache=True)
def _raycast_primitives(center, rays, kind, params, owner, part, boxes, depth, ids, parts,
                        normals):
    """Z-buffer the primitives into ``depth`` (H, W; inf = none), keeping the owner,
    part and world normal of the nearest hit; primitive ``k`` is only tried on its
    inclusive pixel box ``boxes[k] = (u0, u1, v0, v1)``."""
    hit_at = np.full(depth.shape, -1, np.int64)
    for k in range(len(kind)):
        u0, u1, v0, v1 = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]
        for v in range(v0, v1 + 1):
            for u in range(u0, u1 + 1):
                t = _intersect(kind[k], params[k], center, rays[v, u])
                if t < depth[v, u]:
                    depth[v, u] = t
                    hit_at[v, u] = k
    q = np.empty(3)
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            k = hit_at[v, u]
            if k < 0:
                continue
            ids[v, u] = owner[k]
            parts[v, u] = part[k]
            for i in range(3):
                q[i] = center[i] + depth[v, u] * rays[v, u, i]
            normals[v, u] = _normal(kind[k], params[k], q)


@dataclass
class BodyImages:
    """One camera's rendering of articulated bodies: z-depth (``inf`` where no body),
    the person row (-1 none), the part code (-1 none) and the world normal per pixel.

    Parameters
    ----------
    depth : numpy.ndarray, shape (H, W)
        z-depth, ``inf`` where no body.
    index : numpy.ndarray, shape (H, W)
        Person row, -1 for none.
    part : numpy.ndarray, shape (H, W)
        Body part code, -1 for none.
    normal : numpy.ndarray, shape (H, W, 3)
        Unit world normal.
    """

    depth: np.ndarray
    index: np.ndarray
    part: np.ndarray
    normal: np.ndarray


def _pixel_boxes(camera: Camera, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Inclusive pixel boxes (m, 4) of world boxes; empty (u0 > u1) when off-image."""
    m = len(lo)
    corners = np.empty((m, 8, 3))
    for i in range(8):
        corners[:, i] = np.where([(i >> a) & 1 for a in range(3)], hi, lo)
    uv, z = camera.project(corners.reshape(-1, 3))
    uv, z = uv.reshape(m, 8, 2), z.reshape(m, 8)
    out = np.zeros((m, 4), np.int64)
    out[:, 0], out[:, 2] = 1, 1  # empty by default
    ok = np.all(z > 1e-3, axis=1)
    if ok.any():
        umin = np.floor(uv[ok, :, 0].min(axis=1)) - 1
        umax = np.ceil(uv[ok, :, 0].max(axis=1)) + 1
        vmin = np.floor(uv[ok, :, 1].min(axis=1)) - 1
        vmax = np.ceil(uv[ok, :, 1].max(axis=1)) + 1
        box = np.column_stack([np.clip(umin, 0, camera.width - 1),
                               np.clip(umax, -1, camera.width - 1),
                               np.clip(vmin, 0, camera.height - 1),
                               np.clip(vmax, -1, camera.height - 1)]).astype(np.int64)
        off = (umax < 0) | (umin > camera.width - 1) | (vmax < 0) | (vmin > camera.height - 1)
        box[off] = (1, 0, 1, 0)
        out[ok] = box
    return out


def render_bodies(camera: Camera, positions: np.ndarray, shapes: np.ndarray,
                  gait: np.ndarray) -> BodyImages:
    """Ray-cast the articulated people into ``camera``.

    Parameters
    ----------
    camera : Camera
        An undistorted camera (its :attr:`~Camera.rays` give z-depth directly).
    positions, shapes, gait : np.ndarray
        (n, 2) ground positions, (n, 3) enclosing-cylinder rows and (n, 3)
        ``[heading, phase, speed]`` rows (:func:`gait_states`).

    Returns
    -------
    BodyImages
    """
    kind, params, owner, part, lo, hi = body_primitives(np.asarray(positions, float),
                                                        np.asarray(shapes, float),
                                                        np.asarray(gait, float))
    depth = np.full(camera.shape, np.inf)
    ids = np.full(camera.shape, -1, np.int32)
    parts = np.full(camera.shape, -1, np.int8)
    normals = np.zeros(camera.shape + (3,))
    if len(kind):
        boxes = _pixel_boxes(camera, lo, hi)
        _raycast_primitives(np.ascontiguousarray(camera.center, dtype=np.float64),
                            np.ascontiguousarray(camera.rays, dtype=np.float64), kind,
                            np.ascontiguousarray(params), owner, part, boxes, depth, ids,
                            parts, normals)
    return BodyImages(depth, ids, parts, normals)
