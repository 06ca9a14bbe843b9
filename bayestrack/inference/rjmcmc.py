"""Reversible-jump MCMC over the number and positions of people (method ``rjmcmc``).

The state of a chain is a variable-size set of ground positions; the target is
``SceneModel.log_posterior`` (count prior, proper box prior, distance prior, depth
likelihood).  Proposals are the move objects of :mod:`bayestrack.inference.moves`
(birth/death from the data-driven occupancy proposal, random walk, relocation,
split/merge of nearby pairs); each is priced by the chain's incremental renderer, so
a proposal re-renders only the region it touches, and stops as soon as it is sure to
be rejected (the uniform draw is made first; see ``SceneRenderer.propose``).  The
chain's loop itself runs in a GIL-free kernel (:mod:`bayestrack.inference.rjmcmc_kernels`),
which enters Python only for the moves whose proposals Python draws.

:class:`RJMCMC` runs ``n_chains`` chains from spawned generators and returns, per
frame, a :class:`FrameResult`: the count posterior P(n = k) of the people in view,
posterior samples of the positions, the best configuration seen (MAP estimate),
acceptance rates per move kind, and ESS / R-hat across chains of the count traces and
permutation-invariant position summaries.  Over a sequence each frame's chains start where the previous frame's
ended, with a shorter burn-in.  Observers (:class:`Observer`) see every recorded draw
and every finished frame.

Registered methods: ``rjmcmc`` (count; track = per-frame MAP estimates linked by
gated Hungarian assignment).
"""
from __future__ import annotations

import math
import threading
import time
from bisect import bisect_right
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numba
import numpy as np

from bayestrack.inference import diagnostics, rjmcmc_kernels
from bayestrack.inference.birth_kernels import (cell_points, fixed_point, given_log_density,
                                                given_point, mixture_log_density,
                                                unexplained_cdf)
from bayestrack.inference.base import FrameEstimate, Linker, Posterior, report_statures
from bayestrack.inference.moves import (BirthDeath, ChainState, DiscSplit, GaussianStep,
                                        HeightProposal, HeightWalk, Move, MoveContext, Proposal,
                                        RandomWalk, Relocate, SplitMerge)
from bayestrack.methods import Method, register
from bayestrack.models import ObservationModel, PersonShape, SceneModel, ScenePrior
from bayestrack.models.observation import Observation
from bayestrack.models.shape import GIRTH_SCALING
from bayestrack.models.spec import COUNTING_MODEL
from bayestrack.inference.samples import align_samples, aligned_covariances
from bayestrack.random import as_generator, frame_generator, spawn
from bayestrack.render.kernels import compute_bboxes, silhouette_pixels
from bayestrack.render.pack import CameraPack
from bayestrack.inference.rjmcmc_kernels import RandomBlock

__all__ = ["COUNTING_PRIOR", "COUNTING_MODEL", "RJMCMC_MODEL", "RJMCMCConfig", "RJMCMC",
           "FrameResult",
           "Observer", "TraceObserver", "FastLogPrior", "DataDrivenProposal", "UnexplainedBirth",
           "scene_model",
           "RJMCMCAdapter", "METHOD"]


#: ``rjmcmc``'s model: the counting methods' (:data:`~bayestrack.models.spec.
#: COUNTING_MODEL`) with a body radius that follows the height below the base
#: shape's (``shape.girth_shorter_only``, :data:`~bayestrack.models.shape.
#: GIRTH_SCALING`).  With the adults' 0.2 m radius at every height, a child's
#: cylinder overhangs the floor beside its narrow body on more pixels than the body
#: explains: at the true positions and statures of the realistic simulator's
#: children (1.1-1.4 m, seed 1, 3 frames) each child's log Bayes factor of presence
#: was -470 to -2470 (+230 to +2400 with the narrower body), and 1.5-1.65 m people
#: -920 to +2310 (+310 to +3330), so the posterior had no one there (recall 0).
#: Only below the base: girth scaling at every height made rjmcmc count arms or
#: stereo noise as further people on the real recordings (oak-topview 12/13 ->
#: 10/13).  Narrower people let two of them stand in one real person, hence the hard
#: core ``prior.hard_core`` = 0.4 m: no two people's axes closer than two of the
#: model's adult bodies side by side (0.2 m cylinders, which do not interpenetrate;
#: real shoulders are about as broad).  At 0.3 m (two torsos' depth) a warm chain kept
#: a second, shorter cylinder (1.0-1.36 m) 0.3-0.4 m from oak-topview's walking person
#: over frames 236-246, explaining a bulge beside the shoulders (a bag or an arm, about
#: 0.2 x 0.3 m at 1.45 m): at frame 244, with the person at their best one-person
#: state and a second one anywhere on a 3 cm grid, two people are 800 nats above one
#: with the pair 0.31 m apart, and 48 below once no pair is closer than 0.4 m.
#: ``count --method rjmcmc --frames 200:300`` is then right on 0.94 of the 79 frames
#: at least 5 from a labelled change (0.86 at 0.3 m; seed 1: 0.94, 0.82 at 0.3 m,
#: which also split 243 and 257-259); the realistic simulator's
#: crowds (``crowd=True``: neighbours 0.45-0.6 m apart, 0.465 m the closest measured)
#: keep their exact count (7-12 people in 8.6 m^2, seeds 1-6, 90 frames: 85 right, 84
#: at 0.3 m; one seed's 10 people are 8-9 either way).  The bulge of frames 232-235 is
#: larger: two people stay 1290 nats above one at 0.4 m and 340 at 0.45 m (frame 235),
#: so no hard core the crowds allow removes it.  A core of k (r_i + r_j) on the pair's
#: own girth-scaled radii is weaker where it matters: the second cylinder is a short,
#: narrow one, and with k = 1.125 (adults 0.45 m) two still lead by 340 (frame 244)
#: and 1850 nats (235).  The price: people closer than 0.4 m (one behind the other in a
#: queue, a child held by the hand) count as one.
#:
#: What lets the bulge of 231-235 pass for a person is the likelihood's noise: a
#: foreground pixel's stereo noise is taken at the floor's depth behind it (``b z^2``,
#: z = 2.75 m: 0.125 m) and not at the person's surface it reads (z = 1.0-1.3 m:
#: 0.02-0.03 m), so the short cylinder's top disc, 0.25-0.3 m below the flat bulge,
#: fits it within 2 sd, and its head and disc both explain a bulge where a real
#: person's head stands 0.2-0.3 m above the shoulders.  With the noise at the reading
#: (``observation.noise_at_reading``) two people lead one by 1940, -30 (another pair),
#: -115, -620 and -840 nats on 231-235 (4010, 3070, 1660, 540 and 420 without; each
#: hypothesis refined from the chains' states, the pair on the 0.4 m core) and
#: ``count --frames 200:300`` is right on 82 of the 83 frames (78 without; seeds 0, 1
#: and 2 alike; 231 still two), hence ``observation.noise_at_reading`` here.  It
#: waited on the sampler: on the realistic crowds (seeds 1-6, 10-12 and 8-10 people,
#: 6 frames each, 3 chain seeds) it took the exact count from 205 to 199 of 216 frames
#: (206 to 197 in an earlier session), chains stuck without a child beside an adult
#: (at 12 people, seed 1, frame 5, a 1.15 m child 0.46 m from an adult, worth +930
#: nats, that two of four chains never bore again): the height proposal's data part
#: was centred on the plan-view top alone, 1.40 m there (the adult's).  With a share
#: of it on the cells' own tops (``engine.height_local_share`` 0.5,
#: :class:`~bayestrack.inference.moves.HeightProposal`) the same crowds give 209 of
#: 216 with the noise at the reading and 211 without, against 205 for the earlier
#: defaults (same run, same recordings and chain seeds; the frames still lost, 1-2 a
#: seed and chain, are mostly chains that lose a child and find them again slowly, at
#: the area's edge too, in every variant); held-out crowds (seeds 7-9, 8-12 people,
#: 54 frames) 53 either way, and the plain realistic sims (3-8 people, seeds 1-3, 30
#: frames) all right either way.  Since the fitted foreground margin is the
#: sensor's (:func:`~bayestrack.models.noise_fit.blob_readings`; oak-topview's was
#: 0.56 m, its walkers) the bulge's body below 1 m is foreground, and 232-237 are two
#: people again with the setting as without it (seeds 0-2 of the test's short budget,
#: 232-250: 6, 2 and 1 frames wrong with it, 5, 3 and 4 without).
RJMCMC_MODEL = {**COUNTING_MODEL, "shape.girth_scaling": GIRTH_SCALING,
                "shape.girth_shorter_only": True, "prior.hard_core": 0.4,
                "observation.noise_at_reading": True}

#: The scene prior of the counting methods (see
#: :data:`~bayestrack.models.spec.COUNTING_MODEL` for why beta = 1).
COUNTING_PRIOR = ScenePrior(beta=COUNTING_MODEL["prior.beta"])


