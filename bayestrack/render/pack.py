"""Packing a rig's cameras into the flat arrays the kernels take, and the renderer
state that samplers and optimisers drive."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bayestrack.geometry import Camera, Rig
from bayestrack.render import kernels

__all__ = ["CameraPack", "SceneRenderer", "render_depth"]


class CameraPack:
    """Every camera's pixel rays in one flat (P, 3) array, with per-camera offsets.

    Images of all cameras are stored the same way, as flat (P,) arrays; :meth:`split`
    turns one back into a list of (height, width) images.

    Parameters
    ----------
    cameras : bayestrack.geometry.Rig or sequence of bayestrack.geometry.Camera
        The cameras, at least one.
    """

    def __init__(self, cameras: Sequence[Camera] | Rig):
        cams = list(cameras)
        if not cams:
            raise ValueError("a CameraPack needs at least one camera")
        self.cameras = cams
        sizes = [c.width * c.height for c in cams]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.n_pixels = int(self.offsets[-1])
        self.rays = np.ascontiguousarray(np.concatenate([c.rays.reshape(-1, 3) for c in cams]))
        # The same rays by component: a run of pixels is then three contiguous runs,
        # which the z-buffer kernels vectorise over (see kernels.row_hits).
        self.ray_xyz = np.ascontiguousarray(self.rays.T)
        self.centers = np.ascontiguousarray(np.stack([c.center for c in cams]))
        self.basis = np.ascontiguousarray(np.stack([c.R.T @ np.linalg.inv(c.K) for c in cams]))
        self.proj = np.ascontiguousarray(
            np.stack([c.K @ np.hstack([c.R, c.t[:, None]]) for c in cams]))
        # Unit normal of the plane through each row's rays (undistorted cameras; 0 for
        # the others), so the kernels skip the parts of a person a row cannot see.
        H = max(c.height for c in cams)
        self.row_planes = np.zeros((len(cams), H, 3))
        for i, c in enumerate(cams):
            if not c.has_distortion:
                b = self.basis[i]
                vs = np.arange(c.height, dtype=np.float64)[:, None]
                n = np.cross(b[:, 0], b[:, 1] * vs + b[:, 2])
                self.row_planes[i, :c.height] = n / np.linalg.norm(n, axis=1, keepdims=True)
        self.dims = np.array([[self.offsets[i], c.width, c.height,
                               int(np.ceil(c.distortion_margin))]
                              for i, c in enumerate(cams)], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.cameras)

    def flatten(self, images: Sequence[np.ndarray | None], fill: float = 0.0,
                dtype=np.float64) -> np.ndarray:
        """One flat array from per-camera images (``None`` becomes ``fill``)."""
        out = np.full(self.n_pixels, fill, dtype=dtype)
        for i, (cam, img) in enumerate(zip(self.cameras, images)):
            if img is not None:
                if img.shape != cam.shape:
                    raise ValueError(f"camera {cam.name}: image shape {img.shape}, "
                                     f"expected {cam.shape}")
                out[self.offsets[i]:self.offsets[i + 1]] = img.ravel()
        return out

    def split(self, flat: np.ndarray) -> list[np.ndarray]:
        """Per-camera (height, width) views of a flat array."""
        return [flat[self.offsets[i]:self.offsets[i + 1]].reshape(c.shape)
                for i, c in enumerate(self.cameras)]


class SceneRenderer:
    """The z-buffer of one configuration of people over all cameras, kept up to date
    incrementally.

    People live in ``capacity`` slots (``positions``, ``shapes``, ``active``);
    :meth:`set_people` renders from scratch, :meth:`propose` prices a change of some
    slots (position, height, activity) by re-rendering only the region it touches, and
    :meth:`accept` commits the last proposal.  Costs are negative log-likelihoods
    relative to the empty scene of the observation given to :meth:`set_observation`.

    ``shape`` is the body family people are drawn from: an object with
    ``as_array(n)`` (n shape rows ``[body_radius, body_height, head_radius]``) and
    ``for_heights(heights)`` (the rows of people of those heights), such as
    :class:`~bayestrack.models.PersonShape` (the renderer draws rows and knows nothing
    of the model layer above it).  A person's height ``h`` (top of the head) sets its
    shape row through ``shape.for_heights``; callers that pass positions only keep each
    slot's shape as it is.

    Parameters
    ----------
    pack : CameraPack
        The cameras' rays.
    shape : PersonShape or any body family with ``as_array`` and ``for_heights``
        The body family of every slot.
    capacity : int, optional
        Number of person slots.
    """

    def __init__(self, pack: CameraPack, shape, capacity: int = 16):
        self.pack = pack
        self.capacity = capacity
        #: the body family of every slot (see the class docstring)
        self.base = shape
        self.shapes = np.ascontiguousarray(shape.as_array(capacity), dtype=np.float64)
        P, C = pack.n_pixels, len(pack)
        self.positions = np.zeros((capacity, 2))
        self.active = np.zeros(capacity, dtype=np.bool_)
        self.bboxes = np.zeros((C, capacity, 4), dtype=np.int64)
        self.bboxes[..., 0] = 1
        self.depth = np.zeros(P)
        self.ids = np.full(P, -1, dtype=np.int32)
        # Cost of each pixel as drawn and of the empty scene (0 where unweighted); the
        # kernels keep the first only for the robust loss, whose pixel cost is dear.
        self._pcost = np.zeros(P)
        self._ecost = np.zeros(P)
        self._scratch_depth = np.zeros(P)
        self._scratch_ids = np.full(P, -1, dtype=np.int32)
        self._scratch_pcost = np.zeros(P)
        H = max(c.height for c in pack.cameras)
        # Per row, the columns outside which the buffers hold the empty scene, so a
        # full render resets only what was drawn (see kernels.render).
        self._drawn_rows = np.zeros((C, H, 2), dtype=np.int64)
        self._drawn_rows[..., 0] = 1
        # Per row, the prefix sums of the committed robust costs, from which a
        # proposal bounds its rows' change (see kernels.propose); every row out of
        # date (kernels.stale_rows) until a proposal needs it.
        self._row_sums = np.zeros(kernels.row_sums_size(pack.dims))
        self._regions = np.zeros((C, 4), dtype=np.int64)
        self._row_ranges = np.zeros((C, H, 2), dtype=np.int64)
        self._new_bboxes = np.zeros((C, capacity, 4), dtype=np.int64)
        self._pending = None
        #: full renders on the calling thread alone (``kernels.render_serial``, the
        #: same result to the bit): for a renderer driven from one of several Python
        #: threads at once, such as an RJMCMC chain's, where numba's thread pool would
        #: be entered from every thread (nested parallelism; the workqueue layer
        #: aborts on it)
        self.serial = False
        self.set_observation(np.zeros(P), np.full(P, np.inf), np.zeros(P))
        self.cost = 0.0

    #: the observation a renderer reads and never writes (see :meth:`copy`)
    _INPUTS = frozenset({"obs", "empty", "weight"})

    def copy(self) -> "SceneRenderer":
        """An independent renderer in the same state (people, buffers, observation):
        cheaper than a new one set to the same observation, whose empty-scene costs
        and buffer resets are a full pass over every pixel.  The observation's arrays
        are shared (read only); everything the renderer writes is copied.

        Returns
        -------
        SceneRenderer
            The copy.
        """
        new = object.__new__(type(self))
        for name, value in vars(self).items():
            copy = isinstance(value, np.ndarray) and name not in self._INPUTS
            setattr(new, name, value.copy() if copy else value)
        new._pending = None
        return new

    def set_base(self, shape) -> None:
        """Draw every slot from the body family ``shape`` (see the class docstring):
        each slot's row reset to ``shape``'s, to take effect at the next render.

        Parameters
        ----------
        shape : PersonShape or any body family with ``as_array`` and ``for_heights``
            The body family.
        """
        self.base = shape
        self.shapes[:] = shape.as_array(self.capacity)

    def set_observation(self, obs: np.ndarray, empty: np.ndarray, weight: np.ndarray,
                        loss: int = kernels.LOSS_GAUSSIAN, kappa: float = 0.0) -> None:
        """Flat (P,) foreground depth, empty-scene depth and inverse variance (0 leaves a
        pixel out); ``loss``/``kappa`` select the pixel cost (see ``kernels.pixel_cost``)."""
        self.obs = np.ascontiguousarray(obs, dtype=np.float64)
        self.empty = np.ascontiguousarray(empty, dtype=np.float64)
        self.weight = np.ascontiguousarray(weight, dtype=np.float64)
        self.loss = int(loss)
        self.kappa = float(kappa)
        self.empty_cost = kernels.empty_costs(self.obs, self.empty, self.weight, self.loss,
                                              self.kappa, self._ecost)
        # The buffers hold the old empty scene: clear them all, and redraw even with
        # nobody active so that they never go stale.
        kernels.clear(self.empty, self._ecost, self.depth, self.ids, self._pcost,
                      self._drawn_rows)
        self.set_people(self.positions[self.active])

    def _split(self, xy, heights) -> tuple[np.ndarray, np.ndarray | None]:
        """Positions (k, 2) and heights (k,) or ``None`` from (k, 2) or (k, 3) rows."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim == 1 and xy.size == 3:  # one person's x, y, h
            xy = xy.reshape(1, 3)
        if xy.ndim == 2 and xy.shape[1] == 3:
            if heights is None:
                heights = xy[:, 2]
            xy = xy[:, :2]
        xy = np.ascontiguousarray(xy.reshape(-1, 2))
        if heights is not None:
            heights = np.asarray(heights, dtype=np.float64).reshape(len(xy))
        return xy, heights

    def shapes_for(self, heights) -> np.ndarray:
        """Shape rows (k, 3) of people of ``heights`` (k,)."""
        return self.base.for_heights(heights)

    def set_people(self, positions: np.ndarray, heights: np.ndarray | None = None) -> float:
        """Render ``positions`` (n, 2) into slots 0..n-1 from scratch; return the cost.
        ``heights`` (n,), or a third column of ``positions``, sets the slots' shapes;
        without them the slots keep theirs."""
        positions, heights = self._split(positions, heights)
        n = len(positions)
        if n > self.capacity:
            raise ValueError(f"{n} people exceed the renderer's capacity {self.capacity}")
        if heights is not None:
            self.shapes[:n] = self.shapes_for(heights)
        self.positions[:] = 0.0
        self.positions[:n] = positions
        self.active[:] = False
        self.active[:n] = True
        p = self.pack
        # two calls, not kernels.render_cost: the rows run on every core only when the
        # parallel kernel is called from Python (see kernels.render)
        kernels.compute_bboxes(p.proj, p.dims, self.positions, self.shapes, self.active,
                               self.bboxes)
        render = kernels.render_serial if self.serial else kernels.render
        self.cost = render(p.ray_xyz, p.basis, p.row_planes, p.centers, p.dims,
                           self.positions, self.shapes, self.active, self.bboxes,
                           self.obs, self.empty, self.weight, self.loss, self.kappa,
                           self._ecost, self.depth, self.ids, self._pcost, self._drawn_rows)
        kernels.stale_rows(p.dims, self._row_sums)
        self._pending = None
        return self.cost

    def propose(self, slots, new_xy, new_active=None, limit: float = np.inf,
                new_heights=None, new_shapes=None) -> float:
        """Change in cost if ``slots`` took positions ``new_xy`` (k, 2) and activity
        ``new_active`` (default: all active), and heights ``new_heights`` (k,) or the
        third column of ``new_xy`` (k, 3), or shape rows ``new_shapes`` (k, 3) (default:
        the slots keep their shapes).  Nothing is committed.

        With a ``limit``, the pricing stops as soon as the change is certain to exceed
        it and ``inf`` is returned (exact early rejection for samplers that know the
        largest change they would accept, see ``kernels.propose``); such a proposal
        cannot be accepted."""
        if not (_is_array(slots, np.int64, 1) and _is_array(new_xy, np.float64, 2)
                and new_xy.shape[1] == 2 and _is_array(new_active, np.bool_, 1)
                and (new_heights is None or (_is_array(new_heights, np.float64, 1)
                                             and len(new_heights) == len(new_xy)))):
            # a sampler's every move passes these ready-made: ~10 us of numpy calls
            # saved per proposal
            slots = np.atleast_1d(np.asarray(slots, dtype=np.int64))
            new_xy, new_heights = self._split(new_xy, new_heights)
            if new_active is None:
                new_active = np.ones(len(slots), dtype=np.bool_)
            else:
                new_active = np.atleast_1d(np.asarray(new_active, dtype=np.bool_))
        if new_shapes is not None:
            new_shapes = np.ascontiguousarray(new_shapes, dtype=np.float64).reshape(len(slots), 3)
        elif new_heights is None:
            new_shapes = self.shapes[slots]
        else:
            new_shapes = self.shapes_for(new_heights)
        p = self.pack
        delta = kernels.propose(p.ray_xyz, p.basis, p.row_planes, p.centers, p.proj, p.dims,
                                self.positions, self.shapes, self.active, self.bboxes, slots,
                                new_xy, new_active, new_shapes, self.obs, self.empty,
                                self.weight, self.loss, self.kappa, self.depth, self.ids,
                                self._pcost, self._row_sums, self._new_bboxes, self._regions,
                                self._row_ranges, self._scratch_depth, self._scratch_ids,
                                self._scratch_pcost, float(limit))
        self._pending = (slots, new_xy, new_active, new_shapes, delta) if delta < np.inf \
            else None
        return delta

    def accept(self) -> None:
        """Commit the last :meth:`propose` (not one cut short by its limit)."""
        if self._pending is None:
            raise RuntimeError("accept() without a pending proposal (or after one cut short "
                               "by its limit)")
        slots, new_xy, new_active, new_shapes, delta = self._pending
        kernels.commit(self.pack.dims, self.positions, self.shapes, self.active, self.bboxes,
                       slots, new_xy, new_active, new_shapes, self._new_bboxes, self._regions,
                       self._row_ranges, self.loss, self.depth, self.ids, self._pcost,
                       self._row_sums, self._scratch_depth, self._scratch_ids, self._scratch_pcost,
                       self._drawn_rows)
        self.cost += delta
        self._pending = None

    def owned_pixels(self) -> np.ndarray:
        """(cameras, capacity) number of measured pixels of each camera each slot is
        the nearest surface of (0 for inactive slots and for people nobody sees)."""
        out = np.zeros((len(self.pack), self.capacity), dtype=np.int64)
        kernels.owned_pixels(self.ids, self.weight, self.pack.dims, self.bboxes, self.active,
                             out)
        return out

    def silhouette_pixels(self, slot: int) -> np.ndarray:
        """(cameras,) measured pixels the person in ``slot`` would cover in each camera
        with nobody else there."""
        p = self.pack
        out = np.zeros(len(p), dtype=np.int64)
        kernels.silhouette_pixels(p.ray_xyz, p.basis, p.row_planes, p.centers, p.dims,
                                  self.positions, self.shapes, self.bboxes, self.weight,
                                  int(slot), out)
        return out

    def drawn_alone_pixels(self) -> np.ndarray:
        """(cameras, capacity) measured pixels each active slot would be drawn on were
        it alone (rendered by itself: nearer than the empty scene), without rendering:
        the committed scene is left as it is (0 for inactive slots)."""
        p = self.pack
        out = np.zeros((len(p), self.capacity), dtype=np.int64)
        kernels.drawn_alone_pixels(p.ray_xyz, p.basis, p.row_planes, p.centers, p.dims,
                                   self.positions, self.shapes, self.active, self.bboxes,
                                   self.empty, self.weight, out)
        return out

    def free_slot(self) -> int:
        """An inactive slot for a birth; ``-1`` when full."""
        if not len(self.active):
            return -1
        first = int(self.active.argmin())  # the first inactive one, if any
        return -1 if self.active[first] else first

    @property
    def people(self) -> np.ndarray:
        """(n, 2) positions of the active slots, in slot order."""
        return self.positions[self.active].copy()

    @property
    def heights(self) -> np.ndarray:
        """(capacity,) height (top of the head) of every slot's shape."""
        return kernels.shape_height.py_func(self.shapes[:, 1], self.shapes[:, 2])

    def height_of(self, slot: int) -> float:
        """The height of one slot's shape (:attr:`heights` without building the
        whole array: samplers ask for one person's per proposal)."""
        return float(kernels.shape_height.py_func(self.shapes[slot, 1], self.shapes[slot, 2]))

    @property
    def state(self) -> np.ndarray:
        """(n, 3) rows ``x, y, h`` of the active slots, in slot order."""
        return np.column_stack([self.positions[self.active], self.heights[self.active]])

    def images(self) -> list[np.ndarray]:
        """Per-camera synthetic depth (the empty scene where no person is seen)."""
        return self.pack.split(self.depth)


