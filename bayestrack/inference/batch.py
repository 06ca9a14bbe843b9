"""The ``batch`` method: MAP over a whole sequence (first paper, eq. 13).

The objective is the sum over frames of each frame's negative log-posterior (depth
likelihood, box, distance and height priors), weighed by the frame's data weight
``w_t`` (below), plus the temporal prior ``gamma / (2 sigma^2) sum |D X|^2`` on each
track's positions, ``D`` the second difference (acceleration, the default) or with
``order`` 1 the first (velocity, the paper's).  Its Gauss-Newton normal equations are banded: a dense
block per frame (the people of that frame interact through occlusion and the
distance prior) coupled to the neighbouring frames only through the temporal term.

Two solvers (``BatchConfig.solver``):

- ``"person"``: block coordinate descent.  Sweeping over the frames, each
  frame's people take one-person Gauss-Newton steps (:meth:`FrameProblem.descend`)
  with the temporal terms to their positions in the other frames held fixed; those
  terms add up to one quadratic per person (a tether), and each step is accepted on
  its own when it lowers the whole sequence objective.
- ``"dogleg"`` (default): the banded normal equations assembled as a
  ``scipy.sparse`` matrix, solved by sparse LU, one dogleg on the whole sequence.
  A joint step over all people of all frames is accepted or rejected as a whole;
  with the paper's unweighted likelihood some person's part of it almost always
  fails on pixel-quantised depth and it returns its starting point, while with the
  data weights (below) it converges (``test_default_joint_dogleg_converges``).

The data weight.  The likelihood counts every pixel as an independent measurement, a
curvature of 1e7-1e8 per square metre for one person at 188x120 (a posterior sd of
0.1-0.2 mm), against which any temporal prior of a walking person (a step sd of
0.1 m: 50 per square metre) is a ten-millionth: with it alone the batch MAP is the
per-frame MAP to the micrometre.  The project's calibrated error model says the
image is worth far less: the person model's shape bias makes a person's image worth
``MapConfig.effective_pixels`` independent pixels
(:func:`~bayestrack.models.tempering.shape_bias_factor`, the factor by which map's
reported covariances are widened).  Each frame's terms are weighed by one over that
factor for the frame's mean person (:meth:`BatchEngine.data_weights`, about 2e-5 at
188x120), so the data and the temporal prior meet at the calibrated posterior sd,
2-3 cm.  The whole frame's energy is weighed, priors included, so that within a
frame the balance of data and priors is map's (weighing the likelihood alone let the
height prior overrule the data).  One weight per frame keeps the objective a sum
over frames, which every accepted step lowers.  The reported position covariances
are map's (:meth:`MapEngine.covariances
<bayestrack.inference.map_engine.MapEngine.covariances>`) at batch's estimates times
``BatchConfig.variance_share``
(:data:`~bayestrack.models.tempering.SMOOTHED_VARIANCE_SHARE`, module notes there:
"Smoothed"), not the Laplace ones of this objective: those add each frame's
information to the temporal prior's as if the frames' errors were independent, and
what dominates them, a person's shape bias, persists over the track's frames
(:mod:`bayestrack.models.tempering`), so they under-covered (0.78-0.88 at 90 %,
realistic simulation, 5 people, 4 frames, ``benchmarks/bench_coverage.py --batch``);
map's own at batch's estimates, which are better than map's, over-cover a little
(0.61 / 0.94 through the command line, seeds 0-7).  The heights' sd stay map's.

Each track's stature is tied over its frames too (``BatchConfig.stature_sd``, a
random walk of 1 cm per frame by default): a person's height barely changes, and a
frame's height and range trade off against each other in an oblique camera, so
frames that agree on the height also pin the position.  With it, on the seeds below:
0.88, 0.60, 0.71, 0.89 of map's MOTP on seeds 0-3 (pooled 0.75, from 0.77 without)
and 0.96, 0.76, 0.82, 0.82 on seeds 4-7 (pooled 0.89, from 0.91); a stiffer 3 mm
gave 0.74 and 0.88, within 0.01 of it: the default is the gentler one, since the top
of a walking person's head bobs by a few centimetres over a stride.

The temporal prior's scale: ``gamma / (2 sigma^2) |D X|^2`` is a random walk of the
difference, whose sd per axis and frame is :attr:`BatchEngine.step_sd`
``= sigma / sqrt(gamma)``; by default the difference is the acceleration (``order``
2) with ``BatchConfig.acceleration`` (2 m/s^2: ``acceleration / fps^2`` metres per
frame squared), or with ``order`` 1 the velocity with ``BatchConfig.speed`` (1 m/s,
indoor walking: ``speed / fps``), through
:func:`~bayestrack.models.priors.temporal_gamma`; ``None`` takes the prior's
``gamma`` (the paper's 0.01: a step sd of 0.5 m).

Measured (realistic simulation: articulated walkers, furniture, sensor noise; 4
people, 20 frames, 188x120; seeds 0-3; ``tests/test_batch_engine.py``), batch
started from map's per-frame estimates, both with the fitted girth
(:meth:`~bayestrack.inference.map_engine.MapEngine.fit_girth`): MOTP 0.0205,
0.0330, 0.0099, 0.0162 m per-frame map; the default (acceleration, joint dogleg)
0.90, 0.67, 0.72, 0.86 of map's (pooled 0.77), no identity switches either way; on
seeds 4-7 with 5 people, not used to choose it, 0.96, 0.76, 0.86, 0.89 (pooled
0.91).  A walker's velocity is smooth while its per-frame errors are correlated
over frames (lag-one correlation 0.4 after the girth fit, the gait and heading), so
a velocity random walk has little to average: ``order`` 1 at 1 m/s gave pooled
0.97 (seeds 0-3), at 0.5 and 0.3 m/s 1.07 and 1.18 (a stronger pull drags a track
at its ends and turns); ``order`` 2 at 1 m/s^2 0.80, at 0.5 m/s^2 1.12.  The person
solver stalled on the acceleration prior (measured before the girth fit), hence the
dogleg on the whole sequence.
``benchmarks/bench_batch.py``: the time per frame does not grow with the
sequence's length.

Identities: the sequence is initialised by per-frame MAP (:class:`MapEngine`, warm
started frame to frame) and the frames are linked by Hungarian assignment on ground
distance with a gate; the joint solution then refines all positions of all tracks.

Counts: with ``people = N`` every frame has N people and every track spans the whole
sequence (the setting of the first paper).  Without it each frame's count comes from
the per-frame MAP's add/remove search, tracks start and end where the linking says
(people entering or leaving), and a track's temporal term links only the frames it
spans; the joint refinement does not change counts.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse

from bayestrack.inference.base import FrameEstimate, Linker, SequenceResult
from bayestrack.inference.dogleg import DoglegConfig, dogleg
from bayestrack.inference.map_engine import MAP_MODEL, FrameProblem, MapConfig, MapEngine
from bayestrack.methods import Method, register
from bayestrack.models.jacobian import pixel_normal_equations, prior_normal_equations
from bayestrack.models.priors import temporal_gamma
from bayestrack.models.tempering import SMOOTHED_VARIANCE_SHARE, loss_pixels, shape_bias_factor
from bayestrack.render.pack import SceneRenderer

__all__ = ["BatchConfig", "BatchEngine", "BatchAdapter", "METHOD"]


@dataclass(frozen=True)
class BatchConfig:
    """Settings of the batch engine: ``map`` for the per-frame initialisation,
    ``link_gate`` metres for linking frames into tracks, and the joint refinement:
    ``solver`` ``"person"`` (block coordinate descent: ``sweeps`` passes over the
    frames, each person's step in a frame taken with its temporal terms to the
    neighbouring frames, see :meth:`BatchEngine.fit`) or ``"dogleg"`` (the default:
    one dogleg on the whole sequence with ``dogleg``, a small initial radius: it
    starts next to the per-frame optima).  The temporal prior is on velocity
    (``order`` 1, the paper's) or acceleration (2, the default; see the module
    docstring for the measurements that chose it), with the step sd of a ``speed`` (m/s) or an ``acceleration``
    (m/s^2) at the rig's fps (None: the model prior's ``gamma``); ``shape_bias``
    weighs each frame by its data weight (:meth:`BatchEngine.data_weights`; the
    paper's form without).

    Parameters
    ----------
    map : bayestrack.inference.map_engine.MapConfig, optional
        The per-frame initialisation.
    dogleg : bayestrack.inference.dogleg.DoglegConfig, optional
        The joint dogleg's trust region.
    link_gate : float, optional
        The linking gate, metres.
    solver : {"person", "dogleg"}, optional
        The joint refinement.
    sweeps : int, optional
        Passes of the person solver over the frames.
    order : {1, 2}, optional
        The temporal prior's difference.
    speed : float or None, optional
        The step sd of ``order`` 1 times the fps, m/s.
    acceleration : float or None, optional
        The step sd of ``order`` 2 times the fps squared, m/s^2.
    shape_bias : bool, optional
        Weigh each frame's terms by its data weight.
    stature_sd : float or None, optional
        The sd (metres per frame) of a random walk on each track's height: a
        person's stature barely changes, so the frames' heights are tied together
        (None: each frame's height on its own).  Only the ``"dogleg"`` solver
        takes it; the person solver, which solves one frame at a time, leaves it out.
    variance_share : float, optional
        The share of map's position covariance at batch's estimates that batch
        reports (:data:`~bayestrack.models.tempering.SMOOTHED_VARIANCE_SHARE`,
        calibrated on realistic simulation; 1 reports map's).
    """

    map: MapConfig = field(default_factory=MapConfig)
    dogleg: DoglegConfig = field(default_factory=lambda: DoglegConfig(initial_radius=0.05,
                                                                      max_iterations=30))
    link_gate: float = 0.75
    solver: str = "dogleg"
    sweeps: int = 3
    order: int = 2
    speed: float | None = 1.0
    acceleration: float | None = 2.0
    shape_bias: bool = True
    stature_sd: float | None = 0.01
    variance_share: float = SMOOTHED_VARIANCE_SHARE

    def __post_init__(self):
        if self.solver not in ("person", "dogleg"):
            raise ValueError("BatchConfig.solver must be 'person' or 'dogleg'")
        if self.order not in (1, 2):
            raise ValueError("BatchConfig.order must be 1 or 2")
        for name in ("speed", "acceleration", "stature_sd"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"BatchConfig.{name} must be positive or None")
        if not 0 < self.variance_share <= 1:
            raise ValueError("BatchConfig.variance_share must be in (0, 1]")


class BatchEngine:
    """MAP over a sequence of frames of a :class:`SceneModel` (module docstring).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : BatchConfig, optional
        The settings.
    """

    def __init__(self, model, config: BatchConfig = BatchConfig()):
        self.model = model
        self.config = config
        self.map_engine = MapEngine(model, config.map)
        self._renderer = SceneRenderer(model.pack, model.shape, model.prior.max_people + 1)

    @property
    def step_sd(self) -> float:
        """The sd (metres per frame, per axis) of the random-walk step the temporal
        prior stands for: ``sigma / sqrt(gamma)`` (infinite without one)."""
        wt = self.temporal_weight
        return float(np.sqrt(0.5 / wt)) if wt > 0 else float("inf")

    @property
    def gamma(self) -> float:
        """The temporal prior's ``gamma``: that of a step sd of ``speed / fps`` metres
        per frame (``order`` 1) or ``acceleration / fps^2`` (``order`` 2)
        (:func:`~bayestrack.models.priors.temporal_gamma`); the model prior's when
        that setting is None."""
        cfg, fps = self.config, self.model.rig.fps
        sd = (cfg.speed / fps if cfg.speed is not None else None) if cfg.order == 1 else \
            (cfg.acceleration / fps ** 2 if cfg.acceleration is not None else None)
        if sd is None:
            return self.model.prior.gamma
        return temporal_gamma(sd, self.model.observation_model.energy_scale)

    @property
    def stature_weight(self) -> float:
        """``1 / (2 stature_sd^2)``: the energy per squared metre of a track's height
        change from one frame to the next, in log-probability units (0 without a
        ``stature_sd``, without heights in the state, or with the person solver,
        which solves one frame at a time)."""
        cfg = self.config
        on = cfg.stature_sd is not None and cfg.map.heights and cfg.solver == "dogleg"
        return 0.5 / cfg.stature_sd ** 2 if on else 0.0

    @property
    def temporal_weight(self) -> float:
        """``gamma / (2 sigma^2)``: the temporal energy per squared metre, in
        log-probability units."""
        return self.gamma / self.model.observation_model.energy_scale

    def data_weights(self, observations, estimates) -> np.ndarray:
        """Each frame's weight on its terms (T,; likelihood and priors, the temporal
        prior apart): one over the shape-bias factor
        (:func:`~bayestrack.models.tempering.shape_bias_factor`) of the frame's mean
        person, at the ``estimates`` (the per-frame MAP); ones without
        ``BatchConfig.shape_bias`` or ``MapConfig.effective_pixels``, and for an
        empty frame.

        Parameters
        ----------
        observations : sequence of Observation
            The frames.
        estimates : sequence of FrameEstimate
            The people in them.

        Returns
        -------
        numpy.ndarray
            (T,) weights in (0, 1].
        """
        out = np.ones(len(estimates))
        cfg, om = self.config, self.model.observation_model
        if not cfg.shape_bias or cfg.map.effective_pixels is None:
            return out
        effective_pixels = loss_pixels(cfg.map.effective_pixels, om.loss)
        for t, (obs, est) in enumerate(zip(observations, estimates)):
            if est.n:
                pixels = self.map_engine.person_pixels(obs, est.state)
                out[t] = 1.0 / shape_bias_factor([pixels.mean()], effective_pixels,
                                                 om.tempering)[0]
        return out

    def initialise(self, observations, people: int | None = None) -> list[FrameEstimate]:
        """Per-frame MAP, each frame warm-started from the last, linked into tracks."""
        linker = Linker(self.config.link_gate)
        out, prev = [], None
        for index, obs in observations:
            est = self.map_engine.fit(obs, people, init=prev)
            est.frame = index
            est.ids = linker(est.positions)
            prev = est.state if est.n else None
            out.append(est)
        return out

    def fit(self, frames, people: int | None = None, initial=None) -> SequenceResult:
        """Batch MAP over ``frames`` (indices of the model's recording, or
        :class:`Observation` objects).

        Parameters
        ----------
        frames : sequence
            Frame indices or observations, in time order.
        people : int, optional
            The count, if known.
        initial : sequence of FrameEstimate, optional
            The start, one per frame with track ids (e.g. :meth:`MapEngine.track
            <bayestrack.inference.map_engine.MapEngine.track>`'s of the same model);
            default :meth:`initialise`.

        Returns
        -------
        SequenceResult
            One estimate per frame; ``cost`` and ``terms`` are the sequence
            objective's (the frames' terms weighed by :meth:`data_weights`).
        """
        observations = [(f if isinstance(f, (int, np.integer)) else -1, self.model.frame(f))
                        for f in frames]
        estimates = self.initialise(observations, people) if initial is None else \
            list(initial)
        if len(estimates) != len(observations):
            raise ValueError("initial needs one estimate per frame")
        # the girth the per-frame MAP fitted (the sequence's data weights and
        # covariances are priced with it too)
        girth = next((float(e.girths[0]) for e in estimates
                      if e.girths is not None and e.n), self.map_engine.girth)
        self.map_engine.set_girth(girth)
        self._renderer.set_base(self.map_engine.shape)
        sizes = [e.n for e in estimates]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        chains = _chains(estimates, offsets)
        coef = self.stencil
        stencils = _windows(chains, len(coef))
        # with heights every person is x, y, h
        dim = 3 if self.config.map.heights else 2
        x0 = np.concatenate([e.state.ravel() for e in estimates]) if offsets[-1] else \
            np.zeros(0)
        wt = self.temporal_weight
        # the temporal terms: (difference coefficients, their rows, the axes, weight)
        differences = [(coef, stencils, [0, 1], wt)]
        if dim == 3 and self.stature_weight > 0:
            differences.append((_difference(1), _windows(chains, 2), [2],
                                self.stature_weight))
        obs_list = [o for _, o in observations]
        weights = self.data_weights(obs_list, estimates)

        def frame_terms(x):
            X = x.reshape(-1, dim)
            for t, obs in enumerate(obs_list):
                yield t, obs, X[offsets[t]:offsets[t + 1]]

        def temporal(x):
            """The temporal terms' energies (the tracks' positions, then their
            statures) and their differences."""
            X = x.reshape(-1, dim)
            energies, ds = [], []
            for c, st, axes, w in differences:
                d = sum(cj * X[st[:, j]][:, axes] for j, cj in enumerate(c))
                energies.append(w * float(np.sum(d * d)))
                ds.append(d)
            return energies, ds

        def set_frame(obs, Xt):
            return self.model.show(self._frame_renderer(obs), Xt)

        def cost(x):
            total = sum(temporal(x)[0])
            for t, obs, Xt in frame_terms(x):
                total += weights[t] * (set_frame(obs, Xt) + self.model.prior_energy(Xt))
            return total

        def normal(x):
            energies, ds = temporal(x)
            total = sum(energies)
            blocks, grads = [], []
            for t, obs, Xt in frame_terms(x):
                c = set_frame(obs, Xt)
                H, g = pixel_normal_equations(self._renderer, heights=dim == 3)
                Hp, gp, cp = prior_normal_equations(self.model, Xt)
                blocks.append(weights[t] * (H + Hp))
                grads.append(weights[t] * (g + gp))
                total += weights[t] * (c + cp)
            H = sparse.block_diag(blocks, format="coo") if blocks else sparse.coo_matrix((0, 0))
            g = np.concatenate(grads) if grads else np.zeros(0)
            # temporal residuals sqrt(w) sum_j c_j x_j: J^T J couples a stencil's rows
            rows, cols, vals = [], [], []
            for (c, st, axes, w), d in zip(differences, ds):
                for k, axis in enumerate(axes):
                    for i, ci in enumerate(c):
                        a = dim * st[:, i] + axis
                        np.add.at(g, a, 2 * w * ci * d[:, k])
                        for j, cj in enumerate(c):
                            rows.append(a)
                            cols.append(dim * st[:, j] + axis)
                            vals.append(np.full(len(a), 2 * w * ci * cj))
            if rows:
                T = sparse.coo_matrix((np.concatenate(vals),
                                       (np.concatenate(rows), np.concatenate(cols))),
                                      shape=H.shape)
                H = H + T
            return sparse.csc_matrix(H), g, total

        if self.config.solver == "dogleg":
            res = dogleg(x0, cost, normal, self.config.dogleg)
            x, iterations, converged = res.x, res.iterations, res.converged
        else:
            x, iterations, converged = self._sweeps(x0, obs_list, offsets, stencils, wt, dim,
                                                    weights)
        X = x.reshape(-1, dim)
        final = []
        for t, (index, obs) in enumerate(observations):
            est = self.map_engine.estimate(index, obs, X[offsets[t]:offsets[t + 1]],
                                           iterations, converged)
            est.ids = estimates[t].ids
            est.covariances = est.covariances * self.config.variance_share
            final.append(est)
        energies = temporal(x)[0]
        terms = {"temporal": energies[0]}
        if len(energies) > 1:
            terms["stature"] = energies[1]
        for name in ("likelihood", "box", "distance"):
            terms[name] = float(sum(w * e.terms[name] for w, e in zip(weights, final)))
        return SequenceResult(final, cost=float(sum(terms.values())), terms=terms)

    @property
    def stencil(self) -> np.ndarray:
        """The coefficients of the temporal prior's difference on consecutive positions
        (``[-1, 1]``: velocity; ``[1, -2, 1]``: acceleration)."""
        return _difference(self.config.order)

    def _sweeps(self, x0, observations, offsets, stencils, wt, dim=2, weights=None):
        """Block coordinate descent on the sequence objective: frame by frame, the
        people's steps (:meth:`FrameProblem.descend`) with each person's temporal
        terms to its positions in the other frames held fixed, as a tether (their sum
        is one quadratic, ``W |x - C|^2``).  Every accepted step lowers the whole
        objective, so the result is never worse than the per-frame MAP it starts
        from.  ``dim`` 3: rows are ``x, y, h``.  Returns ``(x, rounds, converged)``."""
        X = x0.reshape(-1, dim).copy()
        rows = len(X)
        coef = self.stencil
        # per row, the stencils it is in and its place there
        places = [[] for _ in range(rows)]
        for s, st in enumerate(stencils):
            for j, r in enumerate(st):
                places[r].append((s, j))
        dcfg = self.config.map.dogleg
        radius = self.config.dogleg.initial_radius
        rounds, converged = 0, True
        for _ in range(self.config.sweeps):
            moved = 0.0
            for t, obs in enumerate(observations):
                lo, hi = offsets[t], offsets[t + 1]
                if hi == lo:
                    continue
                # frame t's part of the objective, weights[t] (its posterior energy)
                # plus the tether, divided by weights[t]: the frame problem's own units
                w_t = 1.0 if weights is None else weights[t]
                W, C = np.zeros(hi - lo), X[lo:hi, :2].copy()
                for k, i in enumerate(range(lo, hi)):
                    # wt |c_j x_i + rest|^2 = wt c_j^2 |x_i + rest / c_j|^2
                    centres, w = [], []
                    for s, j in places[i]:
                        rest = sum(c * X[r, :2] for q, (c, r) in
                                   enumerate(zip(coef, stencils[s])) if q != j)
                        centres.append(-rest / coef[j])
                        w.append(wt * coef[j] ** 2)
                    if w:
                        W[k] = sum(w) / w_t
                        C[k] = np.average(centres, axis=0, weights=w)
                problem = FrameProblem(self.model, self._frame_renderer(obs),
                                       heights=dim == 3)
                res = problem.descend(X[lo:hi].ravel(), radius, dcfg,
                                      self.config.map.max_rounds,
                                      xtol=self.config.map.xtol, tether=(W, C))
                Y = res.x.reshape(-1, dim)
                moved = max(moved, float(np.max(np.hypot(*(Y[:, :2] - X[lo:hi, :2]).T))))
                X[lo:hi] = Y
                rounds += res.iterations
                converged &= res.converged
            if moved < self.config.map.xtol:
                break
        return X.ravel(), rounds, converged

    def _frame_renderer(self, obs) -> SceneRenderer:
        self.model.set_observation(self._renderer, obs)
        return self._renderer


def _difference(order: int) -> np.ndarray:
    """The coefficients of the ``order``-th difference of consecutive values."""
    return np.diff(np.eye(order + 1), n=order, axis=0)[0]


def _windows(chains, width: int) -> np.ndarray:
    """(m, width) rows of every run of ``width`` consecutive frames of each chain."""
    return np.array([c[i:i + width] for c in chains for i in range(len(c) - width + 1)],
                    dtype=int).reshape(-1, width)


def _chains(estimates, offsets) -> list[list[int]]:
    """The tracks as chains of rows (in the stacked people of all frames): one id in
    consecutive frames."""
    chains, open_ = [], {}
    for t, est in enumerate(estimates):
        now = {}
        for k, i in enumerate(est.ids):
            chain = open_.get(int(i))
            if chain is None:
                chain = []
                chains.append(chain)
            chain.append(int(offsets[t] + k))
            now[int(i)] = chain
        open_ = now
    return chains


class BatchAdapter:
    """The ``batch`` method's :class:`~bayestrack.inference.base.Engine`:
    :meth:`BatchEngine.fit` over all of ``frames`` (estimates come once the whole
    sequence is solved).  ``rng`` is accepted for the protocol; the MAP is
    deterministic.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : BatchConfig, optional
        The settings.
    rng : numpy.random.Generator or int or None, optional
        Unused (the protocol's).
    """

    def __init__(self, model, config: BatchConfig = BatchConfig(), rng=None):
        self.engine = BatchEngine(model, config)

    def run(self, frames, people: int | None = None):
        yield from self.engine.fit(list(frames), people)


METHOD = register(Method("batch", "MAP over the whole sequence with the temporal prior "
                                  "(per-track block coordinate descent)", engine=BatchAdapter,
                         config=BatchConfig, model_defaults=MAP_MODEL))