class FastLogPrior:
    """``SceneModel.log_prior`` for the sampler's hot loop: the same density (tested
    against it to 1e-9), the energy from the one prior-energy kernel
    (:func:`~bayestrack.models.priors.scene_prior_energy`) and the per-count terms
    tabulated, instead of ~50 us of numpy calls per proposal.  Takes (n, 2)
    positions or (n, 3) states with heights (then with the height prior).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The model whose prior is computed.
    capacity : int, optional
        Most people (default ``prior.max_people``).
    """

    def __init__(self, model: SceneModel, capacity: int | None = None):
        p, a = model.prior, model.area
        scale = model.observation_model.energy_scale
        self._params = model.prior_params()
        cap = max(capacity or p.max_people, p.max_people)
        norm = p.log_position_normaliser(a, scale)
        self._per_count = np.array([p.log_count_prior(n) - n * norm for n in range(cap + 1)])

    def kernel_args(self) -> tuple:
        """The per-count terms and the energy kernel's parameters: this density for
        jitted code (:func:`~bayestrack.inference.rjmcmc_kernels.fast_log_prior`)."""
        return (self._per_count, *self._params)

    def __call__(self, X) -> float:
        X = np.ascontiguousarray(X, dtype=np.float64)
        heights = X.ndim == 2 and X.shape[1] == 3
        if not heights:
            X = X.reshape(-1, 2)
        return float(rjmcmc_kernels.fast_log_prior(X, len(X), self._per_count, *self._params))


