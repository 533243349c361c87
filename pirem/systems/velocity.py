"""Velocity estimate from noisy positions: a constant-velocity Kalman filter per axis.

Each axis has the state ``[p, v]`` of the discrete white-noise acceleration model
(Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 2001, sec. 6.3.3): ``x_{k+1} = F x_k + Gamma a_k`` with
``F = [[1, dt], [0, 1]]``, ``Gamma = [dt^2/2, dt]`` and an acceleration ``a_k ~ N(0, q^2)``
held over each step, so ``Q = q^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]``; the position is
measured, ``z_k = p_k + w_k`` with ``w_k ~ N(0, sigma^2)`` (``H = [1, 0]``, ``R = sigma^2``).
Its steady state is the alpha-beta filter of Kalata's tracking index (:func:`steady_state_gain`).

The filter starts from two measurements one step apart (two-point differencing, ibid.
sec. 5.5.3): ``p = z_1``, ``v = (z_1 - z_0)/dt`` with the covariance of that estimate,
``[[s^2, s^2/dt], [s^2/dt, 2 s^2/dt^2]]``, so its first velocity is the plain difference
of thesis 3.2.2.  Axes are independent and processed together: ``mean (d, 2)``, ``cov (d, 2, 2)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VelocityFilter:
    """The filter after a measurement: posterior ``mean (d, 2)`` of ``[p, v]``, ``cov (d, 2, 2)``,
    and the model's step ``dt`` [s], acceleration std ``accel_std`` [m/s^2] and measurement std
    ``noise_std`` [m]."""

    mean: np.ndarray
    cov: np.ndarray
    dt: float
    accel_std: float
    noise_std: float


def transition(dt: float) -> np.ndarray:
    """``F = [[1, dt], [0, 1]]`` of the constant-velocity model."""
    return np.array([[1.0, dt], [0.0, 1.0]])


def process_noise(dt: float, accel_std: float) -> np.ndarray:
    """``Q = q^2 Gamma Gamma^T`` of the discrete white-noise acceleration model, ``Gamma = [dt^2/2, dt]``."""
    gamma = np.array([0.5 * dt * dt, dt])
    return accel_std ** 2 * np.outer(gamma, gamma)


def init(previous: np.ndarray, current: np.ndarray, dt: float, accel_std: float, noise_std: float) -> VelocityFilter:
    """The filter from two position measurements ``(d,)`` taken ``dt`` apart (two-point differencing)."""
    previous, current = np.asarray(previous, dtype=float), np.asarray(current, dtype=float)
    s2 = noise_std ** 2
    mean = np.stack([current, (current - previous) / dt], axis=-1)
    cov0 = np.array([[s2, s2 / dt], [s2 / dt, 2.0 * s2 / dt ** 2]])
    cov = np.broadcast_to(cov0, current.shape + (2, 2)).copy()
    return VelocityFilter(mean, cov, float(dt), float(accel_std), float(noise_std))


def update(state: VelocityFilter, measurement: np.ndarray) -> tuple[VelocityFilter, np.ndarray]:
    """Predict one step and correct with the position ``measurement (d,)``; returns the new
    filter and its velocity estimate ``(d,)``.

    Joseph form ``P = (I - K H) P^- (I - K H)^T + K R K^T`` keeps the covariance symmetric and
    positive definite; the innovation variance ``S = P^-_pp + R`` is a scalar per axis, so
    ``K = P^- H^T / S`` is its (1x1) solve.
    """
    F = transition(state.dt)
    mean = state.mean @ F.T
    cov = F @ state.cov @ F.T + process_noise(state.dt, state.accel_std)
    r = state.noise_std ** 2
    S = cov[:, 0, 0] + r
    K = cov[:, :, 0] / S[:, None]
    innovation = np.asarray(measurement, dtype=float) - mean[:, 0]
    mean = mean + K * innovation[:, None]
    A = np.eye(2) - K[:, :, None] * np.array([1.0, 0.0])
    cov = A @ cov @ np.swapaxes(A, -1, -2) + r * K[:, :, None] * K[:, None, :]
    new = VelocityFilter(mean, cov, state.dt, state.accel_std, state.noise_std)
    return new, mean[:, 1].copy()


def steady_state_gain(dt: float, accel_std: float, noise_std: float) -> np.ndarray:
    """Steady-state Kalman gain ``[alpha, beta/dt]`` of the filter (an alpha-beta filter).

    Kalata's closed form (P. R. Kalata, "The tracking index: a generalized parameter for
    alpha-beta and alpha-beta-gamma target trackers", IEEE Trans. AES 20(2), 1984) in the
    tracking index ``lambda = q dt^2 / sigma``:
    ``alpha = -(lambda^2 + 8 lambda - (lambda + 4) sqrt(lambda^2 + 8 lambda)) / 8``,
    ``beta = (lambda^2 + 4 lambda - lambda sqrt(lambda^2 + 8 lambda)) / 4``.
    """
    if not noise_std > 0.0:
        raise ValueError(f"the tracking index needs a positive measurement std, got {noise_std}")
    lam = accel_std * dt * dt / noise_std
    root = math.sqrt(lam * lam + 8.0 * lam)
    alpha = -(lam * lam + 8.0 * lam - (lam + 4.0) * root) / 8.0
    beta = (lam * lam + 4.0 * lam - lam * root) / 4.0
    return np.array([alpha, beta / dt])
