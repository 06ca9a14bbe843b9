"""Per-track state estimators: the particle filter and the exact Kalman filter.

:class:`TrackFilter` is the contract the tracker relies on: ``predict(dt)``,
``update(z, R)``, and the posterior ``mean`` (4,) and ``cov`` (4, 4) of
``[x, y, vx, vy]``.  :class:`ParticleFilter` is a bootstrap particle filter
(log-domain weights, vectorised over particles, ESS-triggered resampling with
filterpy's resamplers); :class:`KalmanTrackFilter` runs filterpy's Kalman filter on
the same linear-Gaussian model, as a cheaper alternative and a check.

A *filter factory* turns a first detection into a new filter:
``factory(xy, R, rng) -> TrackFilter``.
"""
from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from filterpy.monte_carlo import resampling as _fp_resampling

from bayestrack.errors import UsageError
from bayestrack.random import as_generator
from bayestrack.tracking.motion import (STATE_DIM, ConstantVelocityModel, MeasurementModel,
                                        MotionModel, PositionMeasurementModel)

__all__ = ["TrackFilter", "ParticleFilter", "KalmanTrackFilter", "ParticleFilterFactory",
           "KalmanFilterFactory", "resample", "RESAMPLERS", "effective_sample_size"]



def _residual_resample(weights: np.ndarray) -> np.ndarray:
    """Residual resampling (Liu & Chen 1998): ``floor(N w)`` copies of each particle,
    the rest drawn with filterpy's multinomial resampler from the residuals
    ``N w - floor(N w)``.  filterpy's own ``residual_resample`` takes the residual as
    ``w - floor(N w)`` (rlabbe/filterpy#290, open), which biases the counts."""
    n = len(weights)
    scaled = n * np.asarray(weights, dtype=float)
    copies = np.floor(scaled).astype(np.intp)
    kept = np.repeat(np.arange(n), copies)
    rest = n - kept.size
    if rest <= 0:
        return kept[:n]
    residual = scaled - copies
    extra = _fp_resampling.multinomial_resample(residual / residual.sum())[:rest]
    return np.concatenate([kept, extra])


RESAMPLERS = {
    "systematic": _fp_resampling.systematic_resample,
    "stratified": _fp_resampling.stratified_resample,
    "residual": _residual_resample,
    "multinomial": _fp_resampling.multinomial_resample,
}

# filterpy's resamplers draw from ``numpy.random.random`` looked up in their module;
# we point that name at the track's Generator for the duration of one call, so that
# no global random state is used and runs are reproducible.  The lock makes the swap
# safe when several threads filter at once.
_RESAMPLE_LOCK = threading.Lock()


def _as_cdf_safe(weights: np.ndarray) -> np.ndarray:
    """Normalised weights whose cumulative sum reaches at least 1.

    filterpy's systematic and stratified loops walk the cumulative sum until it
    exceeds each position in [0, 1); if round-off leaves the last cumulative value
    a few ulps below 1, they index past the end.  Moving that deficit onto the
    last weight changes nothing measurable and rules the failure out."""
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    total = np.cumsum(w)[-1]
    while total < 1.0:
        w[-1] += (1.0 - total) + np.spacing(1.0)
        total = np.cumsum(w)[-1]
    return w


def resample(weights: np.ndarray, rng: np.random.Generator,
             method: str = "systematic") -> np.ndarray:
    """Indices of the particles kept by resampling with normalised ``weights``,
    using filterpy's ``<method>_resample`` with uniforms drawn from ``rng``.

    Parameters
    ----------
    weights : array_like, shape (N,)
        Normalised weights.
    rng : numpy.random.Generator
        Source of the uniforms.
    method : str, optional
        A name of :data:`RESAMPLERS`.

    Returns
    -------
    numpy.ndarray of intp, shape (N,)
        Indices of the kept particles.

    Raises
    ------
    bayestrack.errors.UsageError
        If ``method`` is unknown.
    """
    try:
        fn = RESAMPLERS[method]
    except KeyError:
        raise UsageError(f"unknown resampler {method!r} (one of {', '.join(RESAMPLERS)})",
                         field="resampler") from None
    w = _as_cdf_safe(weights)
    with _RESAMPLE_LOCK:
        saved = _fp_resampling.random
        _fp_resampling.random = rng.random
        try:
            idx = fn(w)
        finally:
            _fp_resampling.random = saved
    return np.asarray(idx, dtype=np.intp)


def logsumexp(a: np.ndarray) -> float:
    """``log(sum(exp(a)))`` without overflow (scipy's version costs ~100 us a call
    in array-API dispatch, more than a whole filter step)."""
    m = np.max(a)
    if not np.isfinite(m):
        return float(m)
    return float(m + np.log(np.sum(np.exp(a - m))))


