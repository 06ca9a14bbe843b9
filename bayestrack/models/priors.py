"""Priors of the generative scene model (first paper, eqs. 8, 9, 11-12), and the
prior on the number of people used when the count is unknown.

The paper writes the MAP objective as a sum of squared depth residuals (m^2) plus
``alpha E_box + beta E_dist (+ gamma E_time)``.  The scene model works in
log-probability units, where the data term is that sum divided by ``2 sigma^2``; the
prior energies are divided by the same ``2 sigma^2`` so that the paper's relative
weights are kept exactly (``energy_scale`` below).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.special import gammaln, ndtr

from bayestrack.geometry import Area

__all__ = ["ScenePrior", "HeightPrior", "height_log_pdf", "box_energy", "distance_energy",
           "temporal_energy", "temporal_gamma", "person_prior_energy", "scene_prior_energy",
           "candidate_prior_energies", "scene_prior_energies"]


@njit(cache=True)
def height_log_pdf(h, params):
    """log density of one height ``h`` under the mixture of :class:`HeightPrior`
    (``params`` from :meth:`HeightPrior.params`), and its derivative in ``h``;
    ``(-inf, 0)`` outside the truncation range.  The one implementation: numpy
    callers go through :meth:`HeightPrior.log_pdf`, jitted engines call it directly."""
    w_adult, mean, sd, log_norm, w_child, c_lo, c_hi, lo, hi = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6],
        params[7], params[8])
    if not (lo <= h <= hi):
        return -np.inf, 0.0
    z = (h - mean) / sd
    adult = w_adult * math.exp(-0.5 * z * z - log_norm)
    child = w_child / (c_hi - c_lo) if c_lo <= h <= c_hi else 0.0
    p = adult + child
    if p <= 0.0:
        return -np.inf, 0.0
    return math.log(p), -adult * z / sd / p


@njit(cache=True)
def prior_height(u_component, u_child, z, params):
    """One height of the :class:`HeightPrior` mixture (``params`` from
    :meth:`HeightPrior.params`) from a uniform that picks the component, a uniform
    for a child's height and a standard normal for an adult's; ``nan`` for an adult
    outside the truncation range (the caller draws again: rejection).  The one
    sampler of the prior: numpy callers go through :meth:`HeightPrior.sample`, the
    birth's height proposal calls it from its own kernel."""
    mean, sd, w_child, c_lo, c_hi, lo, hi = (params[1], params[2], params[4], params[5],
                                             params[6], params[7], params[8])
    if u_component < w_child:
        return c_lo + (c_hi - c_lo) * u_child
    h = mean + sd * z
    return h if lo <= h <= hi else np.nan


@njit(cache=True)
def _prior_heights(u, z, params, out):
    """``out[k]`` from ``u[:, k]`` and ``z[k]`` by :func:`prior_height`; returns how
    many were rejected (``nan``)."""
    missing = 0
    for k in range(out.shape[0]):
        out[k] = prior_height(u[0, k], u[1, k], z[k], params)
        missing += math.isnan(out[k])
    return missing


@njit(cache=True)
def _height_log_pdfs(h, params, out, slope):
    for i in range(h.shape[0]):
        out[i], slope[i] = height_log_pdf(h[i], params)


@njit(cache=True)
def person_prior_energy(state, others, params, height_params):
    """The prior energy of the terms involving one person: its box term (eq. 8), the
    distance terms (eq. 9, on inverse distance, zero beyond ``delta``) of its pairs
    with the rows of ``others`` (m, >= 2; only x, y are read) and, when ``state`` has
    a height (``state[2]``), ``-log p(h)`` of the height prior.

    The one implementation of the scene prior's energy: every engine, and the numpy
    functions below, go through it.  ``params`` is :meth:`ScenePrior.params`
    (``xmin, xmax, ymin, ymax, alpha, beta, delta, scale, hard_core``): the box and
    distance energies are the paper's (m^2 of depth residual) divided by ``scale``
    (the observation model's ``2 sigma^2``, so that the result is in log-probability
    units); a pair closer than ``hard_core`` metres has infinite energy;
    ``height_params`` is :meth:`HeightPrior.params`."""
    xmin, xmax, ymin, ymax = params[0], params[1], params[2], params[3]
    alpha, beta, delta, scale = params[4], params[5], params[6], params[7]
    hard_core = params[8]
    x, y = state[0], state[1]
    ox = max(xmin - x, 0.0) + max(x - xmax, 0.0)
    oy = max(ymin - y, 0.0) + max(y - ymax, 0.0)
    e = alpha * (ox * ox + oy * oy)
    if beta != 0.0 or hard_core > 0.0:
        for j in range(others.shape[0]):
            d = max(math.hypot(x - others[j, 0], y - others[j, 1]), 1e-3)
            if d < hard_core:
                return np.inf
            if beta != 0.0 and d < delta:
                r = 1.0 / d - 1.0 / delta
                e += beta * (r * r)
    e /= scale
    if state.shape[0] == 3:
        e -= height_log_pdf(state[2], height_params)[0]
    return e


