"""What the factored particle filter asks of the data: per-person likelihoods with
everyone else held fixed, birth proposals and re-initialisation.

:class:`FactoredLikelihood` is the contract of :class:`~bayestrack.inference.particle.
FactoredParticleFilter`.  People live in numbered *slots*; per frame the filter calls

1. ``begin(data, positions)``: the frame's data, and the current estimates of every
   tracked person (slots ``0..K-1``);
2. for each person in turn, ``weigh(slot, xy)``: the log-likelihood of the data with
   that person at each candidate position (N, 2) and everyone else at their current
   estimates, and the log-likelihood with that person absent, both relative to the
   same (arbitrary) reference; then ``commit(slot, xy)`` moves the person's estimate;
   with heights in the particles (issue 19) ``weigh`` and ``commit`` also take the
   candidates' heights, and ``birth_height(xy)`` starts a new person's from the data;
   a likelihood that ``knows_girth`` also takes girths (body radius factors) after
   the heights, in ``begin``, ``weigh`` and ``commit``;
3. ``remove(slot)`` for people who died, ``free_slot()`` and ``birth_candidates()``
   for new ones, ``reinitialise(rng, n, near)`` when a person's weights all underflow.

Two implementations: :class:`RenderedLikelihood`, the depth-image likelihood of the
scene model priced by the incremental z-buffer (occlusions between people included),
and :class:`GaussianLikelihood`, independent Gaussian position measurements, under
which the filter is exactly a bank of bootstrap filters whose limit is the Kalman
filter (the linear-Gaussian check of the tests).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numba
import numpy as np

from bayestrack.errors import UsageError
from bayestrack.geometry import Area
from bayestrack.models.occupancy import OccupancyMap, occupancy_map
from bayestrack.models.priors import candidate_prior_energies
from bayestrack.models.scene import SceneModel
from bayestrack.models.tempering import renderer_view_information
from bayestrack.tracking.motion import PositionMeasurementModel
from bayestrack.inference.particle_kernels import candidate_scratch, price_candidates

#: Which highest foreground point over a birth gives its height (see
#: :func:`~bayestrack.models.occupancy.point_heights`) ...
BIRTH_RANK = 12
#: ... but at most this far below the measured crown (the top at point_heights'
#: default rank), metres.  A rank is a pixel count, not a height: on the static
#: rooms' realistic births the 12th highest point lay a median 0.16 m below the
#: crown (quartiles 0.04-0.23, seeds 0-3), on a robot's people 6-8 m away at 160x120
#: 0.48 m (0.23-0.86; corridor seeds 3-8), where short adults and children were born
#: at the height range's floor and died within three frames.
BIRTH_MAX_DROP = 0.16

__all__ = ["FactoredLikelihood", "GaussianLikelihood", "RenderedLikelihood"]


class FactoredLikelihood(ABC):
    """Base contract of a likelihood the factored particle filter can weigh with."""

    #: Whether ``begin``, ``weigh`` and ``commit`` take girths after the heights.
    knows_girth = False

    @abstractmethod
    def begin(self, data, positions: np.ndarray, heights: np.ndarray | None = None) -> None:
        """Start a frame: ``data`` and the estimates (K, 2) of slots ``0..K-1`` (and
        their heights (K,), where the particles carry them)."""

    @abstractmethod
    def weigh(self, slot: int, xy: np.ndarray, heights: np.ndarray | None = None
              ) -> tuple[np.ndarray, float]:
        """``(loglik (N,), log_null)``: log p(data | person ``slot`` at each row of
        ``xy`` with height ``heights`` (N,) if given, others fixed) and log p(data |
        person ``slot`` absent, others fixed), relative to one common reference.
        ``slot`` may be a free slot (a birth)."""

    @abstractmethod
    def commit(self, slot: int, xy: np.ndarray, height: float | None = None) -> None:
        """Person ``slot`` (activated if free) now stands at ``xy`` (2,) (with
        ``height``, if given)."""

    def birth_height(self, xy: np.ndarray) -> float | None:
        """The height the data give a new person at ``xy`` (2,); ``None``: the
        likelihood knows nothing of heights (the particles then carry none)."""
        return None

    def statures(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The heights (n,) and sds the data measure for people at ``xy`` (n, 2)
        this frame, which the filter reports instead of its particles' (see
        :func:`~bayestrack.inference.base.report_statures`); ``None``: report the
        particles' heights."""
        return None

    @abstractmethod
    def remove(self, slot: int) -> None:
        """Person ``slot`` is gone for the rest of the frame."""

    @abstractmethod
    def free_slot(self) -> int:
        """A slot for a birth, ``-1`` when none is left."""

    def order(self, n: int) -> Sequence[int]:
        """The order in which slots ``0..n-1`` are weighed (default: as numbered)."""
        return range(n)

    def birth_candidates(self, max_candidates: int) -> np.ndarray:
        """Ground positions (M, 2) where a new person may have appeared, best first
        (none by default)."""
        return np.zeros((0, 2))

    def seeable(self) -> np.ndarray | None:
        """For each candidate of the last ``weigh``, whether some camera could see it
        with nobody else in the scene (``None``: always)."""
        return None

    def reinitialise(self, rng: np.random.Generator, n: int, near: np.ndarray) -> np.ndarray:
        """``n`` positions (n, 2) drawn from the data around ``near`` (2,), used when
        every particle of a person has zero weight."""
        return np.asarray(near, dtype=float) + 0.5 * rng.standard_normal((n, 2))

    def view_information(self, positions: np.ndarray, heights: np.ndarray | None = None,
                         girths: np.ndarray | None = None, slots=None):
        """What :func:`~bayestrack.models.tempering.view_covariance` needs for people
        at ``positions`` (n, 2) (with ``heights`` and ``girths`` (n,), where the
        particles carry them) on this frame's data (``slots``: the people are
        committed in these slots, and nobody else is; else they are set anew), the
        cameras of the images the likelihood is priced on and its observation model
        (its tempering tau and loss): ``(views, prior, pixels, seen, cameras,
        observation)``.  ``None`` (the
        default): the likelihood is not an image's, and the particles' own
        covariance is reported."""
        return None