def effective_sample_size(log_weights: np.ndarray) -> float:
    """``1 / sum(W^2)`` of the normalised weights ``W`` given their logarithms.

    Parameters
    ----------
    log_weights : array_like, shape (N,)
        Log-weights, not necessarily normalised.

    Returns
    -------
    float
        The effective sample size, in [1, N].
    """
    logW = log_weights - logsumexp(log_weights)
    return float(np.exp(-logsumexp(2.0 * logW)))


class TrackFilter(ABC):
    """Base contract of a per-track filter on ``[x, y, vx, vy]``."""

    @abstractmethod
    def predict(self, dt: float) -> None:
        """Move the posterior ``dt`` seconds ahead with the motion model."""

    @abstractmethod
    def update(self, z: np.ndarray, R: np.ndarray) -> None:
        """Condition on a ground-position detection ``z`` (2,) with covariance ``R``."""

    @property
    @abstractmethod
    def mean(self) -> np.ndarray:
        """Posterior mean, shape (4,)."""

    @property
    @abstractmethod
    def cov(self) -> np.ndarray:
        """Posterior covariance, shape (4, 4)."""

    @property
    def position(self) -> np.ndarray:
        return self.mean[:2]

    @property
    def position_cov(self) -> np.ndarray:
        return self.cov[:2, :2]


class ParticleFilter(TrackFilter):
    """Bootstrap particle filter for one person.

    ``particles`` (N, 4) and ``log_weights`` (N,) are public arrays; weights stay in
    the log domain (a far detection would underflow linear weights to zero) and are
    kept normalised (log-sum-exp zero) after every update.  Resampling happens after
    an update when the effective sample size falls below ``ess_threshold * N``.

    Parameters
    ----------
    particles : numpy.ndarray, shape (N, 4)
        Initial particles ``[x, y, vx, vy]``, equally weighted.
    motion : MotionModel, optional
        Default :class:`~bayestrack.tracking.motion.ConstantVelocityModel`.
    measurement : MeasurementModel, optional
        Default :class:`~bayestrack.tracking.motion.PositionMeasurementModel`.
    rng : numpy.random.Generator or int or None, optional
        The filter's generator (prediction noise and resampling).
    resampler : str, optional
        A name of :data:`RESAMPLERS`.
    ess_threshold : float, optional
        Resample when the effective sample size falls below this share of N, in [0, 1].
    """

    def __init__(self, particles: np.ndarray, motion: MotionModel | None = None,
                 measurement: MeasurementModel | None = None, rng=None,
                 resampler: str = "systematic", ess_threshold: float = 0.5):
        if resampler not in RESAMPLERS:
            raise UsageError(f"unknown resampler {resampler!r} (one of "
                             f"{', '.join(RESAMPLERS)})", field="resampler")
        if not 0.0 <= ess_threshold <= 1.0:
            raise UsageError(f"ess_threshold must lie in [0, 1], got {ess_threshold}",
                             field="ess_threshold")
        self.particles = np.array(particles, dtype=float)
        if self.particles.ndim != 2 or self.particles.shape[1] != STATE_DIM:
            raise UsageError(f"particles must have shape (N, {STATE_DIM}), got "
                             f"{self.particles.shape}", field="particles")
        n = self.particles.shape[0]
        self.log_weights = np.full(n, -np.log(n))
        self.motion = motion or ConstantVelocityModel()
        self.measurement = measurement or PositionMeasurementModel()
        self.rng = as_generator(rng)
        self.resampler = resampler
        self.ess_threshold = ess_threshold
        self.n_resamples = 0

    @classmethod
    def from_gaussian(cls, mean: np.ndarray, cov: np.ndarray, n_particles: int = 500,
                      rng=None, **kwargs) -> "ParticleFilter":
        """Particles drawn from ``N(mean, cov)`` with equal weights."""
        rng = as_generator(rng)
        particles = rng.multivariate_normal(np.asarray(mean, float), np.asarray(cov, float),
                                            size=int(n_particles), method="cholesky")
        return cls(particles, rng=rng, **kwargs)

    @property
    def n_particles(self) -> int:
        return self.particles.shape[0]

    #: the ``log_weights`` array :attr:`weights` was last computed from
    _weights_of: np.ndarray | None = None

    @property
    def weights(self) -> np.ndarray:
        """Normalised weights ``W`` (read-only).  Computed once per ``log_weights``
        array (which is always replaced, never changed in place): the mean, the
        covariance, the ESS and a person's height each ask for them."""
        lw = self.log_weights
        if self._weights_of is not lw:
            w = np.exp(lw)
            w.flags.writeable = False
            self._weights, self._weights_of = w, lw
        return self._weights

    @property
    def ess(self) -> float:
        W = self.weights
        return float(1.0 / np.dot(W, W))

    def predict(self, dt: float) -> None:
        self.particles = self.motion.propagate(self.particles, dt, self.rng)

    def update(self, z: np.ndarray, R: np.ndarray) -> None:
        self.update_log_likelihood(self.measurement.log_likelihood(self.particles, z, R))
        self.resample_if_needed()

    def update_log_likelihood(self, loglik: np.ndarray) -> None:
        """Multiply the weights by ``exp(loglik)`` (per particle) and renormalise."""
        logw = self.log_weights + loglik
        self.log_weights = logw - logsumexp(logw)

    def resample_if_needed(self) -> bool:
        """Resample when the effective sample size is below ``ess_threshold * N``."""
        if self.ess >= self.ess_threshold * self.n_particles:
            return False
        idx = resample(self.weights, self.rng, self.resampler)
        self.particles = self.particles[idx]
        self.log_weights = np.full(self.n_particles, -np.log(self.n_particles))
        self.n_resamples += 1
        return True

    @property
    def mean(self) -> np.ndarray:
        return self.weights @ self.particles

    @property
    def cov(self) -> np.ndarray:
        W = self.weights
        d = self.particles - W @ self.particles
        return (d * W[:, None]).T @ d