class DataDrivenProposal:
    """The birth proposal, a mixture of three parts:

    - with weight ``peak_weight``, Gaussian bumps of ``peak_sd`` metres at the
      occupancy peaks (:meth:`OccupancyMap.peaks`), one chosen uniformly: a new person
      lands within a few centimetres of a person-sized blob of foreground often
      enough to be accepted (the occupancy map alone spreads each person over half a
      metre, so that under a fifth of its draws landed near anyone); peaks down to
      ``peak_evidence`` of the strongest, ``peak_separation`` metres apart;
    - an :class:`~bayestrack.models.OccupancyMap` (data-driven, already mixed with a
      uniform density over the area), which also covers people the peaks miss;
    - with weight ``prior_weight``, the per-person box prior itself (uniform in the
      area, Gaussian tails of precision ``2 a`` outside it, ``a`` = alpha / energy
      scale): positive wherever the target is, so a person who wandered just outside
      the area -- where the occupancy map is zero and a death's reverse birth would
      be impossible -- can still die.

    The mixture is fixed for a frame (it depends on the data, never on a chain's
    state), so births and deaths keep their simple ratio.  Cell draws use a CDF
    computed once (``OccupancyMap.sample`` rebuilds it on every call).

    Parameters
    ----------
    occupancy : bayestrack.models.OccupancyMap
        The frame's occupancy.
    box_precision : float
        Precision of the box prior's tails.
    prior_weight, peak_weight : float, optional
        Weights of the prior and peak parts.
    peak_sd, peak_separation : float, optional
        Bumps' spread and least separation, metres.
    peak_evidence : float, optional
        Weakest peak relative to the strongest.
    """

    def __init__(self, occupancy, box_precision: float, prior_weight: float = 0.05,
                 peak_weight: float = 0.5, peak_sd: float = 0.05,
                 peak_separation: float = 0.3, peak_evidence: float = 0.03):
        if not (0 <= prior_weight and 0 <= peak_weight and prior_weight + peak_weight < 1):
            raise ValueError("DataDrivenProposal weights must be non-negative and sum below 1")
        if not peak_sd > 0:
            raise ValueError("DataDrivenProposal.peak_sd must be positive")
        self.occupancy = occupancy
        self.prior_weight = float(prior_weight)
        self.peak_sd = float(peak_sd)
        # Peaks down to 3 % of the strongest and closer than people stand: a peak
        # too many costs a little proposal mass, a person without one is born rarely.
        peaks = occupancy.peaks(min_separation=peak_separation,
                                min_evidence=peak_evidence * float(occupancy.evidence.max()))
        self._peaks = np.ascontiguousarray(peaks, dtype=np.float64).reshape(-1, 2)
        self.peak_weight = float(peak_weight) if len(self._peaks) else 0.0
        self._cdf = np.cumsum(occupancy.density.ravel())
        self._cdf /= self._cdf[-1]
        a = self.area = occupancy.area
        self._a = float(box_precision)
        tail = np.sqrt(np.pi / self._a)
        self._sides = [(a.xmin, a.xmax), (a.ymin, a.ymax)]
        self._log_z = float(np.log((a.xmax - a.xmin + tail) * (a.ymax - a.ymin + tail)))
        self._sides_array = np.array(self._sides, dtype=np.float64)
        with np.errstate(divide="ignore"):
            # log of the occupancy part of the mixture per m^2 in each cell (-inf where
            # empty), and of one peak's share
            self._log_cells = np.log(1.0 - self.prior_weight - self.peak_weight) + np.log(
                occupancy.density / occupancy.cell ** 2)
            self._log_peak = float(np.log(self.peak_weight / max(len(self._peaks), 1)))
            self._log_prior_weight = float(np.log(self.prior_weight))

    def _sample_occupancy(self, rng, n):
        occ = self.occupancy
        return cell_points(rng.random((n, 3)), self._cdf, occ.area.xmin, occ.area.ymin,
                            occ.cell, occ.shape[1])

    def _sample_prior(self, rng, n):
        out = np.empty((n, 2))
        half = np.sqrt(np.pi / self._a) / 2
        for d, (lo, hi) in enumerate(self._sides):
            w = hi - lo
            u = rng.random(n) * (w + 2 * half)
            s = np.abs(rng.standard_normal(n)) / np.sqrt(2 * self._a)
            out[:, d] = np.where(u < w, lo + u, np.where(u < w + half, lo - s, hi + s))
        return out

    def _sample_peaks(self, rng, n):
        if n == 1:  # rng.integers(k) draws what rng.integers(k, size=1) does, 5x faster
            i = rng.integers(len(self._peaks))
            pick = self._peaks[i:i + 1]
        else:
            pick = self._peaks[rng.integers(len(self._peaks), size=n)]
        return pick + self.peak_sd * rng.standard_normal((n, 2))

    def sample(self, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        if n == 1:
            # every birth and relocation: the chain kernel's draw (the same mixture as
            # below, from four uniforms and two normals)
            out = np.empty((1, 2))
            fixed_point(rng.random(4), rng.standard_normal(2), *self.point_args(), out[0])
            return out
        part = rng.random(n)
        out = self._sample_occupancy(rng, n)
        prior = part < self.prior_weight
        if prior.any():
            out[prior] = self._sample_prior(rng, int(prior.sum()))
        peak = (part >= self.prior_weight) & (part < self.prior_weight + self.peak_weight)
        if peak.any():
            out[peak] = self._sample_peaks(rng, int(peak.sum()))
        return out

    def log_density(self, xy: np.ndarray) -> np.ndarray:
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        return mixture_log_density(xy, *self.density_args())

    def point_args(self) -> tuple:
        """The arguments between the draws and ``out`` of
        :func:`~bayestrack.inference.birth_kernels.fixed_point`, this mixture's
        sampler."""
        occ = self.occupancy
        return (self._cdf, float(occ.area.xmin), float(occ.area.ymin), float(occ.cell),
                int(occ.shape[1]), self.prior_weight, self.peak_weight, self._peaks,
                self.peak_sd, self._sides_array, self._a)

    def density_args(self) -> tuple:
        """The arguments after ``xy`` of :func:`~bayestrack.inference.birth_kernels.
        mixture_log_density`, this mixture's density (for kernels that add to it, see
        :class:`UnexplainedBirth`)."""
        return (self._log_cells, float(self.area.xmin), float(self.area.ymin),
                float(self.occupancy.cell), self._peaks, self._log_peak, self.peak_sd,
                self._sides_array, self._a, self._log_z, self._log_prior_weight)

    def peaks(self, *args, **kwargs) -> np.ndarray:
        return self.occupancy.peaks(*args, **kwargs)


class UnexplainedBirth:
    """The birth proposal given the people already there (issue 13, part 4): with
    weight ``weight``, a point of the foreground nobody explains, else the
    frame's fixed :class:`DataDrivenProposal` ``fixed``.

    The foreground's back-projected points (the occupancy map's evidence, moved to
    where a person's axis would be) are explained when their cell lies within
    ``radius`` of a person of the state; a new person is drawn from a cell of the
    rest by its evidence to the power ``sharpness``, uniformly within the cell.  A person
    missed next to others or at the area's edge, whose blob the fixed part shares
    with everyone found already, is then proposed at its own foreground most of the
    time (as map's add/remove scheme adds people at the unexplained foreground).

    The density depends on the state, so each move evaluates it given the people
    the move leaves untouched (:meth:`given`): a birth from x draws from
    ``q(. | x)``, and its reverse death of that person prices ``q(u | x)`` from the
    remaining people -- the same function, hence the simple ratios of
    :class:`~bayestrack.inference.moves.BirthDeath` and
    :class:`~bayestrack.inference.moves.Relocate` hold.  Being explained is judged
    on the ground (distance to a person), not from the rendering's pixel owners,
    because the reverse death must evaluate ``q`` for the state without the person,
    which a rendering gives only after that person is taken out; on the ground it is
    a pass over the grid's cells (a few microseconds).  Where nothing is left
    unexplained the proposal is ``fixed`` alone.

    Parameters
    ----------
    fixed : DataDrivenProposal
        The frame's fixed proposal.
    weight : float, optional
        Weight of the unexplained part, in [0, 1).
    radius : float, optional
        Explained radius, metres.
    sharpness : float, optional
        Exponent of the cells' evidence.
    """

    def __init__(self, fixed: DataDrivenProposal, weight: float = 0.5, radius: float = 0.3,
                 sharpness: float = 4.0):
        if not 0 <= weight < 1:
            raise ValueError("UnexplainedBirth.weight must be in [0, 1)")
        if not sharpness > 0:
            raise ValueError("UnexplainedBirth.sharpness must be positive")
        occ = fixed.occupancy
        self.fixed = fixed
        self.weight = float(weight)
        self.radius = float(radius)
        self.area = occ.area
        # A birth is accepted within about 5 cm and 0.1 m of height of where the
        # person's cylinder fits (measured on the realistic simulator): the smoothed
        # evidence to a power concentrates the draws on each blob's middle cells.
        ev = occ.evidence / max(float(occ.evidence.max()), 1e-300)
        self._counts = np.ascontiguousarray(ev ** sharpness, dtype=np.float64)
        self._log_cell_area = 2.0 * math.log(occ.cell)
        self._log_keep = float(np.log1p(-self.weight))
        # The proposal given each set of people asked for lately, keyed by their
        # positions' bytes.  A chain near the mode rejects almost every move, so its
        # births, deaths and relocations ask again and again for the same few sets
        # (everyone, everyone but one), and the grid pass (~100 us) was most of a
        # move's Python.  A key is the positions themselves, so a hit is the very
        # density the move's ratio would have computed: nothing to invalidate.
        self._given: dict[bytes, _GivenPeople] = {}

    #: most conditioned proposals kept (each holds a CDF over the grid)
    GIVEN_CACHE = 256

    def given(self, people: np.ndarray) -> "_GivenPeople":
        """The proposal given the people ``people`` (n, 2) (or (n, 3) states)."""
        people = np.asarray(people, dtype=np.float64)
        people = np.ascontiguousarray(people[:, :2] if people.ndim == 2
                                      else people.reshape(-1, 2))
        key = people.tobytes()
        hit = self._given.get(key)
        if hit is None:
            if len(self._given) >= self.GIVEN_CACHE:
                self._given.clear()
            hit = self._given[key] = _GivenPeople(self, people)
        return hit

    def kernel_args(self) -> tuple:
        """This proposal for jitted code: the evidence's cell weights, the grid's corner
        and cell, the explained radius, the weight, log(1 - weight), the log of a cell's
        area, the grid's cells per row and rows, the fixed part's
        :meth:`DataDrivenProposal.density_args`, then its cells' CDF, prior and peak
        weights (for :func:`~bayestrack.inference.birth_kernels.fixed_point`; the chain
        kernel draws births and relocations, and prices a death's
        reverse birth with them, by :func:`~bayestrack.inference.birth_kernels.
        unexplained_cdf` and :func:`~bayestrack.inference.birth_kernels.
        given_log_density`, as :meth:`given` does)."""
        occ = self.fixed.occupancy
        ny, nx = self._counts.shape
        f = self.fixed
        return (self._counts, float(occ.area.xmin), float(occ.area.ymin), float(occ.cell),
                self.radius, self.weight, self._log_keep, self._log_cell_area, nx, ny,
                *f.density_args(), f._cdf, f.prior_weight, f.peak_weight)

    # the state-free interface (initial states, peaks): the fixed part
    def sample(self, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        return self.fixed.sample(rng, n)

    def log_density(self, xy: np.ndarray) -> np.ndarray:
        return self.fixed.log_density(xy)

    def peaks(self, *args, **kwargs) -> np.ndarray:
        return self.fixed.peaks(*args, **kwargs)

    @property
    def _peaks(self):
        return self.fixed._peaks


class _GivenPeople:
    """:class:`UnexplainedBirth` given a set of people (see there)."""

    def __init__(self, parent: UnexplainedBirth, people: np.ndarray):
        self.parent = parent
        occ = parent.fixed.occupancy
        self._xmin, self._ymin, self._cell = occ.area.xmin, occ.area.ymin, occ.cell
        self._nx = occ.shape[1]
        self.cdf = np.zeros(parent._counts.size)
        self.total = unexplained_cdf(parent._counts, self._xmin, self._ymin, self._cell,
                                     people, parent.radius, self.cdf) \
            if parent.weight > 0 else 0.0
        self.weight = parent.weight if self.total > 0 else 0.0
        self._unit_cdf = None
        if self.weight > 0:
            self._unit_cdf = self.cdf / self.total
        # given_point's arguments between the draws and out (the grid's, then the fixed
        # part's cdf, weights, peaks and box)
        fixed = parent.fixed.point_args()
        self._point = (self.cdf if self._unit_cdf is None else self._unit_cdf, self.weight,
                       *fixed[1:5], fixed[0], *fixed[5:])
        # the density's arguments after the points (the chain kernel's deaths call the
        # same function on their own pass over the grid, UnexplainedBirth.kernel_args)
        self._args = (self.cdf, self.total, self.weight, parent._log_keep,
                      parent._log_cell_area, self._nx, self.cdf.size // self._nx,
                      float(self._xmin), float(self._ymin), float(self._cell),
                      *parent.fixed.density_args())

    def sample(self, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        if n == 1:  # every birth and relocation: the chain kernel's draw
            out = np.empty((1, 2))
            given_point(rng.random(8), rng.standard_normal(2), *self._point, out[0])
            return out
        out = self.parent.fixed.sample(rng, n)
        if self.weight > 0:
            pick = rng.random(n) < self.weight
            if pick.any():
                out[pick] = cell_points(rng.random((int(pick.sum()), 3)), self._unit_cdf,
                                         self._xmin, self._ymin, self._cell, self._nx)
        return out

    def log_density(self, xy: np.ndarray) -> np.ndarray:
        """log of ``(1 - w) q_fixed(xy) + w mass(cell) / (total cell_area)``, ``w`` the
        weight and ``mass(cell)`` the unexplained evidence of the cell of ``xy`` (0
        outside the grid)."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        # one or two points per move: one jitted call (numba and numpy dispatch were
        # ~100 us of a birth's or death's Python)
        return given_log_density(xy, *self._args)


@dataclass(frozen=True)
class RJMCMCConfig:
    """Settings of the reversible-jump sampler.

    Chain length is counted in proposals per chain: ``burn_in`` on the first frame
    (``warm_burn_in`` on later frames, which start from the previous frame's state),
    then ``n_draws`` recorded draws ``thin`` proposals apart.  The move weights are
    the probabilities of choosing each move family.  ``walk_sd`` (m) is the random
    walk's step, ``split_radius`` (m) the largest half-distance of a split pair
    (pairs closer than twice it can merge), ``occupancy_cell`` / ``occupancy_uniform``
    the birth proposal's cell size and uniform share (see
    :func:`~bayestrack.models.occupancy_map`), ``prior_proposal`` its share drawn from
    the box prior, ``peak_proposal`` its share of bumps of ``peak_sd`` metres at the
    occupancy peaks (see :class:`DataDrivenProposal`); ``unexplained_proposal`` is the
    share of births and relocations drawn from the foreground the other people of
    the state leave unexplained (farther than ``unexplained_radius`` metres from
    them, see :class:`UnexplainedBirth`).  A person counts (in
    :attr:`FrameResult.count_probs`) when they stand inside the area and the cameras
    see at least ``min_seen_pixels`` measured pixels of them, and some camera at least
    ``min_seen_fraction`` of what it would see of them with nobody in front (a
    cylinder almost hidden behind a real person, explaining only the sliver of that
    person's arm the real person's cylinder misses, is not a person in view; nor,
    then, is a real person hidden for four fifths in every camera), and some camera's
    image (the same or another) holds at least ``min_in_image_fraction`` of the
    person's silhouette as it would be drawn on an unbounded image (a person half out
    of every view, of whom the cameras show the legs, is not one a viewer of the
    recording counts as in view; one the first camera frames but shows hidden behind
    someone, and a second shows cut by its border, is).  0.65 of it, not half:
    a camera looking down shows a person entering at its border legs first and head
    last (the head is nearer the camera, so drawn farther from the image's nadir),
    and oak-topview's labels count a walker once their head and shoulders are in the
    image.  With 0.5 its walkers' legs and hips, up to 0.9 m, counted 6-9 frames
    before the labelled entries and after the exits; ``count --method rjmcmc`` on the
    full recording (frames more than 5 from a labelled change) is right on 484, 481
    and 481 of 503 with chain seeds 0-2 (0.962, 0.956, 0.956) against 478, 476 and
    479 with 0.5, frames with P(mode) >= 0.9 right 0.987 against 0.975 (seed 0).  The
    realistic simulator's people stay where its cameras frame them: the same counts,
    frame for frame, on the entering-and-leaving and crowded recordings (seeds 0-11,
    600 frames).
    ``link_gate``
    (metres) is the gate of the ``rjmcmc`` method's linking of frames into tracks.

    With ``heights`` each person's height is part of the state (issue 19): births
    and relocations draw it from the plan-view height of the foreground at the new
    position (``N(top, height_proposal_sd)`` with weight ``height_data_weight``, the
    prior above the top where no camera sees above it, a share ``height_local_share``
    of that weight on the own tops of the cells within a head's reach, else the height
    prior, see :class:`~bayestrack.inference.moves.HeightProposal`), and
    ``height_walk`` is the weight of the height random walk of ``height_sd`` metres.
    Heights are used only with the model's own log prior (a custom ``log_prior``
    given to :class:`RJMCMC` takes positions).

    With ``warm_start`` (the default) the ``rjmcmc`` method continues each frame's
    chains from the previous frame's states; without, every frame starts cold
    (``burn_in``) from generators of the run's seed and the frame alone
    (:func:`~bayestrack.random.frame_generator`), so that the frames of a long
    recording can be split among Dask workers (``--workers``) and still give the
    serial table.

    Parameters
    ----------
    n_chains : int, optional
        Chains.
    burn_in, warm_burn_in, n_draws, thin : int, optional
        Chain length, in proposals per chain.
    birth_death, walk, relocate, split_merge, height_walk : float, optional
        Move weights.
    walk_sd, split_radius, height_sd : float, optional
        Move sizes, metres.
    occupancy_cell, occupancy_uniform : float, optional
        The birth proposal's cell (m) and uniform share.
    prior_proposal, peak_proposal, unexplained_proposal : float, optional
        Shares of the birth proposal's parts.
    peak_sd, unexplained_radius : float, optional
        Bumps' spread and the explained radius, metres.
    min_seen_pixels : int, optional
        Least measured pixels of a counted person.
    min_seen_fraction : float, optional
        Least visible share of a counted person.
    min_in_image_fraction : float, optional
        Least share of a counted person's silhouette inside the image.
    link_gate : float, optional
        The linking gate, metres.
    heights : bool, optional
        Heights in the state.
    height_proposal_sd, height_data_weight, height_local_share : float, optional
        The height proposal (:class:`~bayestrack.inference.moves.HeightProposal`).
    warm_start : bool, optional
        Continue each frame's chains from the previous frame's states.
    """

    n_chains: int = 4
    burn_in: int = 2000
    warm_burn_in: int = 500
    n_draws: int = 200
    thin: int = 10
    birth_death: float = 0.3
    walk: float = 0.4
    relocate: float = 0.15
    split_merge: float = 0.15
    walk_sd: float = 0.08
    split_radius: float = 0.4
    occupancy_cell: float = 0.1
    occupancy_uniform: float = 0.1
    prior_proposal: float = 0.05
    peak_proposal: float = 0.5
    peak_sd: float = 0.05
    unexplained_proposal: float = 0.5
    unexplained_radius: float = 0.3
    min_seen_pixels: int = 20
    min_seen_fraction: float = 0.2
    min_in_image_fraction: float = 0.65
    link_gate: float = 0.75
    heights: bool = True
    height_walk: float = 0.1
    height_sd: float = 0.03
    height_proposal_sd: float = 0.1
    height_data_weight: float = 0.8
    height_local_share: float = 0.5
    warm_start: bool = True

    def __post_init__(self):
        for name in ("n_chains", "n_draws", "thin"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"RJMCMCConfig.{name} must be at least 1")
        if self.burn_in < 0 or self.warm_burn_in < 0:
            raise ValueError("RJMCMCConfig burn-in lengths must be non-negative")
        if min(self.birth_death, self.walk, self.relocate, self.split_merge) < 0:
            raise ValueError("RJMCMCConfig move weights must be non-negative")
        if not (self.prior_proposal >= 0 and self.peak_proposal >= 0
                and self.prior_proposal + self.peak_proposal < 1):
            raise ValueError("RJMCMCConfig.prior_proposal and peak_proposal must be "
                             "non-negative and sum below 1")
        if not self.peak_sd > 0:
            raise ValueError("RJMCMCConfig.peak_sd must be positive")
        if not 0 <= self.unexplained_proposal < 1 or not self.unexplained_radius > 0:
            raise ValueError("RJMCMCConfig.unexplained_proposal must be in [0, 1) and "
                             "unexplained_radius positive")
        if self.height_walk < 0 or not self.height_sd > 0 or not self.height_proposal_sd > 0 \
                or not 0 <= self.height_data_weight < 1 or not 0 <= self.height_local_share <= 1:
            raise ValueError("RJMCMCConfig height settings: height_walk >= 0, sds > 0, "
                             "height_data_weight in [0, 1), height_local_share in [0, 1]")
        if self.min_seen_pixels < 0 or not 0 <= self.min_seen_fraction <= 1 \
                or not 0 <= self.min_in_image_fraction <= 1:
            raise ValueError("RJMCMCConfig.min_seen_pixels must be non-negative and "
                             "min_seen_fraction, min_in_image_fraction in [0, 1]")

    def moves(self) -> list[tuple[Move, float]]:
        """The default move families with their weights."""
        moves = [(BirthDeath(), self.birth_death),
                 (RandomWalk(GaussianStep(self.walk_sd)), self.walk),
                 (Relocate(), self.relocate),
                 (SplitMerge(DiscSplit(self.split_radius)), self.split_merge)]
        if self.heights:
            moves.append((HeightWalk(self.height_sd), self.height_walk))
        return moves


def _unbounded_views(cameras, level: int = 2) -> CameraPack:
    """Each camera at pyramid ``level`` on an image three times as wide and high, the
    real one in its middle, without lens distortion: where the silhouette of a person
    cut by an image's border would fall.

    Parameters
    ----------
    cameras : sequence of bayestrack.geometry.Camera
        The cameras.
    level : int, optional
        The pyramid level (each halves the resolution).

    Returns
    -------
    bayestrack.render.CameraPack
        The views, packed for :func:`~bayestrack.render.render_depth`.
    """
    views = []
    for cam in cameras:
        small = cam.pyramid_level(level)
        K = small.K.copy()
        K[0, 2] += small.width
        K[1, 2] += small.height
        views.append(replace(small, width=3 * small.width, height=3 * small.height, K=K,
                             dist=np.zeros(5)))
    return CameraPack(views)


class _InImageShares:
    """The share of a person's silhouette, alone, inside each camera's image, counted on
    :func:`_unbounded_views` (at a quarter of the resolution: a share, not a pixel
    count) by the renderer's own ray tests over the person's box alone
    (:func:`~bayestrack.render.kernels.silhouette_pixels`, once over the whole view and
    once over its middle), not by rendering the views."""

    def __init__(self, cameras):
        self.pack = p = _unbounded_views(cameras)
        self.everywhere = np.ones(p.n_pixels)
        self.middle = np.zeros(p.n_pixels)
        for image in p.split(self.middle):
            h, w = image.shape[0] // 3, image.shape[1] // 3
            image[h:2 * h, w:2 * w] = 1.0

    def __call__(self, position: np.ndarray, shape: np.ndarray) -> np.ndarray:
        p = self.pack
        position = np.ascontiguousarray(position, dtype=np.float64).reshape(1, 2)
        shape = np.ascontiguousarray(shape, dtype=np.float64).reshape(1, 3)
        # buffers of this call: chains on several threads ask at once
        box = np.empty((len(p), 1, 4), dtype=np.int64)
        every, inside = np.empty(len(p), dtype=np.int64), np.empty(len(p), dtype=np.int64)
        compute_bboxes(p.proj, p.dims, position, shape, np.ones(1, dtype=np.bool_), box)
        for mask, out in ((self.everywhere, every), (self.middle, inside)):
            silhouette_pixels(p.ray_xyz, p.basis, p.row_planes, p.centers, p.dims, position,
                              shape, box, mask, 0, out)
        return np.where(every > 0, inside / np.maximum(every, 1), 0.0)


class Observer:
    """Callbacks of the sampler (STYLE item 8); override what you need."""

    def on_draw(self, frame: int, chain: int, draw: int, n: int, log_posterior: float,
                positions: np.ndarray) -> None:
        """After every recorded draw: told once a frame's chains have ended (they may
        run on several threads), chain after chain and draw after draw, before
        :meth:`on_frame`."""

    def on_frame(self, result: "FrameResult") -> None:
        """After every frame."""


@dataclass
class TraceObserver(Observer):
    """Collects per-frame count traces, acceptance rates and R-hat for plots.

    Parameters
    ----------
    counts : dict of int to numpy.ndarray, optional
        Per frame, the count trace.
    acceptance : dict of int to dict, optional
        Per frame, the acceptance rates.
    rhat : dict of int to dict, optional
        Per frame, R-hat.
    seconds : dict of int to float, optional
        Per frame, wall time.
    """

    counts: dict[int, np.ndarray] = field(default_factory=dict)
    acceptance: dict[int, dict[str, float]] = field(default_factory=dict)
    rhat: dict[int, dict[str, float]] = field(default_factory=dict)
    seconds: dict[int, float] = field(default_factory=dict)

    def on_frame(self, result):
        self.counts[result.frame] = result.traces["n_seen"]
        self.acceptance[result.frame] = dict(result.acceptance)
        self.rhat[result.frame] = dict(result.rhat)
        self.seconds[result.frame] = result.seconds


@dataclass
class FrameResult:
    """The posterior of one frame.

    ``count_probs[k]`` is the posterior probability that k people stand inside the
    area where the cameras see them (what ``gt_counts.csv`` counts), length
    ``max_people + 1``.  Both conditions matter: the box prior lets the state hold
    people just outside the area, and where no camera looks (out of view, behind
    someone) a person costs only the prior, so the posterior keeps a share of
    hidden people there -- about the count prior's rate times the unseen share of
    the area -- which says nothing about the people in view; ``samples``
    the recorded configurations of every chain (chain-major, ``sample_chain`` gives
    each one's chain); ``map_positions`` the highest-posterior configuration any chain
    visited, ``map_seen`` which of its people are inside the area and seen; ``traces``
    (n_chains, n_draws) arrays: ``n`` (all people of the state),
    ``n_inside`` (those inside the area), ``n_seen`` (those of them the cameras see:
    what ``count_probs`` counts), ``log_posterior`` and
    ``x_mean`` / ``y_mean`` (mean position of the people present, permutation
    invariant; NaN-free: 0 when nobody is there); ``rhat`` / ``ess`` those traces'
    rank-normalised split R-hat and bulk ESS; ``acceptance`` the accepted fraction per
    move kind and ``proposals`` the number proposed per kind.

    Parameters
    ----------
    frame : int
        The frame.
    count_probs : numpy.ndarray, shape (max_people + 1,)
        The count posterior.
    samples : list of numpy.ndarray
        Recorded configurations.
    sample_chain : numpy.ndarray
        The chain of each.
    map_positions : numpy.ndarray, shape (n, 2)
        The best configuration visited.
    map_seen : numpy.ndarray of bool, shape (n,)
        Its people inside and seen.
    map_log_posterior : float
        Its log posterior.
    traces : dict of str to numpy.ndarray
        Traces (n_chains, n_draws).
    rhat, ess : dict of str to float
        Their diagnostics.
    acceptance : dict of str to float
        Accepted fraction per move kind.
    proposals : dict of str to int
        Proposals per move kind.
    seconds : float
        Wall time.
    """

    frame: int
    count_probs: np.ndarray
    samples: list[np.ndarray]
    sample_chain: np.ndarray
    map_positions: np.ndarray
    map_seen: np.ndarray
    map_log_posterior: float
    traces: dict[str, np.ndarray]
    rhat: dict[str, float]
    ess: dict[str, float]
    acceptance: dict[str, float]
    proposals: dict[str, int]
    seconds: float

    @property
    def mode(self) -> int:
        """The most probable count."""
        return int(np.argmax(self.count_probs))

    def position_samples(self, n: int | None = None) -> list[np.ndarray]:
        """The recorded configurations with ``n`` people in all (default: as many as
        the MAP estimate)."""
        n = len(self.map_positions) if n is None else n
        return [s for s in self.samples if len(s) == n]

    def to_inference_data(self):
        """The traces as ``arviz.InferenceData`` (ImportError without ArviZ)."""
        return diagnostics.to_inference_data(self.traces)


@dataclass
class _ChainRun:
    """What one chain of a frame leaves (:meth:`RJMCMC._run_chain`), merged with the
    other chains' in chain order: proposals tried and accepted per kind, the recorded
    draws with their log posteriors and counts seen, its best state and its last."""

    tried: dict[str, int]
    taken: dict[str, int]
    log_post: np.ndarray
    n_seen: np.ndarray
    draws: list[np.ndarray] = field(default_factory=list)
    best_lp: float = -np.inf
    best_x: np.ndarray | None = None
    state: np.ndarray | None = None


class _KernelLoop:
    """One chain's side of :func:`~bayestrack.inference.rjmcmc_kernels.chain_steps`:
    the renderer's arrays and the sampler's settings as its arguments, the random
    block, the counts of the moves it draws, the chain's cost, log prior and best state
    (``state_f``, ``state_i``, ``best``, see there) and the proposal Python drew for it
    to test (``pending``: its kind).

    The kernel prices with :class:`FastLogPrior` and the body family
    :class:`~bayestrack.models.PersonShape`; with any other log prior or family (the
    exact tests' lattice priors) every move is drawn and tested by its own
    :meth:`~bayestrack.inference.moves.Move.propose`, as is a move that overrides it,
    and the kernel only chooses the moves.  The kernel draws the births and deaths of
    a :class:`~bayestrack.inference.moves.BirthDeath` and the jumps of a
    :class:`~bayestrack.inference.moves.Relocate` where the frame's birth proposal
    ``birth`` and height proposal ``heights`` have kernel forms (:func:`_birth_forms`);
    without them (the default ``None``) Python draws them."""

    def __init__(self, sampler: "RJMCMC", r, rng: np.random.Generator, d: int,
                 log_prior: float, birth=None, heights: HeightProposal | None = None):
        fast = type(sampler.log_prior) is FastLogPrior and type(r.base) is PersonShape
        forms = _birth_forms(birth, heights, sampler.heights) if fast else None
        coded = [rjmcmc_kernels.move_code(m, sampler.heights, forms is not None) if fast
                 else (rjmcmc_kernels.PYTHON, ()) for m in sampler.moves]
        self.codes = np.array([c for c, _ in coded], dtype=np.int64)
        settings = np.zeros((len(coded), 4))
        for j, (_, values) in enumerate(coded):
            settings[j, :len(values)] = values
        #: per move: whether the kernel tests the proposals Python draws for it
        self.priced = [fast and type(m).propose is Move.propose for m in sampler.moves]
        self.block = b = RandomBlock(rng)
        n = len(sampler.moves)
        self.tried = np.zeros((n, 2), dtype=np.int64)  # per move and sub-move
        self.taken = np.zeros((n, 2), dtype=np.int64)
        self.state_f = np.array([r.cost, log_prior, -np.inf, r.empty_cost])
        self.state_i = np.zeros(3, dtype=np.int64)
        self.state_i[1] = 1  # the first draw counts the people seen
        self.best = np.zeros((r.capacity, d))
        self.pending: str | None = None
        p = r.pack
        prior = sampler.log_prior.kernel_args() if fast else (np.zeros(1), np.zeros(9),
                                                              np.zeros(9))
        sp = rjmcmc_kernels.shape_params(r.base if fast else PersonShape())
        self._head = (p.ray_xyz, p.basis, p.row_planes, p.centers, p.proj, p.dims,
                      r.positions, r.shapes, r.active, r.bboxes, r.obs, r.empty, r.weight,
                      r.loss, r.kappa, r.depth, r.ids, r._pcost, r._row_sums, r._new_bboxes,
                      r._regions, r._row_ranges, r._scratch_depth, r._scratch_ids,
                      r._scratch_pcost, r._drawn_rows)
        self._tail = (np.array(sampler._cumulative), self.codes,
                      settings, sp, *prior, *(forms or _NO_BIRTH_FORMS), b.uniforms,
                      b.normals, b.cursor)
        self._out = (self.tried, self.taken, self.state_f, self.state_i, self.best,
                     np.empty((r.capacity, d)))
        self._none = (*Proposal("none").arrays(), 0.0)
        self._proposal = self._none
        self._r = r

    def steps(self, steps: int) -> tuple[int, int]:
        """:func:`chain_steps` for up to ``steps`` steps (the pending proposal first)."""
        out = rjmcmc_kernels.chain_steps(*self._head, *self._proposal, *self._tail, steps,
                                         *self._out)
        if self.pending is not None and out[1] > 0:
            self._proposal = self._none
        self._r._pending = None
        return out

    def set_pending(self, p) -> None:
        """The proposal ``p`` (a :class:`~bayestrack.inference.moves.Proposal`) for the
        next :meth:`steps` to test, in the arrays the kernel takes."""
        self._proposal = (*p.arrays(), float(p.log_ratio))
        self.pending = p.kind

    def after_python_move(self, log_prior: float, cost: float, accepted: bool) -> None:
        """The chain's log prior and cost after a move Python tested (its renderer may
        have re-rendered: the cost is the renderer's)."""
        self.state_f[0], self.state_f[1] = cost, log_prior
        if accepted:
            self.state_i[1] = 1

    def keep_best(self, x: np.ndarray, lp: float) -> None:
        self.best[:len(x)] = x
        self.state_i[0] = len(x)
        self.state_f[2] = lp


#: :func:`~bayestrack.inference.rjmcmc_kernels.chain_steps`'s birth and height
#: proposals where it draws no births, deaths or relocations: of the same types, so the
#: same compiled kernel
_NO_BIRTH_FORMS = ((np.zeros((1, 1)), 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1, 1, np.zeros((1, 1)),
                    0.0, 0.0, 1.0, np.zeros((0, 2)), 0.0, 1.0, np.zeros((2, 2)), 0.0, 0.0, 0.0,
                    np.ones(1), 0.0, 0.0),
                   (np.zeros((0, 0)), np.zeros((0, 0)), 0.0, 0.0, 1.0, 1.0, 0.0, np.zeros(9),
                    np.zeros((0, 0)), 0, 0.0, np.zeros((0, 0))))


def _birth_forms(birth, heights: HeightProposal | None, with_heights: bool
                 ) -> tuple[tuple, tuple] | None:
    """The frame's birth proposal ``birth`` and height proposal ``heights`` as the
    chain kernel draws births and relocations and prices deaths with them
    (:meth:`UnexplainedBirth.kernel_args`, :meth:`HeightProposal.kernel_args`; no
    heights: an empty grid), or ``None`` where they are of other types (they are then
    Python's alone, and so are those moves)."""
    if type(birth) is not UnexplainedBirth or type(birth.fixed) is not DataDrivenProposal:
        return None
    if not with_heights:
        return birth.kernel_args(), _NO_BIRTH_FORMS[1]
    if type(heights) is not HeightProposal:
        return None
    height = heights.kernel_args()
    return None if height is None else (birth.kernel_args(), height)


def _summaries(draws: list[list[np.ndarray]], log_post: np.ndarray, seen: np.ndarray, area
               ) -> dict[str, np.ndarray]:
    n = np.array([[len(x) for x in chain] for chain in draws], dtype=float)
    inside = np.array([[np.count_nonzero(area.contains(x)) if len(x) else 0 for x in chain]
                       for chain in draws], dtype=float)
    xm = np.array([[x[:, 0].mean() if len(x) else 0.0 for x in chain] for chain in draws])
    ym = np.array([[x[:, 1].mean() if len(x) else 0.0 for x in chain] for chain in draws])
    return {"n": n, "n_inside": inside, "n_seen": seen, "log_posterior": log_post,
            "x_mean": xm, "y_mean": ym}


class RJMCMC:
    """Reversible-jump sampler of a :class:`SceneModel`.

    ``moves`` (default ``config.moves()``) are ``(move, weight)`` pairs; ``birth``
    maps a frame's :class:`Observation` to the birth proposal (default: the model's
    occupancy map); ``log_prior`` replaces ``model.log_prior`` (default: its :class:`FastLogPrior`) (e.g. restricted to a
    lattice for exact tests).  ``rng`` is normalised once; each chain owns a spawned
    child, so a seed reproduces every chain exactly.  ``capacity`` bounds the people
    a chain can hold (default ``prior.max_people``; a birth beyond it is rejected).

    Every core (issue 17): a frame's chains run at once on a thread pool of numba's
    thread count in the calling thread (``NUMBA_NUM_THREADS``, default every core, or
    :func:`numba.set_num_threads`; at most one thread per chain, see
    :meth:`threads`), with no setting of their own: the count changes no result, so
    it is not a hyper-parameter, and code that already sets numba's count (a Dask
    worker runs one, :func:`bayestrack.cluster.on_one_thread`) keeps its chains serial.  A
    chain owns its renderer and generator; its proposals, acceptance counts, draws and
    best state are its own and are merged in chain order, and the observers'
    ``on_draw`` calls are replayed after the chains end, chain after chain, so the
    :class:`FrameResult` and every observer call are the same to the bit whatever the
    thread count (``tests/test_threads.py``).  The moves and the frame's proposals are
    shared by the chains: a custom move must not keep state that changes its draws
    (caches of values, as :class:`UnexplainedBirth`'s, are fine).  A chain's steps run
    in one kernel that releases the GIL
    (:func:`~bayestrack.inference.rjmcmc_kernels.chain_steps`: the move choice, the
    random walks of positions and heights, splits and merges, births, deaths and
    relocations, and the test and commit of every proposal), as does every other kernel
    a chain calls (the full render, the pixel counts of :meth:`_seen`, the unexplained
    foreground's grid pass, the proposal densities); Python draws only the moves of
    other types (custom moves, proposals or priors) and records the draws.  That Python
    holds the GIL for 9-14 % of a frame's CPU time (27-31 % while Python drew the
    births, deaths and relocations, 37-43 % before the kernel;
    ``benchmarks/bench_threads.py rjmcmc``), which bounds the speed-up on any number
    of threads near 7-11x (see the README for what 2 threads gave).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : RJMCMCConfig, optional
        The settings.
    rng : numpy.random.Generator or int or None, optional
        The sampler's generator.
    observers : sequence of Observer, optional
        Told of every draw and frame.
    moves : sequence of tuple of (Move, float), optional
        The moves and weights.
    birth : callable, optional
        Observation to birth proposal.
    log_prior : callable, optional
        Replaces the model's log prior.
    capacity : int, optional
        Most people in a chain.
    """

    def __init__(self, model: SceneModel, config: RJMCMCConfig = RJMCMCConfig(), rng=None,
                 observers: Sequence[Observer] = (),
                 moves: Sequence[tuple[Move, float]] | None = None,
                 birth: Callable[[Observation], object] | None = None,
                 log_prior: Callable[[np.ndarray], float] | None = None,
                 capacity: int | None = None):
        self.model = model
        self.config = config
        self.rng = as_generator(rng)
        self.chain_rngs = spawn(self.rng, config.n_chains)
        self.observers = list(observers)
        pairs = list(moves) if moves is not None else config.moves()
        pairs = [(m, float(w)) for m, w in pairs if w > 0]
        if not pairs:
            raise ValueError("RJMCMC needs at least one move with a positive weight")
        self.moves = [m for m, _ in pairs]
        w = np.array([w for _, w in pairs])
        cumulative = np.cumsum(w / w.sum())
        cumulative[-1] = 1.0
        # a list for bisect: np.searchsorted costs ~4 us per call on four numbers
        self._cumulative = cumulative.tolist()
        precision = model.prior.alpha / model.observation_model.energy_scale
        # The occupancy's points moved from the visible surface to where the axis of a
        # cylinder of the model's radius lies on average (see occupancy_map): its peaks
        # then sit 3-5 cm from the people instead of 12-14 (reference scene).
        offset = np.pi / 4 * model.shape.body_radius
        self.birth = birth or (lambda obs: UnexplainedBirth(DataDrivenProposal(
            model.occupancy(obs, cell=config.occupancy_cell,
                            uniform_weight=config.occupancy_uniform, surface_offset=offset),
            precision, config.prior_proposal, config.peak_proposal, config.peak_sd),
            config.unexplained_proposal, config.unexplained_radius))
        self.capacity = capacity or model.prior.max_people
        #: whether each chain's state holds heights (see RJMCMCConfig)
        self.heights = bool(config.heights and log_prior is None)
        self.log_prior = log_prior or FastLogPrior(model, self.capacity)
        self.states: list[np.ndarray] | None = None
        # each position's silhouette alone in the frame _alone_for (see _seen)
        self._alone: dict[tuple[float, float], np.ndarray] = {}
        self._alone_for: Observation | None = None
        self._unbounded = None  # (pack, its _InImageShares): _in_image
        self._unbounded_lock = threading.Lock()

    def height_proposal(self, obs: Observation) -> HeightProposal | None:
        """The frame's proposal of new people's heights (``None`` without heights)."""
        if not self.heights:
            return None
        cfg = self.config
        return HeightProposal(self.model.height_map(obs, cell=cfg.occupancy_cell),
                              self.model.prior.height, cfg.height_proposal_sd,
                              cfg.height_data_weight, cfg.height_local_share)

    def _as_state(self, X, hq) -> np.ndarray:
        """A chain's (n, 3) state from positions (heights from the frame's height map,
        :meth:`HeightProposal.centre`, the prior's mode where it is empty) or from a
        state; (n, 2) without heights."""
        X = np.asarray(X, float)
        if not self.heights:
            return X[:, :2] if X.ndim == 2 and X.shape[1] == 3 else X.reshape(-1, 2)
        if X.ndim == 2 and X.shape[1] == 3:
            return X
        X = X.reshape(-1, 2)
        hp = self.model.prior.height
        top = hq.centre(X) if len(X) else np.zeros(0)
        return np.column_stack([X, hp.clip(np.where(np.isfinite(top), top, hp.mode))])

    def _state(self, r) -> np.ndarray:
        return r.state if self.heights else r.people

    def reset(self) -> None:
        """Forget the chains' states: the next frame starts cold."""
        self.states = None

    def _initial(self, q, chain: int, rng: np.random.Generator) -> np.ndarray:
        # Over-dispersed starts, so that agreement across chains (R-hat) means
        # something: the occupancy peaks with one fewer, as many, or one more person.
        peaks = q.peaks() if hasattr(q, "peaks") else np.zeros((0, 2))
        k = max(0, min(self.capacity, len(peaks) + (chain % 3) - 1))
        if k <= len(peaks):
            pick = peaks[np.sort(rng.permutation(len(peaks))[:k])]
        else:
            pick = np.vstack([peaks, q.sample(rng, k - len(peaks))])
        return pick + rng.normal(0, 0.05, pick.shape)

    def _seen(self, r) -> np.ndarray:
        """Per occupied slot (slot order), whether that person is inside the area and
        seen (see :class:`RJMCMCConfig`)."""
        slots = np.flatnonzero(r.active)
        own = r.owned_pixels()[:, slots]  # (cameras, people)
        people = r.positions[slots]
        heights = r.heights[slots]
        cfg = self.config
        seen = own.sum(axis=0) >= cfg.min_seen_pixels
        if len(people):
            seen &= self.model.area.contains(people)
        for i in np.flatnonzero(seen):
            # the silhouette alone depends on the position and shape only: cached for
            # the frame
            key = (float(people[i, 0]), float(people[i, 1]), float(heights[i]))
            cached = self._alone.get(key)
            if cached is None:
                cached = self._alone[key] = (r.silhouette_pixels(slots[i]),
                                             self._framed(r, slots[i]))
            alone, framed = cached
            # Two questions, each of any camera: is the person unhidden enough to be
            # evidence, and does some image frame them.  Asked of one camera together,
            # a person hidden in the view that frames them and cut by the border of the
            # one that shows them went uncounted: the RJMCMC benchmark's chains then
            # disagreed on the count (R-hat) in 2 of 7 scenes.
            seen[i] = bool(np.any(own[:, i] >= cfg.min_seen_fraction * np.maximum(alone, 1))
                           and framed)
        return seen

    @staticmethod
    def _at_edge(r, slot: int) -> np.ndarray:
        """(cameras,) whether the box around the body of ``slot`` reaches (or misses)
        each camera's image border: where it does not, the whole silhouette is inside."""
        box = r.bboxes[:, slot]
        width, height = r.pack.dims[:, 1], r.pack.dims[:, 2]
        return (box[:, 0] <= 0) | (box[:, 1] >= width - 1) | (box[:, 2] <= 0) \
            | (box[:, 3] >= height - 1)

    def _framed(self, r, slot: int) -> bool:
        """Whether some camera's image holds at least ``min_in_image_fraction`` of the
        person in ``slot``'s silhouette (:meth:`_in_image`); settled without counting
        any share where some camera's box around the body is inside its image."""
        threshold = self.config.min_in_image_fraction
        if threshold <= 0 or not self._at_edge(r, slot).all():
            return True
        return bool(np.any(self._in_image(r, slot) >= threshold))

    def _in_image(self, r, slot: int) -> np.ndarray:
        """(cameras,) share of the person in ``slot``'s silhouette, alone, that falls
        inside each camera's image: 1 where the box around the body is inside,
        otherwise counted on an image three times as wide and high around it (at a
        quarter of the resolution: a share, not a pixel count)."""
        p = r.pack
        at_edge = self._at_edge(r, slot)
        if not at_edge.any():
            return np.ones(len(at_edge))
        unbounded = self._unbounded
        if unbounded is None or unbounded[0] is not p:
            with self._unbounded_lock:  # built once, by the first chain to ask
                unbounded = self._unbounded
                if unbounded is None or unbounded[0] is not p:
                    unbounded = self._unbounded = (p, _InImageShares(p.cameras))
        return np.where(at_edge, unbounded[1](r.positions[slot], r.shapes[slot]), 1.0)

    def _count_seen(self, r) -> int:
        return int(np.count_nonzero(self._seen(r)))

    def in_view(self, frame: int | Observation, X: np.ndarray) -> np.ndarray:
        """Which people of the configuration ``X`` (n, 2), or (n, 3) with heights,
        are inside the area and seen by the cameras in ``frame``: those
        :attr:`FrameResult.count_probs` counts (see :class:`RJMCMCConfig`)."""
        obs = self.model.frame(frame)
        if obs is not self._alone_for:
            self._alone, self._alone_for = {}, obs
        r = self.model.renderer(obs, capacity=self.capacity)
        self.model.show(r, X)
        return self._seen(r)

    def threads(self) -> int:
        """The threads the chains of a frame run on: numba's thread count in the
        calling thread (``NUMBA_NUM_THREADS``, :func:`numba.set_num_threads`), at most
        one per chain."""
        return max(1, min(numba.get_num_threads(), self.config.n_chains))

    def run_frame(self, frame: int | Observation, init: Sequence[np.ndarray] | None = None
                  ) -> FrameResult:
        """Sample one frame.  ``init`` (one (n, 2) array per chain) overrides the
        starting states; otherwise chains continue from the previous frame or start
        from the occupancy peaks.

        The chains run on :meth:`threads` threads at once (see :class:`RJMCMC`); the
        result is the same, bit for bit, whatever their number."""
        cfg = self.config
        start = time.perf_counter()
        obs = self.model.frame(frame)
        index = frame if not isinstance(frame, Observation) else -1
        q = self.birth(obs)
        hq = self.height_proposal(obs)
        self._alone, self._alone_for = {}, obs
        warm = init is None and self.states is not None
        starts = list(init) if init is not None else self.states
        burn = cfg.warm_burn_in if warm else cfg.burn_in
        kinds = sorted({k for m in self.moves for k in m.kinds})
        # every chain's renderer a copy of one set to the frame (a new one per chain
        # was ~25 ms of pixel passes each, on the reference scene), all made before
        # any chain draws into the original
        fresh = self.model.renderer(obs, capacity=self.capacity, shared=False)
        renderers = [fresh.copy() for _ in range(cfg.n_chains - 1)] + [fresh]
        threads = self.threads()

        def chain(c: int) -> _ChainRun:
            return self._run_chain(c, renderers[c], None if starts is None else starts[c],
                                   q, hq, burn, kinds, serial_render=threads > 1)

        if threads == 1:
            runs = [chain(c) for c in range(cfg.n_chains)]
        else:
            with ThreadPoolExecutor(threads, thread_name_prefix="rjmcmc-chain") as pool:
                runs = list(pool.map(chain, range(cfg.n_chains)))
        # merged in chain order, as one chain after another would have left them
        tried = {k: sum(run.tried[k] for run in runs) for k in kinds}
        taken = {k: sum(run.taken[k] for run in runs) for k in kinds}
        best_lp, best_x = -np.inf, np.zeros((0, 3 if self.heights else 2))
        for run in runs:  # the first chain's on a tie, as a serial scan keeps it
            if run.best_lp > best_lp:
                best_lp, best_x = run.best_lp, run.best_x
        draws = [run.draws for run in runs]
        log_post = np.stack([run.log_post for run in runs])
        n_seen = np.stack([run.n_seen for run in runs])
        self.states = [run.state for run in runs]
        for o in self.observers:  # in the order of one chain after another
            for c, run in enumerate(runs):
                for d_, x in enumerate(run.draws):
                    o.on_draw(index, c, d_, len(x), float(run.log_post[d_]), x)
        best_x, best_lp = self._without_idle(obs, best_x, best_lp)
        traces = _summaries(draws, log_post, n_seen, self.model.area)
        counts = np.bincount(traces["n_seen"].astype(int).ravel(),
                             minlength=self.model.prior.max_people + 1)
        result = FrameResult(
            frame=index,
            count_probs=counts / counts.sum(),
            samples=[x for chain in draws for x in chain],
            sample_chain=np.repeat(np.arange(cfg.n_chains), cfg.n_draws),
            map_positions=best_x,
            map_seen=self.in_view(obs, best_x),
            map_log_posterior=float(best_lp),
            traces=traces,
            rhat={k: diagnostics.rhat(v) for k, v in traces.items()},
            ess={k: diagnostics.ess_bulk(v) for k, v in traces.items()},
            acceptance={k: taken[k] / tried[k] if tried[k] else float("nan") for k in kinds},
            proposals=tried,
            seconds=time.perf_counter() - start)
        for o in self.observers:
            o.on_frame(result)
        return result

    def _run_chain(self, c: int, r, start: np.ndarray | None, q, hq, burn: int,
                   kinds: Sequence[str], serial_render: bool) -> "_ChainRun":
        """Chain ``c`` of a frame on its renderer ``r``, from ``start`` (``None``:
        :meth:`_initial`), with ``burn`` proposals of burn-in.  It touches nothing
        another chain writes: its renderer and generator are its own, and what it
        shares (the frame's proposals and caches) gives every chain the same values
        whoever asks first.  On a worker thread (``serial_render``) numba runs on this
        thread alone: chains are the parallel work, and a full render
        (``set_people``) from several threads at once would nest numba's thread pool."""
        cfg = self.config
        if serial_render:
            numba.set_num_threads(1)  # thread-local: this worker only
            r.serial = True
        d = 3 if self.heights else 2
        rng = self.chain_rngs[c]
        run = _ChainRun(dict.fromkeys(kinds, 0), dict.fromkeys(kinds, 0),
                        np.zeros(cfg.n_draws), np.zeros(cfg.n_draws))
        x0 = self._as_state(start if start is not None else self._initial(q, c, rng), hq)
        lp0 = self.log_prior(x0) if len(x0) <= self.capacity else -np.inf
        if not lp0 > -np.inf:
            x0, lp0 = np.zeros((0, d)), self.log_prior(np.zeros((0, d)))
        r.set_people(x0)
        state = ChainState(lp0)
        ctx = MoveContext(r, self.log_prior, q, rng, hq)
        tried, taken, chain = run.tried, run.taken, run.draws
        loop = _KernelLoop(self, r, rng, d, lp0, q, hq)
        if lp0 - r.cost - r.empty_cost > -np.inf:
            loop.keep_best(self._state(r), lp0 - r.cost - r.empty_cost)
        seen_now = 0
        moves, thin, total = self.moves, cfg.thin, burn + cfg.n_draws * cfg.thin
        step = 0
        while step < total:
            # steps to the next recorded draw: the kernel stops there
            record = burn + thin * max(1, (step - burn) // thin + 1)
            code, done = loop.steps(record - step)
            step += done
            r.cost, state.log_prior = float(loop.state_f[0]), float(loop.state_f[1])
            if loop.pending is not None and done > 0:  # tested: its step is done
                if loop.state_i[2]:
                    taken[loop.pending] += 1
                loop.pending = None
            if code == rjmcmc_kernels.REFILL:
                loop.block.refill()
                continue
            if code >= 0:  # a move Python draws
                move = moves[code]
                if loop.priced[code]:  # the kernel tests it
                    p = move.get_proposal(ctx)
                    tried[p.kind] += 1
                    if p.log_ratio > -np.inf:
                        loop.set_pending(p)
                    else:
                        step += 1  # impossible from here: a rejection
                else:
                    kind, accepted = move.propose(ctx, state)
                    step += 1
                    tried[kind] += 1
                    loop.after_python_move(state.log_prior, r.cost, accepted)
                    if accepted:
                        taken[kind] += 1
                        current = state.log_prior - r.cost - r.empty_cost
                        if current > loop.state_f[2]:
                            loop.keep_best(self._state(r), current)
            done_draws = step - burn
            if loop.pending is None and done_draws > 0 and done_draws % thin == 0:
                d_ = done_draws // thin - 1
                chain.append(self._state(r))
                run.log_post[d_] = state.log_prior - r.cost - r.empty_cost
                if loop.state_i[1]:  # near the mode most draws repeat the last state
                    seen_now = self._count_seen(r)
                    loop.state_i[1] = 0
                run.n_seen[d_] = seen_now
        for j, move in enumerate(moves):
            if loop.codes[j] != rjmcmc_kernels.PYTHON:
                for c, kind in enumerate(move.kinds):
                    tried[kind] += int(loop.tried[j, c])
                    taken[kind] += int(loop.taken[j, c])
        best_lp = float(loop.state_f[2])
        best_x = loop.best[:loop.state_i[0]].copy() if best_lp > -np.inf else np.zeros((0, d))
        run.best_lp, run.best_x = best_lp, best_x
        run.state = self._state(r)
        r.serial = False
        return run

    def _without_idle(self, obs: Observation, X: np.ndarray, lp: float
                      ) -> tuple[np.ndarray, float]:
        """The best configuration ``X`` (log posterior ``lp``) less, one at a time,
        each person whose removal raises the log posterior.  The chains' best visited
        state can hold a person who explains nothing (measured on the PCL frame: a
        sixth cylinder against the back wall, likelihood gain 0, prior -3) when its
        other people sit a little better than in any state visited without it; the
        MAP is then one death away.

        Each round first prices every removal incrementally (a death of one slot,
        cut short once it cannot come within ``margin`` of ``lp``): usually no
        removal comes near, and the round ends after one render instead of one per
        person.  Otherwise the round renders each removal from scratch as before, so
        the result is the same to the bit (the incremental sums differ from a full
        render's only by rounding, far below ``margin``)."""
        r = self.model.renderer(obs, capacity=self.capacity)
        while len(X):
            cost = self.model.show(r, X)
            margin = 1e-6 * (1.0 + abs(cost) + abs(r.empty_cost))
            near = False
            for k in range(len(X)):
                base = self.log_prior(np.delete(X, k, axis=0)) - cost - r.empty_cost
                # a rise of the cost beyond this leaves the removal below lp - margin
                limit = base - lp + margin
                if limit > -np.inf and r.propose([k], X[k:k + 1, :2], [False],
                                                 limit=limit) < limit:
                    near = True
                    break
            if not near:
                break
            lps = []
            for k in range(len(X)):
                Y = np.delete(X, k, axis=0)
                lps.append(self.log_prior(Y) - self.model.show(r, Y) - r.empty_cost)
            k = int(np.argmax(lps))
            if not lps[k] > lp:
                break
            X, lp = np.delete(X, k, axis=0), float(lps[k])
        return X, lp

    def run(self, frames: Iterable[int | Observation]) -> Iterator[FrameResult]:
        """Sample a sequence frame by frame, each frame warm-started from the last."""
        for f in frames:
            yield self.run_frame(f)


# -- the registered method ------------------------------------------------------
def scene_model(rec, observation: ObservationModel | None = None,
                prior: ScenePrior | None = None, shape: PersonShape | None = None
                ) -> SceneModel:
    """The scene model of a recording for ``rjmcmc`` (defaults:
    :data:`RJMCMC_MODEL`); backgrounds as :meth:`SceneModel.from_recording` finds
    or estimates them.

    Parameters
    ----------
    rec : bayestrack.io.Recording
        The recording.
    observation : bayestrack.models.ObservationModel, optional
        Replaces the default likelihood.
    prior : bayestrack.models.ScenePrior, optional
        Replaces the default prior.
    shape : bayestrack.models.PersonShape, optional
        Replaces the default shape.

    Returns
    -------
    bayestrack.models.SceneModel
        The model.
    """
    spec = METHOD.default_settings().model
    spec = replace(spec, **{k: v for k, v in (("observation", observation), ("prior", prior),
                                              ("shape", shape)) if v is not None})
    return SceneModel.from_spec(rec, spec)


def _fixed_count(cfg: RJMCMCConfig) -> list[tuple[Move, float]]:
    return [(RandomWalk(GaussianStep(cfg.walk_sd)), cfg.walk), (Relocate(), cfg.relocate)]


class RJMCMCAdapter:
    """The ``rjmcmc`` method's :class:`~bayestrack.inference.base.Engine`: each
    frame's MAP configuration, the people in view only, linked into tracks by
    :class:`~bayestrack.inference.base.Linker` (``link_gate``; a track survives two
    missed frames).  Covariances come from the draws with the MAP's count, aligned to
    the MAP by assignment; the posterior part holds the draws, the count posterior and
    R-hat, ESS and acceptance rates.  With ``people`` the count is fixed (no
    trans-dimensional moves; chains start at the strongest occupancy peaks).  The
    model's defaults are :data:`RJMCMC_MODEL`.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : RJMCMCConfig, optional
        The settings.
    rng : numpy.random.Generator or int or None, optional
        The sampler's generator.
    observers : sequence of Observer, optional
        Told of every draw and frame.
    """

    def __init__(self, model: SceneModel, config: RJMCMCConfig = RJMCMCConfig(), rng=None,
                 observers: Sequence[Observer] = ()):
        self.model = model
        self.config = config
        self.rng = as_generator(rng)
        self.observers = list(observers)
        # Cold frames draw from (key, frame) alone: drawn once here, so every run()
        # of this engine, on any chunk of frames, samples a frame the same way.
        self._frame_key = None if config.warm_start else int(self.rng.integers(2 ** 63))

    @staticmethod
    def independent_frames(config: RJMCMCConfig, detect: bool = False) -> bool:
        """Whether each frame's estimate depends on that frame alone (without
        ``warm_start``), so frames may run in any order or process; identities then
        come from :meth:`linker` in frame order."""
        return not config.warm_start

    @staticmethod
    def linker(config: RJMCMCConfig) -> Linker:
        """The :class:`Linker` that gives :meth:`run`'s estimates their identities
        (a track survives two missed frames)."""
        return Linker(config.link_gate, max_gap=2)

    def run(self, frames, people: int | None = None) -> Iterator[FrameEstimate]:
        model, cfg = self.model, self.config
        moves = _fixed_count(cfg) if people is not None else None
        sampler = RJMCMC(model, cfg, self.rng, observers=self.observers, moves=moves)
        linker = self.linker(cfg)
        for f in frames:
            if self._frame_key is not None:
                sampler.reset()
                sampler.chain_rngs = spawn(frame_generator(self._frame_key, f),
                                           cfg.n_chains)
            init = None
            if people is not None and sampler.states is None:
                q = sampler.birth(model.frame(f))
                peaks = q.peaks(max_peaks=people)
                gen = sampler.chain_rngs[0]
                start = np.vstack([peaks, q.sample(gen, people - len(peaks))]) if \
                    len(peaks) < people else peaks
                init = [start] * cfg.n_chains
            res = sampler.run_frame(f, init=init)
            est = res.map_positions
            draws = res.position_samples(len(est))
            d = est.shape[1]
            cov = np.zeros((len(est), d, d))
            if len(est) and len(draws) > 2:
                cov = aligned_covariances(align_samples(np.stack(draws), est))
            est, cov = est[res.map_seen], cov[res.map_seen]
            heights = est[:, 2] if d == 3 else None
            height_sd = np.sqrt(np.maximum(cov[:, 2, 2], 0.0)) if d == 3 else None
            posterior = Posterior(samples=res.samples, count_probs=res.count_probs,
                                  diagnostics={"rhat": res.rhat, "ess": res.ess,
                                               "acceptance": res.acceptance},
                                  result=res)
            yield report_statures(
                FrameEstimate(res.frame, est[:, :2], linker(est[:, :2]), cov[:, :2, :2],
                              np.full(len(est), np.nan),
                              terms={"log_posterior": res.map_log_posterior},
                              heights=heights, height_sd=height_sd, posterior=posterior),
                model, f)


METHOD = register(Method("rjmcmc", "reversible-jump MCMC over the number and positions of "
                                   "people", engine=RJMCMCAdapter, config=RJMCMCConfig,
                         roles=("track", "count"), model_defaults=RJMCMC_MODEL))