def _is_array(a, dtype, ndim: int) -> bool:
    """Whether ``a`` is a C-contiguous ndarray of ``dtype`` with ``ndim`` dimensions."""
    return type(a) is np.ndarray and a.dtype == dtype and a.ndim == ndim \
        and a.flags.c_contiguous


def render_depth(rig: "Rig | Sequence[Camera] | CameraPack", shape, positions: np.ndarray,
                 return_ids: bool = False):
    """Synthetic z-depth images of people at ``positions`` (n, 2) in every camera.

    Returns a list of float32 (height, width) arrays, the depth in metres of the
    nearest person surface and 0 where no person is seen; with ``return_ids``, also a
    list of int32 arrays giving the index of the person each pixel sees (-1 for none).
    ``shape`` is one body family (an object with ``as_array(n)``, such as
    :class:`~bayestrack.models.PersonShape`) or an (n, 3) array of per-person shapes.
    Callers rendering many frames pass a :class:`CameraPack` built once.

    Parameters
    ----------
    rig : bayestrack.geometry.Rig or sequence of Camera or CameraPack
        The cameras.
    shape : PersonShape or numpy.ndarray, shape (n, 3)
        One shape for everyone, or one row per person.
    positions : array_like, shape (n, 2)
        Ground positions, metres.
    return_ids : bool, optional
        Also return the person index of each pixel.

    Returns
    -------
    depths : list of numpy.ndarray of float32, shape (height, width)
        One z-depth image per camera.
    ids : list of numpy.ndarray of int32
        With ``return_ids``: one person-index image per camera.
    """
    pack = rig if isinstance(rig, CameraPack) else CameraPack(rig)
    positions = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 2))
    n = len(positions)
    shapes = shape.as_array(n) if hasattr(shape, "as_array") else \
        np.ascontiguousarray(shape, dtype=np.float64)
    if shapes.shape != (n, 3):
        raise ValueError(f"expected per-person shapes of shape ({n}, 3), got {shapes.shape}")
    bboxes = np.zeros((len(pack), n, 4), dtype=np.int64)
    active = np.ones(n, dtype=np.bool_)
    depth = np.full(pack.n_pixels, np.inf)
    ids = np.full(pack.n_pixels, -1, dtype=np.int32)
    kernels.compute_bboxes(pack.proj, pack.dims, positions, shapes, active, bboxes)
    nothing = np.zeros(pack.n_pixels)  # zero weights: draw, price nothing
    drawn_rows = np.zeros((len(pack), max(c.height for c in pack.cameras), 2), dtype=np.int64)
    drawn_rows[..., 0] = 1
    kernels.render(pack.ray_xyz, pack.basis, pack.row_planes, pack.centers, pack.dims, positions,
                   shapes, active, bboxes, nothing, depth.copy(), nothing, kernels.LOSS_GAUSSIAN,
                   0.0, nothing, depth, ids, nothing, drawn_rows)
    depth[ids < 0] = 0.0
    depths = [d.astype(np.float32) for d in pack.split(depth)]
    if return_ids:
        return depths, [i.copy() for i in pack.split(ids)]
    return depths