class KalmanTrackFilter(TrackFilter):
    """filterpy's Kalman filter on a linear-Gaussian motion model and position detections.

    Parameters
    ----------
    mean : array_like, shape (4,)
        Initial state ``[x, y, vx, vy]``.
    cov : array_like, shape (4, 4)
        Its covariance.
    motion : MotionModel, optional
        Linear-Gaussian (default
        :class:`~bayestrack.tracking.motion.ConstantVelocityModel`).
    """

    def __init__(self, mean: np.ndarray, cov: np.ndarray, motion: MotionModel | None = None):
        self.motion = motion or ConstantVelocityModel()
        self.kf = KalmanFilter(dim_x=STATE_DIM, dim_z=2)
        self.kf.x = np.asarray(mean, dtype=float).reshape(STATE_DIM, 1).copy()
        self.kf.P = np.asarray(cov, dtype=float).copy()
        self.kf.H = PositionMeasurementModel.H.copy()

    def predict(self, dt: float) -> None:
        self.kf.predict(F=self.motion.transition_matrix(dt), Q=self.motion.noise_covariance(dt))

    def update(self, z: np.ndarray, R: np.ndarray) -> None:
        self.kf.update(np.asarray(z, dtype=float).reshape(2, 1), R=np.asarray(R, dtype=float))

    @property
    def mean(self) -> np.ndarray:
        return self.kf.x[:, 0].copy()

    @property
    def cov(self) -> np.ndarray:
        return self.kf.P.copy()


def _initial_gaussian(xy: np.ndarray, R: np.ndarray, velocity_std: float):
    mean = np.zeros(STATE_DIM)
    mean[:2] = xy
    cov = np.zeros((STATE_DIM, STATE_DIM))
    cov[:2, :2] = R
    cov[2:, 2:] = np.eye(2) * velocity_std ** 2
    return mean, cov


@dataclass(frozen=True)
class ParticleFilterFactory:
    """Starts a :class:`ParticleFilter` at a first detection.

    The position prior is the detection's Gaussian; the velocity prior is zero-mean
    with ``velocity_std`` (m/s, default 0.7: a walker's speed is 1-1.5 m/s in an
    unknown direction).  ``n_particles`` defaults to 300, enough for a 4-D
    near-Gaussian posterior (see tests/test_tracking_filter.py for the error against
    the Kalman filter).

    Parameters
    ----------
    n_particles : int, optional
        Particles per track.
    velocity_std : float, optional
        Prior velocity standard deviation, m/s.
    resampler : str, optional
        A name of :data:`RESAMPLERS`.
    ess_threshold : float, optional
        Resampling threshold (share of ``n_particles``).
    motion : MotionModel, optional
        The motion model.
    measurement : MeasurementModel, optional
        The measurement model.
    """

    n_particles: int = 300
    velocity_std: float = 0.7
    resampler: str = "systematic"
    ess_threshold: float = 0.5
    motion: MotionModel = field(default_factory=ConstantVelocityModel)
    measurement: MeasurementModel = field(default_factory=PositionMeasurementModel)

    def __call__(self, xy: np.ndarray, R: np.ndarray, rng=None) -> ParticleFilter:
        mean, cov = _initial_gaussian(xy, R, self.velocity_std)
        return ParticleFilter.from_gaussian(mean, cov, self.n_particles, rng=rng,
                                            motion=self.motion, measurement=self.measurement,
                                            resampler=self.resampler,
                                            ess_threshold=self.ess_threshold)


@dataclass(frozen=True)
class KalmanFilterFactory:
    """Starts a :class:`KalmanTrackFilter` at a first detection (same priors as
    :class:`ParticleFilterFactory`).

    Parameters
    ----------
    velocity_std : float, optional
        Prior velocity standard deviation, m/s.
    motion : MotionModel, optional
        The motion model.
    """

    velocity_std: float = 0.7
    motion: MotionModel = field(default_factory=ConstantVelocityModel)

    def __call__(self, xy: np.ndarray, R: np.ndarray, rng=None) -> KalmanTrackFilter:
        mean, cov = _initial_gaussian(xy, R, self.velocity_std)
        return KalmanTrackFilter(mean, cov, motion=self.motion)
