"""What a scene model needs of a moving rig: each frame's pose and empty scene.

The empty scene of a static rig is one image per camera (``background.png``, or a
quantile over the recording's frames).  A camera on a moving base sees a different
scene in every frame, and a quantile over frames mixes them.  What the likelihood
needs is the depth each pixel would read with nobody in view; per frame it is made
of two parts:

- the **ground plane**, rendered along each pixel's ray: for a base that moves on
  the floor (``x, y, yaw``) it is the mounting's own ground depth, exact whatever
  the odometry's drift (drift moves the base on the plane, not the plane);
- the frame's **static structure** (walls, furniture, anything higher than a person,
  the floor where the real one departs from z = 0), found in that single frame by
  :func:`~bayestrack.background.static_background`: the point-cloud detector's
  clusters that no person can be.  A room model would do as well where one is
  known; a robot rarely has one at depth-image accuracy, and this needs none.

Where neither says anything the empty scene is the ground plane (FORMAT.md's rule
for pixels without a background), so a person is foreground wherever they stand.

It also holds the one rule of who a moving rig's cameras *see* (FORMAT.md: its
``gt.csv`` lists them and results report them): at least :data:`MIN_VISIBLE_AREA`
of a person's surface in view, measured by :func:`surface_by_id` on the true bodies
(the simulator's annotation) or on the model's bodies at the estimated people
(:func:`visible_area`, what the engines report), with the top of the head inside the
image (on the model's bodies: :func:`crown_cut`).
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from bayestrack.errors import FrameError

__all__ = ["RigMotion", "MIN_VISIBLE_AREA", "pixel_surface", "surface_by_id", "visible_area",
           "crown_cut", "render_bodies"]

#: Square metres of a person's surface that must be in view for the person to be seen:
#: about half of an adult's silhouette (0.55-0.6 m^2), the usual "at least half
#: visible" rule of people-tracking annotations.  The model's bodies give the same
#: areas as the simulator's articulated ones (median ratio 1.01 over 503 people of a
#: corridor and a loop, seed 1), and this one threshold on them reproduces the
#: annotation for 98.8 % of those people, better than any fraction of a person's
#: unoccluded area (94-95 %).
MIN_VISIBLE_AREA = 0.25


class RigMotion:
    """Per-frame poses and empty-scene images of a recording with odometry.

    Parameters
    ----------
    recording : Recording
        A moving-rig recording (``recording.moving``).
    static : StaticSceneConfig, optional
        Settings of the single-frame static-structure estimate.
    cache_frames : int
        Frames whose empty scenes are kept (engines revisit the current frame at
        several pyramid levels).
    """

    def __init__(self, recording, static=None, cache_frames: int = 4):
        if recording.odometry is None:
            raise ValueError("RigMotion needs a recording with odometry")
        self.recording = recording
        self.static = static
        self._cache: OrderedDict[int, list] = OrderedDict()
        self._cache_frames = cache_frames

    def pose(self, frame: int) -> np.ndarray:
        """``[x, y, yaw]`` of the base at ``frame`` (:class:`FrameError` without one)."""
        pose = self.recording.odometry.pose(frame)
        if pose is None:
            raise FrameError(f"no odometry row for frame {frame}",
                             self.recording.odometry.path)
        return pose

    def backgrounds(self, frame: int) -> list[np.ndarray | None]:
        """Each camera's static structure at ``frame`` (full resolution, metres, 0 where
        unknown; ``None`` for a camera without that frame)."""
        key = int(frame)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        from bayestrack.background import static_background

        rec = self.recording
        out = []
        for cam, depth in zip(rec.cameras_at(key), rec.depth_frame(key)):
            # Seeded by the frame: the model of a recording does not change between runs.
            out.append(None if depth is None else
                       static_background(cam, depth, self.static, rng=key))
        self._cache[key] = out
        if len(self._cache) > self._cache_frames:
            self._cache.popitem(last=False)
        return out


def viewing_pose(mounting, target_xy, distance: float = 3.0) -> np.ndarray:
    """A base pose ``[x, y, yaw]`` from which the camera ``mounting`` (base-to-camera)
    looks straight at the ground point ``target_xy`` from ``distance`` metres: for
    quantities of "one person in view" (evidence scales) on a rig that moves.

    Parameters
    ----------
    mounting : Camera
        The camera's mounting on the base.
    target_xy : array_like, shape (2,)
        The ground point to look at.
    distance : float
        Ground distance from the camera to the point.

    Returns
    -------
    numpy.ndarray, shape (3,)
    """
    axis = mounting.R[2]  # the optical axis in the base frame
    heading = float(np.arctan2(axis[1], axis[0]))
    yaw = -heading  # the axis then points along world +x
    c, s = np.cos(yaw), np.sin(yaw)
    centre = mounting.center
    cam_xy = np.array([c * centre[0] - s * centre[1], s * centre[0] + c * centre[1]])
    base = np.asarray(target_xy, dtype=float) - np.array([distance, 0.0]) - cam_xy
    return np.array([base[0], base[1], yaw])


def pixel_surface(camera, z2) -> np.ndarray:
    """The surface (square metres) that pixels at squared z-depths ``z2`` cover: each
    is a fronto-parallel patch of ``z^2 / (f_x f_y)``.  The one measure of how much of
    a person is in view, summed over the true body's pixels (:func:`surface_by_id`)
    or over a point-cloud cluster's (its voxels' sums of ``z^2``).

    Parameters
    ----------
    camera : bayestrack.geometry.Camera
        The camera.
    z2 : array_like
        Squared z-depths (or sums of them over a pixel set), square metres.

    Returns
    -------
    numpy.ndarray
        Square metres, the shape of ``z2``.
    """
    return np.asarray(z2, dtype=np.float64) / (camera.K[0, 0] * camera.K[1, 1])


def surface_by_id(camera, depth: np.ndarray, ids: np.ndarray, max_depth: float):
    """The surface (square metres) of each person a camera sees: every pixel whose
    nearest surface is that person (``ids >= 0``) within ``max_depth`` metres is a
    fronto-parallel patch of ``z^2 / (f_x f_y)`` square metres (:func:`pixel_surface`).

    Parameters
    ----------
    camera : bayestrack.geometry.Camera
        The camera.
    depth : numpy.ndarray
        Its z-depth of the nearest surface per pixel, metres (non-finite: none).
    ids : numpy.ndarray of int
        The person each pixel sees, ``-1`` for none; same shape as ``depth``.
    max_depth : float
        The farthest z-depth seen (the sensor's useful range), metres.

    Returns
    -------
    people : numpy.ndarray of int
        The ids seen, sorted.
    areas : numpy.ndarray of float
        Their surfaces in view, square metres.
    """
    depth = np.asarray(depth, dtype=np.float64)
    ids = np.asarray(ids)
    with np.errstate(invalid="ignore"):
        person = (ids >= 0) & np.isfinite(depth) & (depth <= max_depth)
    area = pixel_surface(camera, depth[person] ** 2)
    people, inverse = np.unique(ids[person], return_inverse=True)
    return people, np.bincount(inverse, weights=area, minlength=len(people))


def visible_area(cameras, shapes: np.ndarray, positions: np.ndarray, max_depth: float,
                 depths=None, occluder_margin: float = 0.6, bodies=None) -> np.ndarray:
    """Each estimated person's surface in view of each camera (square metres): the
    model's bodies rendered together, so that people hide each other, and with
    measured ``depths`` also hidden where the camera measured a surface more than
    ``occluder_margin`` metres in front of the body (a wall, or someone the estimate
    does not hold).  Pixels without a measurement count as seen, as the annotation of
    a simulated recording counts them.

    Parameters
    ----------
    cameras : sequence of bayestrack.geometry.Camera
        The frame's cameras (world to camera).
    shapes : numpy.ndarray, shape (n, 3)
        The people's model shape rows.
    positions : numpy.ndarray, shape (n, 2)
        Their ground positions, metres.
    max_depth : float
        The farthest z-depth seen, metres.
    depths : sequence of numpy.ndarray or None, optional
        The frame's measured z-depth per camera (metres, 0: no measurement; ``None``
        for a camera without an image, whose view then has no occluders).
    occluder_margin : float, optional
        How much nearer a measurement must be than the body to hide it, metres: more
        than an estimate's own range error, or a person ranged too far would be hidden
        by their own body (map was up to 0.5 m off at 4 m on the simulated loop with the
        Gaussian loss; at 0.3 m its loop MOTA fell from 0.83 to 0.70, seed 0), and less than the depth between
        two people one behind the other.
    bodies : tuple, optional
        :func:`render_bodies` of these cameras, shapes and positions, when the caller
        has it (one rendering serves :func:`visible_area` and :func:`crown_cut`).

    Returns
    -------
    numpy.ndarray, shape (cameras, n)
        Square metres of each person in view of each camera.
    """
    out = np.zeros((len(cameras), _count(positions)))
    images, owners = render_bodies(cameras, shapes, positions) if bodies is None else bodies
    depths = [None] * len(images) if depths is None else depths
    for c, (cam, image, ids, measured) in enumerate(zip(cameras, images, owners, depths)):
        ids = ids.copy()
        if measured is not None:
            ids[(measured > 0) & (measured < image - occluder_margin)] = -1
        people, areas = surface_by_id(cam, image, ids, max_depth)
        out[c, people] = areas
    return out


def crown_cut(cameras, shapes: np.ndarray, positions: np.ndarray, depths,
              margin: float = 0.3, min_pixels: int = 2, bodies=None) -> np.ndarray:
    """Whether each estimated person's crown is outside each camera's image: above it
    (the image's top row measures, above the model's body, a surface within
    ``margin`` of the body's own depth) or beyond a side edge (less than half the
    measured head is in view).  The annotation leaves out a person whose head top
    does not project inside the image (:mod:`bayestrack.sim.robot`); the estimate
    cannot say so itself: a person cut by the top border shows no crown, the measured
    stature is where the image ends and the fitted height sinks with it (then the
    head top projects inside the image), and a body cut by a side edge is fitted a
    few centimetres inward, where its visible part is.

    Parameters
    ----------
    cameras : sequence of bayestrack.geometry.Camera
        The frame's cameras (world to camera).
    shapes : numpy.ndarray, shape (n, 3)
        The people's model shape rows.
    positions : numpy.ndarray, shape (n, 2)
        Their ground positions, metres.
    depths : sequence of numpy.ndarray or None
        The frame's measured z-depth per camera (metres, 0: no measurement; ``None``:
        a camera without an image, where nobody is cut).
    margin : float, optional
        How close to the body's depth a top-row measurement must be to be the person,
        metres: more than an estimate's range error, less than the gap to a wall.
    min_pixels : int, optional
        Top-row pixels it takes (one could be noise).
    bodies : tuple, optional
        :func:`render_bodies` of these cameras, shapes and positions, when the caller
        has it (one rendering serves :func:`visible_area` and :func:`crown_cut`).

    Returns
    -------
    numpy.ndarray of bool, shape (cameras, n)
        Whether each person is cut by the top edge of each camera's image.
    """
    n = _count(positions)
    out = np.zeros((len(cameras), n), dtype=bool)
    images, owners = render_bodies(cameras, shapes, positions) if bodies is None else bodies
    for c, (image, ids, measured) in enumerate(zip(images, owners, depths)):
        if measured is None:
            continue
        top = np.asarray(measured, dtype=np.float64)[0]
        for k in range(n):
            mine = ids == k
            columns = mine.any(axis=0)
            if not columns.any():
                continue
            # the body's depth at the top of its silhouette, column by column
            body = image[np.argmax(mine, axis=0), np.arange(image.shape[1])]
            person = columns & (top > 0) & (np.abs(top - body) < margin)
            out[c, k] = np.count_nonzero(person) >= min_pixels or \
                _beyond_side(cameras[c], measured, image[mine], columns, shapes[k, 2], margin)
    return out


def _count(positions) -> int:
    return len(np.asarray(positions).reshape(-1, 2))


def render_bodies(cameras, shapes: np.ndarray, positions: np.ndarray) -> tuple[list, list]:
    """Each camera's depth image and owner ids of the model's bodies at ``positions``,
    rendered together so that people hide each other.

    Parameters
    ----------
    cameras : sequence of bayestrack.geometry.Camera
        The frame's cameras (world to camera).
    shapes : numpy.ndarray, shape (n, 3)
        The people's model shape rows.
    positions : numpy.ndarray, shape (n, 2)
        Their ground positions, metres.

    Returns
    -------
    tuple of list
        The images and the owner ids per camera (empty lists without people).
    """
    from bayestrack.render.pack import render_depth

    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if not len(positions):
        return [], []
    return render_depth(cameras, shapes, positions, return_ids=True)


def _beyond_side(camera, measured, body, columns, head_radius, margin) -> bool:
    # At a side edge the crown is outside the image when less than half the head's
    # width is in view: the top rows of what the camera measures at the body's depth
    # (around the model's columns) touch the edge over less than a head radius.
    z = float(np.median(body))
    radius = head_radius * camera.K[0, 0] / z
    width = measured.shape[1]
    cols = np.flatnonzero(columns)
    lo, hi = max(int(cols[0] - 2 * radius), 0), min(int(cols[-1] + 2 * radius) + 1, width)
    d = np.asarray(measured, dtype=np.float64)[:, lo:hi]
    person = (d > 0) & (np.abs(d - z) < margin)
    rows = np.flatnonzero(person.any(axis=1))
    if not len(rows):
        return False
    head = np.flatnonzero(person[rows[0]:rows[0] + max(int(radius), 1)].any(axis=0)) + lo
    return bool((head[0] == 0 and head[-1] + 1 < radius) or
                (head[-1] == width - 1 and width - head[0] < radius))