@njit(cache=True, nogil=True)
def scene_prior_energy(X, params, height_params):
    """The prior energy of a whole configuration ``X`` (n, 2), or (n, 3) with heights:
    :func:`person_prior_energy` of each person with the people after it (every pair
    once)."""
    e = 0.0
    for i in range(X.shape[0]):
        e += person_prior_energy(X[i], X[i + 1:], params, height_params)
    return e


@njit(cache=True)
def candidate_prior_energies(candidates, others, params, height_params, out):
    """:func:`person_prior_energy` of one person at each row of ``candidates`` (N, 2),
    or (N, 3) with heights, with the same ``others``, into ``out`` (N,)."""
    for i in range(candidates.shape[0]):
        out[i] = person_prior_energy(candidates[i], others, params, height_params)


@njit(cache=True)
def scene_prior_energies(states, params, height_params, out):
    """:func:`scene_prior_energy` of each configuration of ``states`` (W, n, 2), or
    (W, n, 3) with heights, into ``out`` (W,): many walkers' priors in one call."""
    for w in range(states.shape[0]):
        out[w] = scene_prior_energy(states[w], params, height_params)


def _energy_params(xmin=-np.inf, xmax=np.inf, ymin=-np.inf, ymax=np.inf, alpha=0.0,
                   beta=0.0, delta=1.0, scale=1.0, hard_core=0.0) -> np.ndarray:
    return np.array([xmin, xmax, ymin, ymax, alpha, beta, delta, scale, hard_core],
                    dtype=np.float64)


#: a height prior's parameters for the calls that pass positions only (never read)
_NO_HEIGHTS = np.zeros(9)


def _positions(X) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(X, dtype=np.float64).reshape(-1, 2))


def box_energy(X: np.ndarray, area: Area) -> float:
    """Eq. 8: squared hinge distance of every position outside the area rectangle.

    Parameters
    ----------
    X : array_like, shape (n, 2)
        Positions, metres.
    area : bayestrack.geometry.Area
        The area.

    Returns
    -------
    float
        The energy.
    """
    params = _energy_params(area.xmin, area.xmax, area.ymin, area.ymax, alpha=1.0)
    return float(scene_prior_energy(_positions(X), params, _NO_HEIGHTS))


def box_residuals(X: np.ndarray, area: Area) -> tuple[np.ndarray, np.ndarray]:
    """Residuals r (2n,) with ``sum(r^2) = box_energy`` and their diagonal Jacobian."""
    X = np.ascontiguousarray(np.asarray(X, dtype=float).reshape(-1, 2))
    r, d = np.empty(X.size), np.empty(X.size)
    _box_terms(X, float(area.xmin), float(area.ymin), float(area.xmax), float(area.ymax), r, d)
    return r, d


@njit(cache=True)
def _box_terms(X, xmin, ymin, xmax, ymax, r, d):
    """:func:`box_residuals` into ``r`` and ``d``: the distance outside the box per
    coordinate (signed, 0 inside) and 1 where it is outside (the optimisers ask for
    it every round: one call, not a dozen numpy ones)."""
    for k in range(X.shape[0]):
        for c in range(2):
            below = (xmin if c == 0 else ymin) - X[k, c]
            above = X[k, c] - (xmax if c == 0 else ymax)
            r[2 * k + c] = -below if below > 0 else (above if above > 0 else 0.0)
            d[2 * k + c] = 1.0 if (below > 0) | (above > 0) else 0.0


