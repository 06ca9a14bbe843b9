"""The posterior of positions (and heights) at a fixed count, with ensemble samplers
(method ``ensemble``).

Two schemes (:attr:`EnsembleTrackConfig.scheme`).  The blocked one
(:func:`sample_blocked`) updates one person at a time in every walker (Metropolis
within Gibbs with emcee-style ensemble moves on that person's coordinates), each
person's likelihood (:func:`person_tempering`) and prior terms tempered by a
shape-bias factor, so that the sampled posterior has map's mode and a width
calibrated on realistic data (``effective_pixels``, 0.1: map's 0.03 calibrates its
Laplace covariance, which is narrower than the sampled posterior of a pixel-rough
likelihood; :mod:`bayestrack.models.tempering`).  The joint one, described below, is emcee on the whole
configuration.  The method's model is map's (the robust loss, whose blocked walkers
sample the Gaussian likelihood of the pixels map's estimate explains,
:class:`EnsembleAdapter`): one posterior, map's estimate and covariance and the
ensemble's samples of it.

Walkers start in a ball around the MAP shaped by its Laplace covariance
(:func:`initial_walkers`, :func:`laplace_covariance`), or from the previous frame's
walkers moved by the motion model; the run stops once emcee's integrated
autocorrelation time gives every coordinate ``min_ess`` independent samples
(:class:`EnsembleConfig`).  The walkers' log posteriors are evaluated in batches
(:func:`batch_log_posterior`: one numba call renders all of them,
:mod:`bayestrack.inference.ensemble_kernels`), at a pyramid level of the images
(:class:`EnsembleTrackConfig`).  The posterior is symmetric under permuting people,
so a sample's rows carry no identity: every sample is aligned to the reference
configuration by the assignment (Hungarian algorithm) that minimises the summed
squared distances, which resolves label switching before means and covariances are
taken.  :func:`credible_ellipse` turns a mean and covariance into the polygon of a
credible region for plots.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import emcee
import numpy as np

from bayestrack.inference.base import (FrameEstimate, Linker, Posterior, link,
                                       report_statures)
from bayestrack.inference.map_engine import MAP_MODEL, MapConfig, MapEngine, ScenePyramid
from bayestrack.inference.samples import align_samples, aligned_covariances
from bayestrack.methods import Method, register
from bayestrack.models.observation import Observation
from bayestrack.models.priors import scene_prior_energies
from bayestrack.models.scene import auto_level
from bayestrack.models.tempering import (POSITION_DOF, SAMPLED_SHAPE_BIAS_PIXELS,
                                         covariance_reshaping, credible_radius2, loss_pixels,
                                         shape_bias_factor, view_reshaping)
from bayestrack.random import as_generator
from bayestrack.tracking.motion import ConstantVelocityModel

__all__ = ["EnsembleConfig", "EnsembleResult", "sample_ensemble", "sample_positions",
           "sample_blocked", "person_tempering",
           "batch_log_posterior", "batch_log_prior", "initial_walkers", "laplace_covariance",
           "tempered",
           "align_samples", "credible_ellipse", "EnsembleTrackConfig", "EnsembleAdapter",
           "MOVES", "BLOCK_MOVES", "emcee_moves", "METHOD"]


#: emcee's proposals by the name ``EnsembleConfig.move`` takes (their measured
#: effective samples per second on this posterior: the user guide's ensemble page):
#: Goodman & Weare's stretch, differential evolution (ter Braak 2006) and
#: its snooker variant (ter Braak & Vrugt 2008, who use it mixed with DE, as here:
#: alone, its autocorrelation estimate at 10 tau was too short to meet the closed-form
#: test), and a stretch/DE mixture.
MOVES = ("stretch", "de", "de-snooker", "stretch-de")

#: The proposals of the blocked sampler (:func:`sample_blocked`) by the name
#: ``EnsembleConfig.block_move`` takes, each on one person's coordinates: Goodman &
#: Weare's stretch, differential evolution (ter Braak 2006), a half-and-half mix
#: (drawn per half-sweep), and DE half and half with independence proposals from a
#: Student t around the reference (``laplace``: the covariance given, map's, is close
#: to the posterior's, so its draws are often accepted and forget the chain's state;
#: the default: against DE alone 0.6-1.15 times the time per frame and 1.2 times the
#: effective samples per second, median of seeds 0-11, the tau about the ensemble's
#: mean).  Their measured effective samples per second: the user guide's ensemble page.
BLOCK_MOVES = {"de": ("de",), "stretch": ("stretch",), "stretch-de": ("stretch", "de"),
               "de-laplace": ("de", "laplace")}

#: The ``laplace`` proposal of ``BLOCK_MOVES``: independence proposals from a Student t
#: around the reference with these degrees of freedom and this multiple of the
#: covariance's standard deviations.
T_DOF, T_SCALE = 4.0, 2.0


def emcee_moves(name: str):
    """emcee's move list of a ``MOVES`` name (weights as emcee's docs suggest for
    mixtures: DE 0.8, snooker 0.2).

    Parameters
    ----------
    name : str
        One of ``MOVES``.

    Returns
    -------
    list of (emcee.moves.Move, float)
        The moves and their weights, as ``emcee.EnsembleSampler(moves=...)`` takes them.
    """
    from emcee import moves

    table = {"stretch": [(moves.StretchMove(), 1.0)],
             "de": [(moves.DEMove(), 1.0)],
             "de-snooker": [(moves.DEMove(), 0.8), (moves.DESnookerMove(), 0.2)],
             "stretch-de": [(moves.StretchMove(), 0.5), (moves.DEMove(), 0.5)]}
    if name not in table:
        raise ValueError(f"EnsembleConfig.move must be one of {', '.join(MOVES)}, got {name!r}")
    return table[name]


@dataclass(frozen=True)
class EnsembleConfig:
    """emcee settings.

    ``n_walkers`` (default ``max(16, 2 * dim + 2)`` for ``dim`` coordinates: emcee
    needs at least ``2 dim``, and more walkers cost evaluations per step without
    shortening the autocorrelation time in steps by as much).  ``move`` is one of
    ``MOVES``.

    The run stops on convergence: at each check the integrated autocorrelation time
    ``tau`` of every coordinate (emcee's estimator about the ensemble's mean,
    :func:`_autocorr`) is estimated on the chain after the burn-in
    (``max(burn_in, burn_tau * tau)`` steps, the start forgotten), and the run ends
    once every coordinate has at least ``min_ess`` independent samples (``walkers *
    kept steps / tau``, 200 by default: a 90 % interval's ends then carry a
    Monte-Carlo error of a few per cent) and the kept chain is at least
    ``min_tau_multiple * tau`` steps long (10: on shorter chains the estimate of
    ``tau`` is biased low, Sokal 1997; about the ensemble's mean it is within about
    10 % from 10 tau on, where emcee's per-walker estimator, used before with 20,
    was 40 % short at 20 tau), or after ``n_steps`` kept steps at most.  The next
    check comes at the length the rule would be met at were ``tau`` what it is
    (at least ``check_every`` steps on, at most doubling the chain).  With
    ``min_ess=None`` exactly ``burn_in + n_steps`` steps run.  Draws kept are every
    ``thin``-th.

    Walkers start in a ball around the reference: ``laplace_scale`` times the
    Laplace standard deviations when a covariance is given, else ``init_scale``
    metres.

    Parameters
    ----------
    n_walkers : int or None, optional
        Walkers (``None``: ``max(16, 2 * dim + 2)``).
    burn_in : int, optional
        Least steps discarded as burn-in.
    n_steps : int, optional
        Most kept steps (exactly these with ``min_ess=None``).
    thin : int, optional
        Keep every ``thin``-th draw.
    init_scale : float, optional
        The initial ball's standard deviation without a covariance, metres.
    laplace_scale : float, optional
        The initial ball's multiple of the Laplace standard deviations.
    min_ess : float or None, optional
        Effective samples every coordinate needs to stop (``None``: a fixed length).
    min_tau_multiple : float, optional
        Least kept chain length, in multiples of ``tau``.
    burn_tau : float, optional
        Burn-in in multiples of ``tau`` (at least ``burn_in``).
    check_every : int, optional
        Least steps between convergence checks.
    move : str, optional
        emcee's proposal, one of ``MOVES`` (the joint sampler).
    block_move : str, optional
        The blocked sampler's proposal, a key of ``BLOCK_MOVES``.
    """

    n_walkers: int | None = None
    burn_in: int = 20
    n_steps: int = 1000
    thin: int = 1
    init_scale: float = 0.05
    laplace_scale: float = 0.5
    min_ess: float | None = 200.0
    min_tau_multiple: float = 10.0
    burn_tau: float = 2.0
    check_every: int = 10
    move: str = "de-snooker"
    block_move: str = "de-laplace"

    def __post_init__(self):
        emcee_moves(self.move)
        if self.block_move not in BLOCK_MOVES:
            raise ValueError(f"EnsembleConfig.block_move must be one of "
                             f"{', '.join(BLOCK_MOVES)}, got {self.block_move!r}")

    def walkers(self, dim: int) -> int:
        n = self.n_walkers if self.n_walkers is not None else max(16, 2 * dim + 2)
        if n < 2 * dim:
            raise ValueError(f"emcee needs at least {2 * dim} walkers for {dim} coordinates")
        return n


def credible_ellipse(mean: np.ndarray, cov: np.ndarray, level: float = 0.95,
                     n_points: int = 64, dof: float = POSITION_DOF) -> np.ndarray:
    """(n_points, 2) boundary of the credible region of probability ``level``:
    ``{x : (x - m)^T C^-1 (x - m) <= r2}``, ``r2`` of
    :func:`~bayestrack.models.tempering.credible_radius2` (the position read as a
    Student t of ``dof`` degrees of freedom and covariance ``C``; ``dof = inf``: a
    Gaussian, ``r2 = -2 log(1 - level)``).

    Parameters
    ----------
    mean : np.ndarray
        (2,) centre, metres.
    cov : np.ndarray
        (2, 2) covariance, square metres.
    level : float, optional
        Probability of the region, in (0, 1).
    n_points : int, optional
        Vertices of the polygon.
    dof : float, optional
        Degrees of freedom the covariance is read with (the engines' claim,
        :data:`~bayestrack.models.tempering.POSITION_DOF`, by default).

    Returns
    -------
    np.ndarray
        (n_points, 2) vertices of the boundary, metres.
    """
    radius = np.sqrt(credible_radius2(level, dof))
    vals, vecs = np.linalg.eigh(np.asarray(cov, float))
    t = np.linspace(0, 2 * np.pi, n_points, endpoint=False)
    circle = np.column_stack([np.cos(t), np.sin(t)]) * radius
    return np.asarray(mean, float) + circle @ (vecs * np.sqrt(np.maximum(vals, 0))).T


@dataclass
class EnsembleResult:
    """Aligned draws ``samples`` (S, n, d), per-person ``mean`` (n, d) and ``cov``
    (n, d, d), the ``reference`` they were aligned to, emcee's mean acceptance
    fraction and the log posterior of each draw.  ``tau`` and ``ess`` (n, d) are each
    coordinate's integrated autocorrelation time (steps) and effective sample size
    (NaN where the chain was too short to estimate them), ``steps`` the ensemble steps
    run, ``burn_in`` those discarded, ``converged`` whether the ``min_ess`` target was
    met, ``walkers`` (W, n, d) the last step's walkers (aligned: a warm start for the
    next frame) and ``evaluations`` the log-probability calls.

    Parameters
    ----------
    reference : np.ndarray
        (n, d) configuration the draws are aligned to.
    samples : np.ndarray
        (S, n, d) aligned draws.
    mean : np.ndarray
        (n, d) per-person posterior means.
    cov : np.ndarray
        (n, d, d) per-person posterior covariances.
    acceptance : float
        emcee's mean acceptance fraction.
    log_prob : np.ndarray
        (S,) log posterior of each draw.
    tau, ess : np.ndarray, optional
        (n, d) integrated autocorrelation times (steps) and effective sample sizes.
    steps, burn_in : int, optional
        Ensemble steps run, and those discarded.
    converged : bool, optional
        Whether the ``min_ess`` target was met.
    walkers : np.ndarray, optional
        (W, n, d) the last step's aligned walkers.
    evaluations : int, optional
        Log-probability evaluations.
    """

    reference: np.ndarray
    samples: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    acceptance: float
    log_prob: np.ndarray
    tau: np.ndarray = None
    ess: np.ndarray = None
    steps: int = 0
    burn_in: int = 0
    converged: bool = False
    walkers: np.ndarray = None
    evaluations: int = 0

    def ellipses(self, level: float = 0.95, n_points: int = 64) -> list[np.ndarray]:
        """One :func:`credible_ellipse` per person (of its x, y)."""
        return [credible_ellipse(m[:2], c[:2, :2], level, n_points)
                for m, c in zip(self.mean, self.cov)]

    @property
    def min_ess(self) -> float:
        """The smallest effective sample size over the coordinates."""
        return float(np.min(self.ess)) if self.ess is not None and self.ess.size else \
            float("nan")


def _rows(X, d: int | None = None) -> np.ndarray:
    """(n, d) rows of a configuration: positions (d = 2) or states with heights (3)."""
    X = np.asarray(X, float)
    if d is None:
        d = 3 if X.ndim == 2 and X.shape[1] == 3 else 2
    return X.reshape(-1, d)


def _autocorr(chain: np.ndarray, window: float = 5.0) -> np.ndarray:
    """Integrated autocorrelation time (dim,) of a (steps, walkers, dim) chain: emcee's
    estimator (``emcee.autocorr.integrated_time``: the walkers' autocorrelation
    functions averaged, summed up to Sokal's window of ``window`` tau) about the
    ensemble's mean instead of each walker's own.  The walkers sample one
    distribution, so their own means, each of a short correlated chain, take the
    between-walker part of the variance out and bias tau low (measured on a blocked
    frame, 5 people, 188 x 120 seed 0, against a 3000-sweep chain: 0.62 of tau on 200
    sweeps, 0.51 on 125; about the ensemble's mean 0.93 and 0.89).  No length check
    (the caller applies its own); where the chain ends inside the window, its whole
    sum (emcee takes lag 0 there, tau = 1: a chain too short to measure would claim
    independent draws).  One FFT of every walker and coordinate at once (emcee's loop
    over them took a third of a blocked frame)."""
    steps, walkers, dim = chain.shape
    chain = np.asarray(chain, float)
    centred = chain - chain.mean(axis=(0, 1))
    m = 1 << (2 * steps - 1).bit_length()  # zero padding: the linear, not circular, sums
    f = np.fft.rfft(centred, n=m, axis=0)
    acf = np.fft.irfft(f * np.conj(f), n=m, axis=0)[:steps].mean(axis=1).T
    with np.errstate(invalid="ignore", divide="ignore"):  # a coordinate that never moved
        acf = acf / acf[:, :1]
    taus = 2.0 * np.cumsum(acf, axis=1) - 1.0
    inside = np.arange(steps)[None] < window * taus
    cut = np.where(inside.all(axis=1), steps - 1, np.argmin(inside, axis=1))
    tau = taus[np.arange(dim), cut]
    # never moved: as correlated as the chain is long
    return np.where(np.isfinite(tau), tau, steps)


def _convergence(chain: np.ndarray, burn: int, config: EnsembleConfig):
    """``(burn, tau, converged, more)`` of a (steps, walkers, dim) chain under the
    stopping rule of :class:`EnsembleConfig`, ``burn`` the previous check's burn-in;
    ``more`` is the steps to run before the next check: to the length at which the
    rule would be met were tau what it is now, at least ``check_every``, and at most
    the chain's length again (an early tau is noisy; a longer estimate brings
    another check)."""
    steps, walkers = chain.shape[:2]
    # the burn-in is re-judged at every check: the first estimate of tau may be short,
    # and the chain's start must be forgotten by several tau
    tau = _autocorr(chain[min(burn, steps // 2):])
    burn = int(max(config.burn_in, np.ceil(config.burn_tau * np.nanmax(tau))))
    kept = steps - burn
    if kept >= 2:
        tau = _autocorr(chain[burn:])
        ess = walkers * kept / tau
        if np.all(kept >= config.min_tau_multiple * tau) and np.all(ess >= config.min_ess):
            return burn, tau, True, 0
    worst = float(np.nanmax(tau))
    needed = burn + max(config.min_tau_multiple, config.min_ess / walkers) * worst
    more = int(np.clip(np.ceil(needed) - steps, config.check_every,
                       max(steps, config.check_every)))
    return burn, tau, False, more


def initial_walkers(init: np.ndarray, walkers: int, rng, cov: np.ndarray | None = None,
                    scale: float = 0.5, metres: float = 0.05) -> np.ndarray:
    """(W, n, d) walkers in a ball around ``init`` (n, d).

    Parameters
    ----------
    init : np.ndarray
        The centre, e.g. the MAP estimate.
    walkers : int
        W.
    rng : numpy.random.Generator
    cov : np.ndarray, optional
        (n d, n d) covariance of the flattened configuration (the Laplace
        approximation): the ball is ``N(init, scale^2 cov)``.
    scale : float
        Its multiple of the Laplace standard deviations.
    metres : float
        Without ``cov``, the ball's standard deviation in metres (every coordinate).

    Returns
    -------
    np.ndarray
    """
    init = np.asarray(init, float)
    z = rng.standard_normal((walkers, init.size))
    if cov is None:
        step = metres * z
    else:
        vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
        step = scale * z @ (vecs * np.sqrt(np.maximum(vals, 0.0))).T
    return init[None] + step.reshape((walkers,) + init.shape)


def sample_ensemble(log_prob: Callable[[np.ndarray], float], init: np.ndarray,
                    config: EnsembleConfig = EnsembleConfig(), rng=None,
                    align: bool = True, cov: np.ndarray | None = None,
                    start: np.ndarray | None = None,
                    vectorize: bool = False) -> EnsembleResult:
    """Sample ``log_prob`` of an (n, d) configuration with emcee, walkers started
    around ``init`` (n, d): positions (d = 2) or positions and heights (d = 3, the
    heights then in the walkers too).

    Parameters
    ----------
    log_prob : callable
        Log posterior of one (n, d) configuration, or with ``vectorize`` of a batch
        (W, n, d) returning (W,).
    init : np.ndarray
        The reference (e.g. the MAP): the ball's centre, and the configuration draws
        are aligned to.
    config : EnsembleConfig
    rng : numpy.random.Generator, int or None
        emcee's own generator (a legacy RandomState) is seeded from it, so a seed
        reproduces the run exactly.
    align : bool
        Resolve label switching (:func:`align_samples`) before the moments.
    cov : np.ndarray, optional
        (n d, n d) Laplace covariance that scales the initial ball.
    start : np.ndarray, optional
        (W, n, d) walkers to start from instead (a warm start).
    vectorize : bool
        ``log_prob`` takes a batch.

    Returns
    -------
    EnsembleResult
    """
    rng = as_generator(rng)
    init = _rows(init)
    n, d = init.shape
    dim = d * n
    if n == 0:
        return EnsembleResult(init, np.zeros((0, 0, d)), init, np.zeros((0, d, d)),
                              float("nan"), np.zeros(0), np.zeros((0, d)), np.zeros((0, d)))
    walkers = config.walkers(dim) if start is None else len(start)
    calls = [0]

    if vectorize:
        def flat_log_prob(theta):
            calls[0] += len(theta)
            return np.asarray(log_prob(theta.reshape(len(theta), n, d)), float)
    else:
        def flat_log_prob(theta):
            calls[0] += 1
            return log_prob(theta.reshape(n, d))

    sampler = emcee.EnsembleSampler(walkers, dim, flat_log_prob, vectorize=vectorize,
                                    moves=emcee_moves(config.move))
    legacy = np.random.RandomState(np.random.MT19937(rng.integers(2 ** 32, size=4)))
    if start is None:
        p0 = initial_walkers(init, walkers, rng, cov, config.laplace_scale,
                             config.init_scale).reshape(walkers, dim)
    else:
        p0 = np.asarray(start, float).reshape(walkers, dim)
    state = emcee.State(p0, random_state=legacy.get_state())
    target = config.min_ess
    total = config.burn_in + config.n_steps
    burn, tau, converged = config.burn_in, np.full(dim, np.nan), False
    if target is None:
        sampler.run_mcmc(state, total, progress=False)
    else:
        state = sampler.run_mcmc(state, max(config.burn_in, config.check_every),
                                 progress=False)
        while True:
            steps = sampler.iteration
            burn, tau, converged, more = _convergence(sampler.get_chain(), burn, config)
            if converged:
                break
            if steps - config.burn_in >= config.n_steps:
                break
            state = sampler.run_mcmc(state, min(more, total - steps), progress=False)
    if target is None or sampler.iteration - burn < 2:
        burn = config.burn_in
    chain = sampler.get_chain(discard=burn, thin=config.thin, flat=True)
    lp = sampler.get_log_prob(discard=burn, thin=config.thin, flat=True)
    kept = sampler.iteration - burn
    if target is None or not np.all(np.isfinite(tau)):
        tau = _autocorr(sampler.get_chain(discard=burn)) if kept > 1 else np.full(dim, np.nan)
    ess = walkers * kept / tau
    samples = chain.reshape(-1, n, d)
    last = sampler.get_chain()[-1].reshape(walkers, n, d)
    if align:
        samples = align_samples(samples, init)
        last = align_samples(last, init)
    mean = samples.mean(axis=0)
    cov_out = aligned_covariances(samples)
    return EnsembleResult(init, samples, mean, cov_out,
                          float(np.mean(sampler.acceptance_fraction)), lp,
                          tau.reshape(n, d), ess.reshape(n, d), int(sampler.iteration), burn,
                          converged, last, calls[0])


def sample_positions(model, frame, init: np.ndarray, config: EnsembleConfig = EnsembleConfig(),
                     rng=None, cov: np.ndarray | None = None,
                     start: np.ndarray | None = None) -> EnsembleResult:
    """The posterior of ``len(init)`` people's positions (and heights, when ``init``
    is (n, 3)) in ``frame`` under ``model.log_posterior``, from walkers around
    ``init`` (e.g. the MAP; ``cov`` its Laplace covariance) or from ``start``; the
    walkers' likelihoods are evaluated in batches
    (:class:`~bayestrack.inference.ensemble_kernels.BatchLikelihood`).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    frame : int or bayestrack.models.observation.Observation
        A frame index of the model's recording, or a prepared observation.
    init : np.ndarray
        (n, 2) positions or (n, 3) states with heights, metres: the reference.
    config : EnsembleConfig, optional
        emcee's settings.
    rng : numpy.random.Generator, int or None, optional
        The sampler's generator.
    cov : np.ndarray, optional
        (n d, n d) Laplace covariance that scales the initial ball.
    start : np.ndarray, optional
        (W, n, d) walkers to start from instead (a warm start).

    Returns
    -------
    EnsembleResult
    """
    obs = model.frame(frame)
    init = _rows(init)
    return sample_ensemble(batch_log_posterior(model, obs, len(init)), init, config, rng,
                           cov=cov, start=start, vectorize=True)


def person_tempering(model, obs, centres: np.ndarray, reach: np.ndarray,
                     factors: np.ndarray):
    """``obs`` with each person's likelihood tempered by its own factor: every pixel
    that person ``k`` can cover while within ``reach[k]`` metres of ``centres[k]`` (in
    x and in y; the tallest height it may take in the third column) has its weight
    divided by ``factors[k]``, by the largest factor where several people can cover it.

    One weight per pixel, whoever covers it, so the tempered likelihood is one density
    of the whole configuration, and blocked updates of its people are exact.  With
    the people's images apart it is the product of each person's likelihood to the
    power ``1 / factors[k]``.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The model ``obs`` is prepared for (its cameras and person shape).
    obs : bayestrack.models.observation.Observation
        The observation.
    centres : np.ndarray
        (n, 3) rows ``x, y, h``: the centre of each person's reach and its tallest
        height.
    reach : np.ndarray
        (n,) half-widths of the squares, metres.
    factors : np.ndarray
        (n,) tempering factors, each at least 1.

    Returns
    -------
    bayestrack.models.observation.Observation
        A copy with the weights divided.
    """
    from bayestrack.inference.ensemble_kernels import reach_boxes
    from bayestrack.models.shape import shapes_for_heights

    centres = np.asarray(centres, float).reshape(-1, 3)
    pack = model.pack
    boxes = np.zeros((len(pack), len(centres), 4), dtype=np.int64)
    reach_boxes(pack.proj, pack.dims, np.ascontiguousarray(centres[:, :2]),
                np.asarray(reach, float), shapes_for_heights(model.shape, centres[:, 2]),
                boxes)
    divisor = np.ones(pack.n_pixels)
    for c, image in enumerate(pack.split(divisor)):
        for k, (u0, u1, v0, v1) in enumerate(boxes[c]):
            if u0 <= u1 and v0 <= v1:
                view = image[v0:v1 + 1, u0:u1 + 1]
                np.maximum(view, factors[k], out=view)
    return replace(obs, weight=obs.weight / divisor)


def sample_blocked(model, obs, init: np.ndarray, cov: np.ndarray,
                   factors: np.ndarray | None = None, config: EnsembleConfig = EnsembleConfig(),
                   rng=None, start: np.ndarray | None = None, reach: float = 5.0,
                   min_reach: float = 0.05) -> EnsembleResult:
    """The posterior of ``len(init)`` people sampled person by person (Metropolis within
    Gibbs): W walkers, each a whole configuration; a sweep updates every person in
    turn, in every walker, by one of emcee's moves (``config.move``) on that person's
    coordinates alone, its partners the other walkers' same person, priced against
    the walker's own other people (:class:`~bayestrack.inference.ensemble_kernels.WalkerScenes`:
    only the pixels the person covers are re-rendered).  Each person's posterior terms
    are tempered by ``factors``: its likelihood (:func:`person_tempering`) and its prior
    terms (a pair's distance term by the larger factor of the two), so that the
    posterior sampled is the untempered one to the power ``1 / factor`` where the
    people are apart: its mode stays the untempered posterior's (map's estimate), and
    with map's ``n_eff`` its Laplace covariance is map's shape-bias one, whose Hessian
    holds the prior's curvature as well as the pixels'.

    Each person stays within ``reach`` of its standard deviations (``cov``) of
    ``init`` (a prior truncated far in the tails: it bounds the pixels a person can
    cover, so the tempering is per pixel, and keeps each slot on its person, so the
    draws need no alignment).  The run stops by the rule of :class:`EnsembleConfig`,
    a sweep counting as a step.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior (at the level ``obs`` is of).
    obs : bayestrack.models.observation.Observation
        The observation, prepared for ``model``.
    init : np.ndarray
        (n, 2) positions or (n, 3) states with heights: the centre (e.g. the MAP).
    cov : np.ndarray
        (n, d, d) per-person covariances (e.g. map's): the initial walkers' shape and
        the reach's unit.
    factors : np.ndarray, optional
        (n,) tempering of each person's likelihood and prior terms (default: none).
    config : EnsembleConfig, optional
        Walkers, move and stopping rule (``n_walkers`` default ``max(16, 2 d + 2)``).
    rng : numpy.random.Generator, int or None, optional
        The sampler's generator.
    start : np.ndarray, optional
        (W, n, d) walkers to start from (a warm start), moved into the reach.
    reach : float, optional
        The truncation, in standard deviations of ``cov``.
    min_reach : float, optional
        The truncation's least half-width, metres (and metres of height): an
        untempered posterior is wider than its Laplace approximation (the likelihood is
        rough at the pixel scale).

    Returns
    -------
    EnsembleResult
    """
    from bayestrack.inference.ensemble_kernels import WalkerScenes

    rng = as_generator(rng)
    init = _rows(init)
    n, d = init.shape
    if n == 0:
        return EnsembleResult(init, np.zeros((0, 0, d)), init, np.zeros((0, d, d)),
                              float("nan"), np.zeros(0), np.zeros((0, d)), np.zeros((0, d)))
    cov = np.asarray(cov, float).reshape(n, d, d)
    factors = np.ones(n) if factors is None else np.asarray(factors, float).reshape(n)
    half = np.maximum(reach * np.sqrt(np.maximum(np.einsum("nii->ni", cov), 0.0)), min_reach)
    lo, hi = init - half, init + half
    if d == 3:  # within the height prior's support: a walker outside has no energy
        h0, h1 = model.prior.height.range
        lo[:, 2], hi[:, 2] = np.maximum(lo[:, 2], h0), np.minimum(hi[:, 2], h1)
    height = init[:, 2] + half[:, 2] if d == 3 else np.full(n, model.shape.height)
    obs = person_tempering(model, obs, np.column_stack([init[:, :2], height]),
                           half[:, :2].max(axis=1), factors)
    if start is None:
        W = config.walkers(d)
        z = rng.standard_normal((W, n, d))
        chol = np.linalg.cholesky(cov + 1e-12 * np.eye(d))
        X = init + config.laplace_scale * np.einsum("nij,wnj->wni", chol, z)
    else:
        X = np.array(start, float).reshape(-1, n, d)
        W = len(X)
    # strictly inside the truncation, where the chain can start
    X = np.clip(X, lo + 1e-3 * half, hi - 1e-3 * half)

    scenes = WalkerScenes(model, obs, X, factors)
    kinds = BLOCK_MOVES[config.block_move]
    g0 = 2.38 / np.sqrt(2 * d)  # ter Braak's DE scale for the block's d coordinates
    # the independence proposal: a t around init, T_SCALE times cov's sd (the sampled
    # sd is about 1.7 times map's Laplace one; the t's tails are the heavier)
    if "laplace" in kinds:
        t_cov = T_SCALE ** 2 * cov + 1e-12 * np.eye(d)
        t_chol, t_prec = np.linalg.cholesky(t_cov), np.linalg.inv(t_cov)

    def log_t(Y):  # (h, n) log density of the proposal, up to a constant
        e = Y - init
        return -0.5 * (T_DOF + d) * np.log1p(np.einsum("hni,nij,hnj->hn", e, t_prec, e) /
                                              T_DOF)
    chain, energies = [], []
    rows, blocks = np.arange(W), np.arange(n)[None]

    def sweep():
        halves = rng.permutation(W) % 2
        for split in (0, 1):
            sel, comp = rows[halves == split], rows[halves != split]
            X, h = scenes.states, len(sel)
            own, log_factor = X[sel], np.zeros((h, n))
            kind = kinds[int(rng.integers(len(kinds)))]
            j = rng.integers(len(comp), size=(h, n))
            partner = X[comp[j], blocks]
            if kind == "stretch":  # Goodman & Weare, a = 2
                z = (rng.random((h, n)) + 1.0) ** 2 / 2.0
                q = partner + z[..., None] * (own - partner)
                log_factor = (d - 1) * np.log(z)
            elif kind == "laplace":  # independence proposals from a Student t
                z = np.einsum("nij,hnj->hni", t_chol, rng.standard_normal((h, n, d)))
                q = init + z / np.sqrt(rng.chisquare(T_DOF, (h, n, 1)) / T_DOF)
                log_factor = log_t(own) - log_t(q)
            else:  # differential evolution, the pair drawn from the other half
                other = X[comp[(j + rng.integers(1, len(comp), size=(h, n))) % len(comp)],
                          blocks]
                gamma = g0 * (1.0 + 1e-5 * rng.standard_normal((h, n, 1)))
                q = own + gamma * (partner - other)
            scenes.sweep(sel, q, log_factor, np.log(rng.random((h, n))), lo, hi)
        chain.append(scenes.states.reshape(W, -1).copy())
        energies.append(scenes.cost + scenes.prior_energy)

    def run(sweeps):
        for _ in range(sweeps):
            sweep()

    burn, tau, converged = config.burn_in, np.full(n * d, np.nan), False
    total = config.burn_in + config.n_steps
    if config.min_ess is None:
        run(total)
    else:
        run(max(config.burn_in, config.check_every))
        while True:
            burn, tau, converged, more = _convergence(np.asarray(chain), burn, config)
            if converged or len(chain) - config.burn_in >= config.n_steps:
                break
            run(min(more, total - len(chain)))
    full = np.asarray(chain)
    if config.min_ess is None or len(full) - burn < 2:
        burn = config.burn_in
    kept = len(full) - burn
    if config.min_ess is None or not np.all(np.isfinite(tau)):
        tau = _autocorr(full[burn:]) if kept > 1 else np.full(n * d, np.nan)
    samples = full[burn::config.thin].reshape(-1, n, d)
    # the tempered posterior's energy, less the count prior and the position prior's
    # normaliser (constant at a fixed count): untempered, model.log_posterior
    prior = model.prior
    constant = prior.log_count_prior(n) - \
        n * prior.log_position_normaliser(model.area, model.observation_model.energy_scale)
    lp = constant - scenes.empty_cost - np.asarray(energies)[burn::config.thin].ravel()
    return EnsembleResult(init, samples, samples.mean(axis=0), aligned_covariances(samples),
                          float(scenes.accepted.mean() / len(full)), lp, tau.reshape(n, d),
                          (W * kept / tau).reshape(n, d), len(full), burn, converged,
                          scenes.states.copy(), int(len(full) * n * W))


def batch_log_prior(model, states: np.ndarray) -> np.ndarray:
    """(W,) :meth:`SceneModel.log_prior <bayestrack.models.SceneModel.log_prior>` of W
    configurations (W, n, d) of one count, in one call
    (:func:`~bayestrack.models.priors.scene_prior_energies`: the same terms, count
    prior and position normaliser, box, distance and hard core, and the height prior
    where d = 3).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The model whose prior is computed.
    states : np.ndarray
        (W, n, d) configurations: positions (d = 2) or with heights (d = 3), metres.

    Returns
    -------
    np.ndarray
        (W,) log priors (``-inf`` outside the prior's support).
    """
    S = np.ascontiguousarray(states, dtype=np.float64)
    W, n = S.shape[:2]
    prior, scale = model.prior, model.observation_model.energy_scale
    lp = prior.log_count_prior(n) - n * prior.log_position_normaliser(model.area, scale)
    # the one prior-energy kernel (every term, the hard core's too), one call per batch
    energy = np.empty(W)
    scene_prior_energies(S, *model.prior_params(), energy)
    return lp - energy


def batch_log_posterior(model, obs, n: int) -> Callable[[np.ndarray], np.ndarray]:
    """``f(states) -> (W,)``: :meth:`SceneModel.log_posterior
    <bayestrack.models.SceneModel.log_posterior>` of W configurations
    (W, n, d) of ``n`` people on ``obs`` (:func:`batch_log_prior`, and the
    likelihoods in one :class:`~bayestrack.inference.ensemble_kernels.BatchLikelihood`
    call).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    obs : bayestrack.models.observation.Observation
        The frame's observation.
    n : int
        People in every configuration.

    Returns
    -------
    callable
        ``f(states)`` of (W, n, d) configurations returning (W,) log posteriors
        (``-inf`` where the prior is zero).
    """
    from bayestrack.inference.ensemble_kernels import BatchLikelihood

    batch = BatchLikelihood(model, obs, n)

    def log_post(states):
        lp = batch_log_prior(model, states)
        ok = np.isfinite(lp)
        out = np.full(len(states), -np.inf)
        if ok.any():
            out[ok] = lp[ok] + batch.log_likelihoods(states[ok])
        return out
    return log_post


@dataclass(frozen=True)
class EnsembleTrackConfig:
    """Settings of the ``ensemble`` method.

    ``sampler`` is emcee's (:class:`EnsembleConfig`); ``map`` the MAP engine whose
    estimate (its count when ``people`` is not given, and its covariance) the walkers
    start around; ``link_gate`` (metres) links frames into tracks.

    ``level`` is the pyramid level the walkers are evaluated at (``None``: the first
    at which every camera is at most ``max_width`` pixels wide,
    :func:`~bayestrack.models.scene.auto_level`).  The level's observation is the
    masked ``pyrDown`` reduction of :class:`~bayestrack.inference.map_engine.ScenePyramid`,
    whose weights count a coarse pixel as the four it stands for, so the level's
    posterior has the full image's curvature at a quarter of the pixels (level 1).
    Its blur still moves the posterior: cameras 376 pixels wide sampled at level 2
    (94 wide, ``max_width`` 100 before) put the means 0.8 cm from map's estimate
    (median; 60-63 % within 1 cm) and 2.4 cm from the truth (map's 2.1-2.2), at
    level 1 0.5 cm (78-90 %) and 1.9-2.2 cm, for 1.0-1.3 times the time (the user
    guide's ensemble page).

    ``tempering`` is the likelihood temperature of the position posterior per pixel
    of the sampling level (``None``: the model's :attr:`ObservationModel.tempering
    <bayestrack.models.ObservationModel.tempering>` of full-resolution pixels: the
    posterior map maximises).  The blocked scheme tempers each person by its
    shape-bias factor on top of it.  What was measured with it on realistic
    simulations is in the user guide's ensemble page.

    ``motion`` moves the previous frame's walkers to the next frame (a warm start):
    its prediction starts the MAP, and the walkers keep their spread, widened by the
    motion's noise over the frame gap.  ``warm`` switches the warm start off.

    Parameters
    ----------
    sampler : EnsembleConfig, optional
        emcee's settings.
    map : bayestrack.inference.map_engine.MapConfig, optional
        The MAP engine's settings (the reference, and the count when not given).
    link_gate : float, optional
        The linking gate, metres.
    level : int or None, optional
        The pyramid level of sampling (``None``: from ``max_width``).
    max_width : int, optional
        Widest camera image at the automatic level, pixels.
    tempering : float or None, optional
        Likelihood temperature per pixel of the level, in (0, 1].
    motion : bayestrack.tracking.motion.ConstantVelocityModel, optional
        The motion model of the warm start.
    warm : bool, optional
        Start each frame from the previous frame's walkers.
    scheme : {"auto", "blocked", "joint"}, optional
        Person by person (:func:`sample_blocked`) or emcee on the whole configuration
        (:func:`sample_positions`, the engine before); ``"auto"``: :attr:`resolved_scheme`.
    effective_pixels : float or None, optional
        The blocked scheme's shape-bias tempering: each person's likelihood and prior
        terms divided by :func:`~bayestrack.models.tempering.shape_bias_factor` of its
        pixels with this ``n_eff``.  The default,
        :data:`~bayestrack.models.tempering.SAMPLED_SHAPE_BIAS_PIXELS` (0.1), is not
        map's 0.03: map's is calibrated on its Laplace covariance, which is narrower
        than the sampled posterior of a pixel-rough likelihood, and this one on the
        sampled posterior's own coverage (see :mod:`bayestrack.models.tempering`).
        ``SHAPE_BIAS_PIXELS`` samples the posterior whose Laplace approximation map
        reports; None: untempered.
    reach : float, optional
        The blocked scheme's truncation, in standard deviations of map's covariance.
    views : bool, optional
        Weigh each person's views in the reported spread (the blocked scheme, when
        map's covariance weighs them, ``map.view_pixels``): each person's draws about
        its mean mapped by :func:`~bayestrack.models.tempering.view_reshaping`, from
        the one factor it was sampled with to map's weights of its views; False
        reports the draws as sampled (their 50 % ellipses over-cover).
    """

    sampler: EnsembleConfig = field(default_factory=EnsembleConfig)
    map: MapConfig = field(default_factory=MapConfig)
    link_gate: float = 0.75
    level: int | None = None
    max_width: int = 200
    tempering: float | None = None
    motion: ConstantVelocityModel = field(default_factory=ConstantVelocityModel)
    warm: bool = True
    scheme: str = "auto"
    effective_pixels: float | None = SAMPLED_SHAPE_BIAS_PIXELS
    reach: float = 5.0
    views: bool = True

    def __post_init__(self):
        if self.tempering is not None and not 0 < self.tempering <= 1:
            raise ValueError("EnsembleTrackConfig.tempering must be in (0, 1]")
        if self.scheme not in ("auto", "blocked", "joint"):
            raise ValueError("EnsembleTrackConfig.scheme must be 'auto', 'blocked' or 'joint'")
        if self.effective_pixels is not None and not self.effective_pixels > 0:
            raise ValueError("EnsembleTrackConfig.effective_pixels must be positive or None")

    @property
    def resolved_scheme(self) -> str:
        """The scheme run: ``scheme``, or with ``"auto"`` the blocked one, on either
        loss: on the Gaussian one as it is and on the robust one on the Gaussian
        likelihood of the pixels map's estimate explains
        (:meth:`MapEngine.inlier_observation
        <bayestrack.inference.map_engine.MapEngine.inlier_observation>`: the robust
        likelihood tempered by its weights is nearly the truncated prior, measured in
        the user guide's ensemble page).  ``"joint"`` samples the model's own
        likelihood, robust or not.

        Returns
        -------
        str
            ``"blocked"`` or ``"joint"``.
        """
        return "blocked" if self.scheme == "auto" else self.scheme


def tempered(obs, factor: float):
    """``obs`` with every pixel's weight times ``factor`` (a likelihood temperature).

    Parameters
    ----------
    obs : bayestrack.models.observation.Observation
        The observation.
    factor : float
        The weights' multiple.

    Returns
    -------
    bayestrack.models.observation.Observation
        A copy with the weights scaled (``obs`` itself when ``factor`` is 1).
    """
    return obs if factor == 1.0 else replace(obs, weight=obs.weight * factor)


def laplace_covariance(model, obs, X: np.ndarray, damping: float = 1e-9) -> np.ndarray:
    """(n d, n d) Laplace covariance of the flattened configuration ``X`` (n, d) under
    ``model`` on ``obs``: the inverse of the Gauss-Newton Hessian of the pixels and
    the priors (:mod:`bayestrack.models.jacobian`), damped relative to its diagonal.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    obs : bayestrack.models.observation.Observation
        The frame's observation.
    X : np.ndarray
        (n, 2) positions or (n, 3) states with heights, metres (e.g. the MAP).
    damping : float, optional
        Added to the Hessian's diagonal, relative to it (at least 1 per entry).

    Returns
    -------
    np.ndarray
        (n d, n d) covariance, square metres.
    """
    from bayestrack.models.jacobian import pixel_normal_equations, prior_normal_equations

    X = _rows(X)
    n, d = X.shape
    r = model.renderer(obs, capacity=max(n, model.prior.max_people), shared=False)
    r.set_people(X)
    H = pixel_normal_equations(r, heights=d == 3)[0][:n * d, :n * d]
    H = H + prior_normal_equations(model, X if d == 3 else X[:, :2])[0]
    H = H + damping * np.diag(np.maximum(np.diag(H), 1.0))
    return np.linalg.inv(H)


def reshaped(samples: np.ndarray, mean: np.ndarray, cov: np.ndarray, A: np.ndarray,
             centre: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draws (S, n, d), their mean (n, d) and per-person covariances (n, d, d) with each
    person's first ``k`` coordinates' deviations from ``centre`` (n, d; default their
    ``mean``) mapped by ``A`` (n, k, k).

    Parameters
    ----------
    samples : np.ndarray
        (S, n, d) aligned draws.
    mean : np.ndarray
        (n, d) their means.
    cov : np.ndarray
        (n, d, d) their covariances.
    A : np.ndarray
        (n, k, k) one linear map per person, k <= d.
    centre : np.ndarray, optional
        (n, d) the point the draws are mapped about (the posterior's mode, where a
        spread's scale is a likelihood's temperature: the mean's offset from it then
        scales with the spread); default ``mean``, which then stays.

    Returns
    -------
    tuple of np.ndarray
        The mapped draws, their mean (``c + B (mean - c)``) and their covariances
        (``B cov B^T``), ``B`` being ``A`` on the first ``k`` coordinates and the
        identity on the rest.
    """
    n, d = mean.shape
    k = A.shape[-1]
    B = np.broadcast_to(np.eye(d), (n, d, d)).copy()
    B[:, :k, :k] = A
    c = mean if centre is None else np.asarray(centre, float).reshape(n, d)
    out = c[None] + np.einsum("nij,snj->sni", B, samples - c[None])
    return out, c + np.einsum("nij,nj->ni", B, mean - c), B @ cov @ np.swapaxes(B, 1, 2)


class EnsembleAdapter:
    """The ``ensemble`` method's :class:`~bayestrack.inference.base.Engine`.

    Per frame: the MAP (:class:`~bayestrack.inference.map_engine.MapEngine`, at
    ``people`` when given, else at the count it finds; warm-started from the motion
    model's prediction) is the reference and fixes the count; the walkers
    start in a ball around it scaled by its Laplace covariance (first frame, a change
    of count) or from the previous frame's walkers moved by the motion model, and
    emcee runs until every coordinate has ``sampler.min_ess`` effective samples.
    Each person's estimate is the posterior mean with its covariance, linked into
    tracks by :class:`~bayestrack.inference.base.Linker`.

    The model is the ``map`` method's (:data:`~bayestrack.inference.map_engine.MAP_MODEL`,
    the robust loss): one posterior, of which the map fit inside the engine reports
    the mode and its calibrated covariance and the ensemble the samples.  The robust
    likelihood tempered by its weights holds a person barely more than the prior does
    (its outlier floor is not tempered), and the blocked sampler did not mix on it
    (min ESS 16 against 217, seed 0 at 376 x 240), so on that loss the walkers sample
    the Gaussian likelihood of the pixels map's estimate explains
    (:meth:`MapEngine.inlier_observation
    <bayestrack.inference.map_engine.MapEngine.inlier_observation>`, the mixture's E
    step at the mode: its mode is map's, and the foreground nobody explains does not
    pull them).  On the Gaussian loss (the paper's, the common default, the
    ensemble's own before) they sample it as it is.  Each person is tempered by a
    shape-bias factor with ``effective_pixels`` (0.1 against map's 0.03), calibrated
    on the sampled posterior's coverage: at map's the ellipses cover 1.00 where
    map's cover 0.9 (:mod:`bayestrack.models.tempering`).  The draws reported are
    then weighed by view as map's covariance is (``views``): on the Gaussian loss by
    :func:`~bayestrack.models.tempering.view_reshaping`, on the inliers' likelihood
    their own covariance mapped onto map's reported one about map's estimate
    (:meth:`_view_reshaping`).
    Through the command line (5 people, 376 x 240, 20 frames, seeds 0-7) the
    Gaussian loss put the means 1.8 cm from map's (median; 24 % within 1 cm) with
    MOTP 1.85-4.74 cm and MOTA 0.93 on seed 1, and its ellipses covered 0.67 / 0.96
    (50 % / 90 %) only because the fitted sensor noise widened the draws where its
    errors had grown more than map's covariance allows (map on the Gaussian loss:
    0.21-0.40 / 0.57-0.75); now they are 0.5 cm from map's (81 % within 1 cm), MOTA
    1.00, MOTP 0.94-2.55 cm (map's 1.05-2.35), coverage 0.54 / 0.92 (0.57 / 0.94 on
    seeds 8-15, 0.55 / 0.93 on crowds of 8).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : EnsembleTrackConfig, optional
        The settings.
    rng : numpy.random.Generator, int or None, optional
        The generator of the walkers.
    """

    def __init__(self, model, config: EnsembleTrackConfig = EnsembleTrackConfig(), rng=None):
        self.model = model
        self.config = config
        self.rng = as_generator(rng)
        # On the robust loss the blocked walkers sample the Gaussian likelihood of the
        # pixels map's estimate explains (inlier_observation): its mode is map's.
        self.scheme = config.resolved_scheme
        self.inliers = model.observation_model.loss == "robust" and self.scheme == "blocked"
        self.sampled = model.with_loss("gaussian") if self.inliers else model
        self.pyramid = ScenePyramid(self.sampled)
        self.level = config.level if config.level is not None else \
            auto_level(model.rig, config.max_width)
        tau = model.observation_model.tempering
        self.tempering = tau if config.tempering is None else config.tempering
        # The pyramid counts a coarse pixel as the 4^level it stands for; a tempering
        # of the ensemble's own is per pixel of the level it samples at, so that one
        # value means the same for a recording of any resolution (the levels chosen
        # by max_width have about the same pixels).
        self._factor = self.tempering / tau if config.tempering is None else \
            self.tempering / (tau * 4.0 ** self.level)

    def level_problem(self, frame):
        """``(model, observation)`` the walkers are evaluated on: the frame (an index,
        or the observation the walkers sample at full resolution) at ``level``,
        tempered."""
        obs = self.sampled.frame(frame)
        return (self.pyramid.level_model(self.level),
                tempered(self.pyramid.reduce(obs, self.level), self._factor))

    def _blocked_tempering(self, mapper: MapEngine, obs: Observation, X: np.ndarray):
        """``(cov, factors)`` of the blocked scheme at map's estimate, the state ``X``
        (n, d), on ``obs`` (full resolution, the likelihood the walkers sample): each
        person's :func:`~bayestrack.models.tempering.shape_bias_factor` with
        ``effective_pixels``, and each person's block of the covariance of the state
        (positions and fitted height, :func:`laplace_covariance` at full resolution
        times the factor: the Laplace approximation of the tempered posterior).  Not
        ``est.height_sd``: that is the measured stature's
        (:func:`~bayestrack.inference.base.report_statures`), not the fitted
        height's."""
        n, d = X.shape
        if not n:
            return np.zeros((0, d, d)), np.zeros(0)
        om = self.sampled.observation_model
        pixels = mapper.person_pixels(obs, X)
        factors = shape_bias_factor(pixels, loss_pixels(self.config.effective_pixels, om.loss),
                                    om.tempering)
        C = laplace_covariance(self.sampled.with_shape(mapper.shape), obs, X
                               ).reshape(n, d, n, d)
        cov = C[np.arange(n), :, np.arange(n), :]
        return cov * factors[:, None, None], factors

    def _view_reshaping(self, mapper: MapEngine, frame, X: np.ndarray, est: FrameEstimate,
                        res: EnsembleResult) -> np.ndarray | None:
        """(n, 2, 2) each person's map from the spread sampled (``res``) to the one
        reported, at map's estimate ``X`` (its :class:`FrameEstimate` ``est``); None
        where the spread is reported as sampled.  On the Gaussian loss
        :func:`~bayestrack.models.tempering.view_reshaping` of its position, with map's
        view and single-factor ``n_eff``: the sampled spread's ratio to its Laplace
        approximation is kept.  On the inliers' likelihood (the robust loss) the draws'
        own covariance is mapped onto map's reported one (the robust loss's views,
        calibrated on it): there the ratio of the sampled spread to its Laplace
        approximation follows the pixels' weights, not the errors (on one frame, 376 x
        240, 5 people, seeds 0-1: 0.7-0.8 in sd with the noise at ``sigma`` and 0.9-1.1
        with it fitted from a recording), and the errors are the shape bias map's
        views measure, so the draws keep their shape and take map's scale.  They are
        mapped about map's estimate, the mode the tempering widened them about, so the
        mean's offset from it shrinks with the spread (about the mean, on the real
        oak-topview recording the means stayed 5.7 cm from map's estimate, the median,
        under ellipses of 1.2 cm sd: the offset of a spread 7.7 cm wide)."""
        mc = self.config.map
        if not self.config.views or mc.view_pixels is None or mc.effective_pixels is None \
                or not len(X) or self.config.effective_pixels is None:
            return None
        if self.inliers:
            return covariance_reshaping(est.covariances, res.cov[:, :2, :2])
        views, prior, pixels, seen = mapper.view_information(self.model.frame(frame), X)
        om = self.model.observation_model
        return view_reshaping(views, prior, pixels, seen, loss_pixels(mc.view_pixels, om.loss),
                              loss_pixels(mc.effective_pixels, om.loss), om.tempering,
                              mc.seen_exponent, mc.dogleg.damping, coordinates=2)

    def _warm_start(self, previous, X: np.ndarray, dt: float, rng) -> np.ndarray | None:
        """The previous frame's walkers (aligned, W x n x d) moved to ``X``: each
        person's walkers keep their offsets from the old mean, plus the motion
        model's position noise over ``dt``; ``None`` when the count changed."""
        walkers, mean, _ = previous
        if walkers is None or walkers.shape[1:] != X.shape:
            return None
        cols, rows = link(X[:, :2], mean[:, :2], np.inf)
        moved = walkers[:, rows] - mean[rows]
        Q = self.config.motion.noise_covariance(dt)[:2, :2]
        moved[..., :2] += rng.standard_normal(moved.shape[:2] + (2,)) @ \
            np.linalg.cholesky(Q + 1e-12 * np.eye(2)).T
        out = np.empty_like(moved)
        out[:, cols] = moved + X[cols][None]
        return out

    def run(self, frames, people: int | None = None):
        model, cfg = self.model, self.config
        linker = Linker(cfg.link_gate, max_gap=2)
        ens_rng = self.rng
        heights = cfg.map.heights
        mapper = MapEngine(model, cfg.map)
        scheme = self.scheme
        previous = (None, None, None)  # walkers, mean, frame
        velocity = None
        fps = model.rig.fps or 10.0
        for f in frames:
            _, mean, last = previous
            dt = 1.0 / fps
            if last is not None and not isinstance(f, Observation):
                dt = max(abs(int(f) - int(last)), 1) / fps
            predicted = None
            if mean is not None and cfg.warm and people in (None, len(mean)):
                predicted = mean.copy()
                if velocity is not None and velocity.shape == (len(mean), 2):
                    F = cfg.motion.transition_matrix(dt)
                    xv = np.column_stack([mean[:, :2], velocity]) @ F.T
                    predicted[:, :2] = xv[:, :2]
            est = mapper.fit(f, people=people, init=predicted)
            X = est.state if heights else est.positions
            sampled = self.model.frame(f)
            if self.inliers:
                sampled = mapper.inlier_observation(sampled, X)
            lm, lo = self.level_problem(sampled)
            # map's fitted girth: the walkers sample the posterior map maximised
            lm = lm.with_shape(mapper.shape)
            start = None
            if cfg.warm and last is not None:
                start = self._warm_start(previous, X, dt, ens_rng)
            if scheme == "blocked":
                cov, factors = self._blocked_tempering(mapper, sampled, X)
                res = sample_blocked(lm, lo, X, cov, factors, cfg.sampler, ens_rng,
                                     start=start, reach=cfg.reach)
            else:
                cov = laplace_covariance(lm, lo, X) if start is None and len(X) else None
                res = sample_positions(lm, lo, X, cfg.sampler, ens_rng, cov=cov,
                                       start=start)
            velocity = None
            if mean is not None and len(mean) == len(res.mean) and len(mean):
                cols, rows = link(res.mean[:, :2], mean[:, :2], np.inf)
                velocity = np.zeros((len(mean), 2))
                velocity[cols] = (res.mean[cols, :2] - mean[rows, :2]) / dt
            previous = (res.walkers, res.mean, f)
            samples, mean, cov = res.samples, res.mean, res.cov
            A = self._view_reshaping(mapper, f, X, est, res) if scheme == "blocked" else None
            if A is not None:
                # on the inliers' likelihood about map's estimate, the mode the tempering
                # widened the spread about (see _view_reshaping)
                samples, mean, cov = reshaped(res.samples, res.mean, res.cov, A,
                                              res.reference if self.inliers else None)
            posterior = Posterior(samples=list(samples),
                                  diagnostics={"acceptance": res.acceptance,
                                               "ess": res.min_ess, "steps": res.steps,
                                               "converged": res.converged,
                                               "tempering": self.tempering,
                                               "warm": start is not None,
                                               "level": self.level, "scheme": scheme,
                                               "views": A is not None},
                                  result=res)
            mean = mean.reshape(len(mean), X.shape[1])
            cov = cov.reshape(len(mean), mean.shape[1], mean.shape[1])
            hs = mean[:, 2] if mean.shape[1] == 3 else None
            height_sd = np.sqrt(np.maximum(cov[:, 2, 2], 0.0)) if hs is not None else None
            yield report_statures(
                FrameEstimate(f if not isinstance(f, Observation) else -1, mean[:, :2],
                              linker(mean[:, :2]), cov[:, :2, :2],
                              np.full(len(mean), np.nan), heights=hs,
                              height_sd=height_sd, posterior=posterior,
                              girths=np.full(len(mean), mapper.girth)), model, f)


METHOD = register(Method("ensemble", "the posterior of positions and heights at a fixed "
                                     "count (--people N, or map's), sampled around map's "
                                     "estimate",
                         engine=EnsembleAdapter, config=EnsembleTrackConfig,
                         model_defaults=MAP_MODEL))