class GaussianLikelihood(FactoredLikelihood):
    """Independent Gaussian measurements ``z_k ~ N(xy_k, R)`` of each slot's position
    (the association known), and a uniform ``clutter_density`` (per m^2) for a
    measurement of an absent person.  ``data`` is an (K, 2) array (NaN rows for
    slots without a measurement, which then carry no information).

    Parameters
    ----------
    R : array_like, shape (2, 2)
        Measurement covariance.
    clutter_density : float, optional
        Density of a measurement of an absent person, per m^2.
    capacity : int, optional
        Most slots.
    """

    def __init__(self, R: np.ndarray, clutter_density: float = 1.0 / 24.0,
                 capacity: int = 64):
        self.R = np.asarray(R, dtype=float).reshape(2, 2)
        self.measurement = PositionMeasurementModel()
        self.log_clutter = float(np.log(clutter_density))
        self.capacity = capacity
        self.z = np.full((capacity, 2), np.nan)
        self.active = np.zeros(capacity, dtype=bool)

    def begin(self, data, positions, heights=None):
        self.z[:] = np.nan
        data = np.asarray(data, dtype=float).reshape(-1, 2)
        self.z[:len(data)] = data
        self.active[:] = False
        self.active[:len(positions)] = True

    def weigh(self, slot, xy, heights=None):
        z = self.z[slot]
        if not np.all(np.isfinite(z)):
            return np.zeros(len(xy)), 0.0
        return self.measurement.log_likelihood(np.asarray(xy, float), z, self.R), self.log_clutter

    def commit(self, slot, xy, height=None):
        self.active[slot] = True

    def remove(self, slot):
        self.active[slot] = False

    def free_slot(self):
        free = np.flatnonzero(~self.active)
        return int(free[0]) if len(free) else -1