@functools.lru_cache(maxsize=64)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, kept per ``n`` (read only): the pairs ``i < j`` in
    row order; computing them costs more than the distance terms themselves."""
    i, j = np.triu_indices(n, 1)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def distance_residuals(X: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray, np.ndarray]:
    """Eq. 9 on inverse distance: one residual per pair ``1/d - 1/delta`` when the pair
    is closer than ``delta``, else 0 (continuous at ``delta``).  Returns the residuals,
    the pair indices and the gradient of each residual w.r.t. the first person's
    position (the second's is its negative)."""
    X = np.ascontiguousarray(np.asarray(X, dtype=float).reshape(-1, 2))
    i, j = _pairs(len(X))
    r, grad = np.empty(len(i)), np.empty((len(i), 2))
    _distance_terms(X, float(delta), r, grad)
    return r, i, j, grad


@njit(cache=True)
def _distance_terms(X, delta, r, grad):
    """:func:`distance_residuals`' residuals and gradients into ``r`` and ``grad``,
    pairs in :func:`_pairs`' order: ``d = max(|x_i - x_j|, 1 mm)``, ``r = 1/d -
    1/delta`` and ``grad = -(x_i - x_j) / d^3`` where ``d < delta``, else 0."""
    n = X.shape[0]
    q = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = X[i, 0] - X[j, 0]
            dy = X[i, 1] - X[j, 1]
            d = math.hypot(dx, dy)
            if 1e-3 > d:
                d = 1e-3
            if d < delta:
                d3 = d ** 3.0
                r[q] = 1.0 / d - 1.0 / delta
                grad[q, 0] = -dx / d3
                grad[q, 1] = -dy / d3
            else:
                r[q] = 0.0
                grad[q, 0] = 0.0
                grad[q, 1] = 0.0
            q += 1


def distance_energy(X: np.ndarray, delta: float = 1.0) -> float:
    """Sum over pairs closer than ``delta`` of ``(1/d - 1/delta)^2``.

    Parameters
    ----------
    X : array_like, shape (n, 2)
        Positions, metres.
    delta : float, optional
        Cut-off distance, metres.

    Returns
    -------
    float
        The energy.
    """
    params = _energy_params(beta=1.0, delta=delta)
    return float(scene_prior_energy(_positions(X), params, _NO_HEIGHTS))


def temporal_gamma(step_sd: float, energy_scale: float) -> float:
    """The ``gamma`` of a temporal prior whose random-walk step has sd ``step_sd``
    (metres per frame, per axis), for an observation model of ``energy_scale``
    (``2 sigma^2``): ``gamma / energy_scale = 1 / (2 step_sd^2)``.

    Parameters
    ----------
    step_sd : float
        e.g. a walking speed (m/s) over the rig's fps.
    energy_scale : float
        ``ObservationModel.energy_scale``.

    Returns
    -------
    float
        The weight in the paper's units (m^2 of depth residual per m^2 of step).
    """
    if not step_sd > 0:
        raise ValueError("step_sd must be positive")
    return float(energy_scale / (2.0 * step_sd ** 2))


def temporal_energy(X_prev: np.ndarray, X: np.ndarray) -> float:
    """Eqs. 11-12: first-order Markov smoothness, squared displacement of each person
    between consecutive frames (rows matched by identity).

    Parameters
    ----------
    X_prev, X : array_like, shape (n, 2)
        Positions in consecutive frames, rows matched.

    Returns
    -------
    float
        The energy.
    """
    d = np.asarray(X, dtype=float) - np.asarray(X_prev, dtype=float)
    return float(np.sum(d * d))


@dataclass(frozen=True)
class HeightPrior:
    """The prior of one person's height (top of the head above the ground, metres):
    adults ``N(adult_mean, adult_sd)`` with weight ``1 - child_weight`` and children
    uniform on ``child_range``, the mixture truncated to ``range``.

    Defaults: adult stature is close to normal with a mean of about 1.70 m and an sd of
    about 9 cm over both sexes (NCD-RisC 2016: 1.76 / 1.63 m for men / women in
    high-income countries); children of walking age up to early teens span about
    1.0-1.5 m; nobody below 0.9 m or above 2.1 m is modelled (a person lower than
    that is rare, and is not told from furniture by depth alone).

    Parameters
    ----------
    adult_mean, adult_sd : float, optional
        Adults' stature distribution, metres.
    child_weight : float, optional
        Weight of the children's component.
    child_range, range : tuple of float, optional
        Children's range and the truncation, metres.
    """

    adult_mean: float = 1.70
    adult_sd: float = 0.09
    child_weight: float = 0.2
    child_range: tuple[float, float] = (1.0, 1.5)
    range: tuple[float, float] = (0.9, 2.1)

    def __post_init__(self):
        lo, hi = self.range
        clo, chi = self.child_range
        if not (0 < lo < hi and np.isfinite(hi)):
            raise ValueError("HeightPrior.range must be 0 < low < high")
        if not (lo <= clo < chi <= hi):
            raise ValueError("HeightPrior.child_range must be an interval inside range")
        if not self.adult_sd > 0:
            raise ValueError("HeightPrior.adult_sd must be positive")
        if not 0 <= self.child_weight <= 1:
            raise ValueError("HeightPrior.child_weight must be in [0, 1]")

    def params(self) -> np.ndarray:
        """The flat parameters :func:`height_log_pdf` takes; the truncated normal's
        log normaliser is folded in so that the mixture integrates to one."""
        lo, hi = self.range
        mass = ndtr((hi - self.adult_mean) / self.adult_sd) - \
            ndtr((lo - self.adult_mean) / self.adult_sd)
        log_norm = math.log(self.adult_sd * math.sqrt(2 * math.pi) * mass)
        return np.array([1.0 - self.child_weight, self.adult_mean, self.adult_sd, log_norm,
                         self.child_weight, *self.child_range, lo, hi], dtype=np.float64)

    @property
    def mode(self) -> float:
        """The height of a person the data say nothing about: the adult mean."""
        return float(np.clip(self.adult_mean, *self.range))

    @property
    def sd(self) -> float:
        """The mixture's standard deviation (the truncation left out): how little a
        height is known where the data say nothing about it."""
        w = self.child_weight
        lo, hi = self.child_range
        mc = 0.5 * (lo + hi)
        mean = (1 - w) * self.adult_mean + w * mc
        second = (1 - w) * (self.adult_sd ** 2 + self.adult_mean ** 2) + \
            w * ((hi - lo) ** 2 / 12 + mc ** 2)
        return float(math.sqrt(max(second - mean ** 2, 0.0)))

    def log_pdf(self, h, slope: bool = False):
        """log density of heights ``h`` (array); with ``slope`` also d/dh."""
        h = np.ascontiguousarray(np.atleast_1d(np.asarray(h, dtype=np.float64)))
        out, d = np.empty(len(h)), np.empty(len(h))
        _height_log_pdfs(h, self.params(), out, d)
        return (out, d) if slope else out

    def energy(self, h) -> float:
        """``-sum log p(h)`` (log-probability units): the heights' part of the prior
        energy of the scene model."""
        return -float(np.sum(self.log_pdf(h)))

    def residuals(self, h) -> tuple[np.ndarray, np.ndarray]:
        """Residuals ``r`` (n,) with ``0.5 r^2 = -log p(h)`` up to one constant, and
        ``dr/dh``: ``r = sqrt(2 (c - log p(h)))`` with ``c`` one nat above the
        density's peak, so that ``r`` never vanishes and its derivative stays smooth.
        Heights outside the range get the residual at the nearest bound."""
        lo, hi = self.range
        lp, slope = self.log_pdf(np.clip(h, lo, hi), slope=True)
        c = float(self.log_pdf(self.mode)[0]) + 1.0
        r = np.sqrt(2.0 * np.maximum(c - lp, 0.5))
        return r, -slope / r

    def sample(self, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        """``n`` heights from the prior (the adult part by rejection into ``range``)."""
        out = np.empty(n)
        if _prior_heights(rng.random((2, n)), rng.standard_normal(n), self.params(), out):
            self.redraw_rejected(rng, out)
        return out

    def redraw_rejected(self, rng: np.random.Generator, out: np.ndarray) -> None:
        """Replace the ``nan`` entries of ``out`` (adults :func:`prior_height` drew
        outside the range, some 1e-5 of them by default) by adults drawn again until
        they fall inside: the rejection step.  Only the adult is drawn again: drawing
        the component again too would move mass to the children."""
        params = self.params()
        again = np.flatnonzero(np.isnan(out))
        while len(again):
            u = rng.random((2, len(again)))
            u[0] = 1.0  # the adult component
            redraw = np.empty(len(again))
            _prior_heights(u, rng.standard_normal(len(again)), params, redraw)
            out[again] = redraw
            again = again[np.isnan(redraw)]

    def clip(self, h):
        """Heights moved into the prior's support (optimisers' steps may leave it)."""
        return np.clip(h, *self.range)

    def above(self, lower) -> tuple[np.ndarray, np.ndarray]:
        """Mean and sd (each (n,)) of the prior truncated below at each of ``lower``
        (n,): what is known of a height the data bound from below only (a crown no
        camera sees, :func:`~bayestrack.models.occupancy.free_above`).  On a 5 mm grid
        over the support; a bound at or above the support's top gives that top with
        sd 0."""
        lower = np.atleast_1d(np.asarray(lower, dtype=np.float64))
        lo, hi = self.range
        grid = np.linspace(lo, hi, int(round((hi - lo) / 0.005)) + 1)
        w = np.exp(self.log_pdf(grid))
        # sums over the grid from each point up: the truncations' moments in one pass
        s0, s1, s2 = (np.cumsum((w * grid ** k)[::-1])[::-1] for k in range(3))
        first = np.searchsorted(grid, lower, side="left")
        mean, sd = np.full(len(lower), hi), np.zeros(len(lower))
        ok = first < len(grid)
        ok[ok] = s0[first[ok]] > 0
        f = first[ok]
        mean[ok] = s1[f] / s0[f]
        sd[ok] = np.sqrt(np.maximum(s2[f] / s0[f] - mean[ok] ** 2, 0.0))
        return mean, sd


@dataclass(frozen=True)
class ScenePrior:
    """Weights of the scene priors and the prior on the count.

    ``alpha``, ``beta``, ``gamma`` and ``delta`` are the paper's (box, distance,
    temporal, distance cut-off in metres).  They weigh energies against the sum of
    squared depth residuals (m^2); over the observation model's ``2 sigma^2`` they
    are log-probabilities.  ``gamma``'s scale: the temporal prior is a random walk of
    step sd ``sigma / sqrt(gamma)`` per axis and frame (0.5 m for the defaults;
    :func:`temporal_gamma` converts a step sd to ``gamma``).  ``count_prior`` is ``"poisson"`` (rate
    ``count_rate``) or ``"uniform"`` on 0..``max_people``; counts above
    ``max_people`` have zero prior probability either way.  ``height`` is the prior of
    each person's height (:class:`HeightPrior`), independent of position and count.

    ``hard_core`` (metres, 0: none) is the least distance of two people: a pair
    closer has zero prior density (a hard-core point process: two bodies cannot
    stand in one place).

    Parameters
    ----------
    alpha, beta, gamma : float, optional
        Weights of the box, distance and temporal priors.
    delta : float, optional
        Distance cut-off, metres.
    hard_core : float, optional
        Least distance of two people, metres.
    count_prior : {"poisson", "uniform"}, optional
        The prior on the count.
    count_rate : float, optional
        The Poisson rate.
    max_people : int, optional
        Most people.
    height : HeightPrior, optional
        Prior of each person's height.
    """

    alpha: float = 0.1
    beta: float = 0.01
    gamma: float = 0.01
    delta: float = 1.0
    hard_core: float = 0.0
    count_prior: str = "poisson"
    count_rate: float = 3.0
    max_people: int = 16
    height: HeightPrior = field(default_factory=HeightPrior)

    def __post_init__(self):
        for name in ("alpha", "beta", "gamma"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"ScenePrior.{name} must be non-negative")
        if not self.delta > 0:
            raise ValueError("ScenePrior.delta must be positive")
        if not 0 <= self.hard_core < self.delta:
            raise ValueError("ScenePrior.hard_core must be in [0, delta)")
        if self.count_prior not in ("poisson", "uniform"):
            raise ValueError("ScenePrior.count_prior must be 'poisson' or 'uniform'")
        if self.alpha <= 0:
            raise ValueError("ScenePrior.alpha must be positive: the box prior makes the "
                             "position prior proper")

    def energy(self, X: np.ndarray, area: Area) -> float:
        """``alpha E_box + beta E_dist`` in the paper's units (m^2 of depth residual)."""
        return float(scene_prior_energy(_positions(X), self.params(area), _NO_HEIGHTS))

    def params(self, area: Area, energy_scale: float = 1.0) -> np.ndarray:
        """The flat parameters of :func:`person_prior_energy`: the area's bounds, the
        weights, the distance cut-off and ``energy_scale`` (the observation model's
        ``2 sigma^2``, to give log-probability units; 1: the paper's units)."""
        return _energy_params(area.xmin, area.xmax, area.ymin, area.ymax, self.alpha,
                              self.beta, self.delta, energy_scale, self.hard_core)

    def log_count_prior(self, n: int) -> float:
        if n < 0 or n > self.max_people:
            return -np.inf
        if self.count_prior == "uniform":
            return -np.log(self.max_people + 1.0)
        lam = self.count_rate
        return float(n * np.log(lam) - lam - gammaln(n + 1))

    def log_position_normaliser(self, area: Area, energy_scale: float) -> float:
        """log of the integral over the plane of ``exp(-alpha E_box / scale)`` for one
        person: the box prior is a proper density (uniform inside the area, Gaussian
        tails outside), and this makes ``log_prior`` normalised per person when the
        distance term is zero."""
        a = self.alpha / energy_scale
        tail = np.sqrt(np.pi / a)
        return float(np.log((area.xmax - area.xmin + tail) * (area.ymax - area.ymin + tail)))
