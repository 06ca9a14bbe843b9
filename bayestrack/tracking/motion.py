"""State-space models of one person on the ground: how the state moves, how it is seen.

The state of a track is ``[x, y, vx, vy]`` (metres, metres per second, world frame).
A :class:`MotionModel` propagates particles over a time step by sampling its
transition density; a :class:`MeasurementModel` scores particles against one
detected ground position.  Linear-Gaussian models also expose their matrices
(``F``, ``Q``, ``H``, ``R``) so that the exact Kalman filter can run on the same
model and check the particle filter (STYLE.md, "one scene model, many engines").
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["MotionModel", "ConstantVelocityModel", "MeasurementModel",
           "PositionMeasurementModel", "STATE_DIM"]

STATE_DIM = 4


class MotionModel(ABC):
    """Base contract of a motion model: sample the state one step ahead."""

    ndim: int = STATE_DIM

    @abstractmethod
    def propagate(self, states: np.ndarray, dt: float, rng: np.random.Generator) -> np.ndarray:
        """Draw ``x_t ~ p(x_t | x_{t-dt})`` for each row of ``states`` (N, ndim)."""

    def transition_matrix(self, dt: float) -> np.ndarray:
        """``F`` of a linear model ``x_t = F x_{t-dt} + w``, ``w ~ N(0, Q)``."""
        raise NotImplementedError(f"{type(self).__name__} is not linear")

    def noise_covariance(self, dt: float) -> np.ndarray:
        """``Q`` of a linear-Gaussian model."""
        raise NotImplementedError(f"{type(self).__name__} is not linear-Gaussian")


@dataclass(frozen=True)
class ConstantVelocityModel(MotionModel):
    """Nearly constant velocity on the ground plane, independently along x and y.

    The acceleration is continuous white noise of spectral density
    ``acceleration_density`` (m^2/s^3), which gives per axis
    ``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` (Bar-Shalom, *Estimation with
    Applications to Tracking*, 6.2.2).  The default, 1 m^2/s^3, lets a walker change
    speed by about 1 m/s within a second, as people do when they start, stop or turn;
    Munaro & Menegatti's tracker uses the same constant-velocity model.

    Parameters
    ----------
    acceleration_density : float, optional
        Spectral density of the white acceleration noise, m^2/s^3.
    """

    acceleration_density: float = 1.0

    def transition_matrix(self, dt: float) -> np.ndarray:
        F = np.eye(STATE_DIM)
        F[0, 2] = F[1, 3] = dt
        return F

    def noise_covariance(self, dt: float) -> np.ndarray:
        q = self.acceleration_density
        Q = np.zeros((STATE_DIM, STATE_DIM))
        for pos, vel in ((0, 2), (1, 3)):
            Q[pos, pos] = q * dt ** 3 / 3.0
            Q[pos, vel] = Q[vel, pos] = q * dt ** 2 / 2.0
            Q[vel, vel] = q * dt
        return Q

    def propagate(self, states: np.ndarray, dt: float, rng: np.random.Generator) -> np.ndarray:
        out = states @ self.transition_matrix(dt).T
        if dt > 0 and self.acceleration_density > 0:
            L = _axis_noise_factor(self, float(dt))
            noise = rng.standard_normal((states.shape[0], 2, 2)) @ L.T  # (N, axis, [p, v])
            out[:, 0:2] += noise[:, :, 0]
            out[:, 2:4] += noise[:, :, 1]
        return out


@lru_cache(maxsize=64)
def _axis_noise_factor(model: ConstantVelocityModel, dt: float) -> np.ndarray:
    """The Cholesky factor of one axis's (position, velocity) block of ``Q``, cached:
    a tracker asks for the same time step every frame, for every person."""
    # Q is only positive semi-definite at dt = 0, hence the caller's guard; cholesky of
    # the 2x2 block per axis is exact and cheaper than a 4x4 factorisation.
    L = np.linalg.cholesky(model.noise_covariance(dt)[np.ix_((0, 2), (0, 2))])
    L.flags.writeable = False
    return L


class MeasurementModel(ABC):
    """Base contract of a measurement model: the log-density of a detection."""

    @abstractmethod
    def covariance(self, detection_cov: np.ndarray | None) -> np.ndarray:
        """The 2x2 measurement covariance ``R`` of a detection (its own if it has one)."""

    @abstractmethod
    def log_likelihood(self, states: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
        """``log p(z | x)`` for each row of ``states`` (N, ndim), shape (N,)."""


@dataclass(frozen=True)
class PositionMeasurementModel(MeasurementModel):
    """A detection measures the ground position with Gaussian error.

    ``std`` (metres, default 0.1) is used when a detection carries no covariance of
    its own: the spread of a point-cloud cluster's centroid about the body axis for
    the voxel size (0.06 m) and the depth noise of the paper's Kinect setting.

    Parameters
    ----------
    std : float, optional
        Position error standard deviation when a detection has no covariance, metres.
    """

    std: float = 0.1

    H = np.hstack([np.eye(2), np.zeros((2, 2))])

    def covariance(self, detection_cov: np.ndarray | None) -> np.ndarray:
        if detection_cov is None:
            return np.eye(2) * self.std ** 2
        return np.asarray(detection_cov, dtype=float).reshape(2, 2)

    def log_likelihood(self, states: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
        d = states[:, :2] - np.asarray(z, dtype=float)
        L = np.linalg.cholesky(R)
        u = np.linalg.solve(L, d.T)  # whitened residuals, (2, N)
        return -0.5 * np.sum(u * u, axis=0) - np.log(np.diag(L)).sum() - np.log(2 * np.pi)