class RenderedLikelihood(FactoredLikelihood):
    """The scene model's depth likelihood, one person at a time.

    ``data`` is an :class:`~bayestrack.models.Observation` of ``model``.  A
    candidate's log-likelihood is minus the change of the model's negative
    log-posterior (pixel cost plus the box and distance priors, the paper's relative
    weights) when the person is put there, relative to the scene without them; it is
    priced by :func:`~bayestrack.inference.particle_kernels.price_candidates` against
    the renderer's z-buffer of everyone else, so a person hidden behind another costs
    nothing wherever it hides, and one moved onto pixels another already explains
    gains nothing.

    Births come from the ground occupancy (:func:`~bayestrack.models.occupancy_map`)
    of the foreground pixels no tracked person covers in the synthetic image: peaks
    of at least ``birth_evidence`` times the occupancy evidence of one person seen
    alone by every camera at the area centre (so the threshold scales with the
    resolution and the rig), at least ``min_separation`` metres from every tracked
    person.  Re-initialisation draws from the occupancy of all foreground within
    ``reinit_radius`` metres of the person's prediction (anywhere when there is none).
    ``cell`` and ``smoothing`` are the occupancy grid's (metres); the grid covers the
    area grown by ``margin`` metres, so people walking in are picked up before they
    cross the border (they are tracked, not reported, outside the area).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The scene model (at the tracker's pyramid level).
    capacity : int, optional
        Most people (default ``prior.max_people``).
    cell, smoothing : float, optional
        The occupancy grid's cell and smoothing, metres.
    birth_evidence : float, optional
        Least peak strength of a birth (relative to one person's).
    min_separation : float, optional
        Least distance of a birth from a tracked person, metres.
    reinit_radius : float, optional
        Radius of a re-initialisation, metres.
    margin : float, optional
        Growth of the area covered by the grid, metres.
    threads : int or None, optional
        numba threads pricing each person's particles (at most the pool's
        ``NUMBA_NUM_THREADS``); ``None``: numba's current count.  The figures are the
        same whatever the count.  Default 1: a pricing is a millisecond or two, and on
        a shared machine waking a second thread for each cost more than it gained
        (measured: 2 threads 2.5x slower at a load of 4 on 2 cores).
    """

    def __init__(self, model: SceneModel, capacity: int | None = None, cell: float = 0.1,
                 smoothing: float = 0.15, birth_evidence: float = 0.1,
                 min_separation: float = 0.45, reinit_radius: float = 1.0,
                 margin: float = 0.5, threads: int | None = 1):
        self.model = model
        a = model.area
        self.grid = Area(a.xmin - margin, a.xmax + margin, a.ymin - margin, a.ymax + margin)
        self.capacity = int(capacity or model.prior.max_people)
        self.cell = cell
        self.smoothing = smoothing
        self.min_separation = min_separation
        self.reinit_radius = reinit_radius
        if threads is not None and threads < 1:
            raise UsageError(f"threads must be at least 1, got {threads}", field="threads")
        self.threads = threads
        P = model.pack.n_pixels
        self._without = np.zeros(P)
        self._base_cost = np.zeros(P)
        self._scratch = candidate_scratch(model.pack.dims, 0)
        self.person_evidence = self._person_evidence()
        self.birth_evidence = birth_evidence
        self.obs = None
        self.renderer = None
        self._seeable = None

    def _person_evidence(self) -> float:
        """Peak occupancy evidence of one person alone at the area centre."""
        model = self.model
        centre = np.array([[(model.area.xmin + model.area.xmax) / 2,
                            (model.area.ymin + model.area.ymax) / 2]])
        if model.moving:  # no fixed view of the centre: one from 3 m
            from bayestrack.models.moving import viewing_pose

            model.place(viewing_pose(model.rig.cameras[0], centre[0]))
        synth = model.pack.flatten(model.synthetic(centre))
        fg = synth < model.empty - model.observation_model.fg_threshold
        occ = occupancy_map(model.pack, synth, fg, self.grid, self.cell, self.smoothing)
        return float(occ.evidence.max())

    knows_girth = True

    def shapes(self, heights: np.ndarray, girths: np.ndarray | None = None) -> np.ndarray:
        """Shape rows (n, 3) of people of ``heights`` (n,), their body radius scaled
        by ``girths`` (n,) if given."""
        shapes = self.renderer.shapes_for(np.asarray(heights, dtype=np.float64))
        if girths is not None:
            shapes[:, 0] *= np.asarray(girths, dtype=np.float64).reshape(len(shapes))
        return shapes

    def begin(self, data, positions, heights=None, girths=None):
        self.obs = data
        self.renderer = self.model.renderer(data, capacity=self.capacity)
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        if heights is None:
            self.model.show(self.renderer, positions)
        elif girths is None:
            self.renderer.set_people(positions, heights)
        else:  # positions alone keep the slots' shapes, set here
            self.renderer.shapes[:len(positions)] = self.shapes(heights, girths)
            self.renderer.set_people(positions)

    def order(self, n):
        """Best-seen first: slots by the number of measured pixels they own in the
        predicted synthetic image (MacCormick & Blake's partitioned-sampling order)."""
        r = self.renderer
        owned = np.bincount(r.ids[(r.ids >= 0) & (r.weight > 0)], minlength=n)[:n]
        return [int(k) for k in np.argsort(-owned, kind="stable")]

    def _prior_energy(self, slot: int, xy: np.ndarray, heights: np.ndarray | None = None
                      ) -> np.ndarray:
        """The prior energy (log-probability units) added by a person at each row of
        ``xy`` (with height ``heights``, if given) given the other active slots:
        :func:`~bayestrack.models.priors.candidate_prior_energies`."""
        r = self.renderer
        others = r.active.copy()
        others[slot] = False
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        states = xy if heights is None else np.column_stack([xy, heights])
        out = np.empty(len(xy))
        candidate_prior_energies(np.ascontiguousarray(states),
                                 np.ascontiguousarray(r.positions[others]),
                                 *self.model.prior_params(), out)
        return out

    def weigh(self, slot, xy, heights=None, girths=None):
        r, p = self.renderer, self.model.pack
        xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        cost = np.empty(len(xy))
        visible = np.empty(len(xy), dtype=np.int64)
        seeable = np.empty(len(xy), dtype=np.int64)
        if heights is None:
            shapes = np.tile(r.shapes[slot], (len(xy), 1)) if r.active[slot] else \
                r.base.as_array(len(xy))
        else:
            heights = np.asarray(heights, dtype=np.float64).reshape(len(xy))
            shapes = self.shapes(heights, girths)
        if len(self._scratch[0]) < len(xy):
            self._scratch = candidate_scratch(p.dims, len(xy))
        before = numba.get_num_threads()
        threads = before if self.threads is None else \
            max(1, min(int(self.threads), numba.config.NUMBA_NUM_THREADS))
        if threads != before:
            numba.set_num_threads(threads)
        try:
            price_candidates(p.rays, p.ray_xyz, p.basis, p.row_planes, p.centers, p.proj,
                             p.dims, r.positions, r.shapes, r.active, r.bboxes, r.ids, r.depth,
                             r.obs, r.empty, r.weight, r.loss, r.kappa, int(slot), xy,
                             np.ascontiguousarray(shapes), self._without, self._base_cost,
                             *self._scratch, cost, visible, seeable)
        finally:
            if threads != before:
                numba.set_num_threads(before)
        self.visible = visible
        self._seeable = seeable > 0
        return -(cost + self._prior_energy(slot, xy, heights)), 0.0

    def seeable(self):
        """Whether each candidate of the last :meth:`weigh` is nearer than the empty
        scene on some measured pixel: ``False`` inside or behind furniture in every
        view."""
        return self._seeable

    def commit(self, slot, xy, height=None, girth=None):
        r = self.renderer
        xy = np.asarray(xy, dtype=float).reshape(1, 2)
        if girth is None:
            r.propose([slot], xy, [True], new_heights=None if height is None else
                      [float(height)])
        else:  # one move to the new position and shape (the renderer's shapes follow
            # heights alone): the same buffers as taking the person out and back
            r.propose([slot], xy, [True], new_shapes=self.shapes([float(height)],
                                                                 [float(girth)]))
        r.accept()

    def birth_height(self, xy):
        # a point a little below the crown, not the stature itself: the particles
        # carry the model shape's height, which sits below the stature on real bodies
        # (realistic enter/leave, seeds 0-15: pooled MOTA 0.955 born at the stature's
        # rank 3, 0.972 at rank 12), and no more than BIRTH_MAX_DROP below it
        xy = np.asarray(xy, float)[None]
        crown = float(self.model.data_heights(self.obs, xy)[0])
        ranked = float(self.model.data_heights(self.obs, xy, rank=BIRTH_RANK)[0])
        return max(ranked, crown - BIRTH_MAX_DROP)

    def statures(self, xy):
        if self.model.observation_model.stature_sd is None:
            return None
        return self.model.statures(self.obs, xy)

    def remove(self, slot):
        r = self.renderer
        if r.active[slot]:
            r.propose([slot], r.positions[slot:slot + 1], [False])
            r.accept()

    def free_slot(self):
        return self.renderer.free_slot()

    def view_information(self, positions, heights=None, girths=None, slots=None):
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        if slots is None:
            # the frame's renderer is set again by the next begin, so it may be left
            # holding these people
            self.begin(self.obs, positions, heights, girths)
        X = positions if heights is None else np.column_stack([positions, heights])
        return (*renderer_view_information(self.model, self.renderer, X, slots),
                self.model.rig.cameras, self.model.observation_model)

    def unexplained(self) -> np.ndarray:
        """Flat mask of the foreground pixels no tracked person covers."""
        return self.obs.foreground & (self.renderer.ids < 0)

    def birth_candidates(self, max_candidates):
        occ = occupancy_map(self.model.pack, self.obs.raw, self.unexplained(), self.grid,
                            self.cell, self.smoothing)
        peaks = occ.peaks(min_separation=self.min_separation,
                          min_evidence=self.birth_evidence * self.person_evidence)
        r = self.renderer
        people = r.positions[r.active]
        if len(people) and len(peaks):
            d = np.linalg.norm(peaks[:, None] - people[None], axis=2).min(axis=1)
            peaks = peaks[d >= self.min_separation]
        return peaks[:max_candidates]

    def reinitialise(self, rng, n, near):
        occ = occupancy_map(self.model.pack, self.obs.raw, self.obs.foreground, self.grid,
                            self.cell, self.smoothing)
        xs, ys = occ.cell_centers()
        gx, gy = np.meshgrid(xs, ys)
        window = np.hypot(gx - near[0], gy - near[1]) <= self.reinit_radius
        density = np.where(window, occ.evidence, 0.0)
        if density.sum() > 0:
            occ = OccupancyMap(occ.area, occ.cell, density / density.sum(), occ.evidence,
                               0.0)
        return occ.sample(rng, n)
