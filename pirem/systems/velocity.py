"""Velocity estimate from noisy positions: a Kalman filter per axis on a white-noise
derivative model, constant velocity (order 2) or constant acceleration (order 3).

Order 2, the constant-velocity model (Bar-Shalom, Li and Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, 2001, sec. 6.3.3): each axis has the state
``[p, v]``, ``x_{k+1} = F x_k + Gamma a_k`` with ``F = [[1, dt], [0, 1]]``,
``Gamma = [dt^2/2, dt]`` and an acceleration ``a_k ~ N(0, q^2)`` held over each step, so
``Q = q^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]``.  Its steady state is the alpha-beta filter of
Kalata's tracking index (:func:`steady_state_gain`); behind a constant acceleration its
velocity lags by a constant amount.

Order 3, the constant-acceleration model (ibid. sec. 6.3.3, the Wiener-sequence
acceleration model): the state ``[p, v, a]``, ``F`` the Taylor matrix of the step
(``F_ij = dt^(j-i) / (j-i)!``), ``Gamma = [dt^3/6, dt^2/2, dt]`` and a jerk ``j_k ~ N(0, q^2)``
held over each step.  It follows a constant acceleration without lag (a ball on a plate that
tilts at a bounded rate has a bounded jerk).

In both the position is measured, ``z_k = p_k + w_k`` with ``w_k ~ N(0, sigma^2)``
(``H = [1, 0, ...]``, ``R = sigma^2``).  The filter starts from two measurements one step
apart (two-point differencing, ibid. sec. 5.5.3): ``p = z_1``, ``v = (z_1 - z_0)/dt`` with the
covariance of that estimate, ``[[s^2, s^2/dt], [s^2/dt, 2 s^2/dt^2]]``, so its first velocity
is the plain difference of thesis 3.2.2; order 3 adds ``a = 0`` with std
:data:`INIT_ACCEL_STD`, uncorrelated.  Axes are independent and processed together:
``mean (d, n)``, ``cov (d, n, n)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from ..kinematics import correct, predict, process_noise, transition

#: std of the unknown initial acceleration of the order-3 filter [m/s^2]: about 5/7 g sin 2.5 deg.
#: With 1.0 the filter that tracked a ball at rest through the plant's 0.2 s settling phase
#: still had 0.037 m/s RMS of velocity error at the start (0.3: 0.019; constant velocity: 0.016).
INIT_ACCEL_STD = 0.3

#: :func:`settling_steps`: the velocity error counts as settled within this fraction of the jump
SETTLING_TOL = 0.1


@dataclass(frozen=True)
class VelocityFilter:
    """The filter after a measurement: posterior ``mean (d, n)`` of ``[p, v]`` (order 2) or
    ``[p, v, a]`` (order 3), ``cov (d, n, n)``, and the model's step ``dt`` [s], the std
    ``process_std`` of its white-noise highest derivative (acceleration [m/s^2] for order 2,
    jerk [m/s^3] for order 3) and the measurement std ``noise_std`` [m]."""

    mean: np.ndarray
    cov: np.ndarray
    dt: float
    process_std: float
    noise_std: float

    @property
    def order(self) -> int:
        return self.mean.shape[-1]


def init(previous: np.ndarray, current: np.ndarray, dt: float, process_std: float, noise_std: float,
         order: int = 2) -> VelocityFilter:
    """The filter from two position measurements ``(d,)`` taken ``dt`` apart (two-point
    differencing; order 3 starts from zero acceleration with std :data:`INIT_ACCEL_STD`)."""
    if order not in (2, 3):
        raise ValueError(f"the velocity filter's order is 2 (constant velocity) or 3 (constant acceleration), "
                         f"got {order}")
    previous, current = np.asarray(previous, dtype=float), np.asarray(current, dtype=float)
    s2 = noise_std ** 2
    columns = [current, (current - previous) / dt] + [np.zeros_like(current)] * (order - 2)
    mean = np.stack(columns, axis=-1)
    cov0 = np.zeros((order, order))
    cov0[:2, :2] = [[s2, s2 / dt], [s2 / dt, 2.0 * s2 / dt ** 2]]
    if order == 3:
        cov0[2, 2] = INIT_ACCEL_STD ** 2
    cov = np.broadcast_to(cov0, current.shape + (order, order)).copy()
    return VelocityFilter(mean, cov, float(dt), float(process_std), float(noise_std))


def update(state: VelocityFilter, measurement: np.ndarray) -> tuple[VelocityFilter, np.ndarray]:
    """Predict one step and correct with the position ``measurement (d,)``
    (:func:`pirem.kinematics.predict`, :func:`pirem.kinematics.correct`: Joseph form); returns the
    new filter and its velocity estimate ``(d,)``."""
    n = state.order
    mean, cov = predict(state.mean, state.cov, transition(state.dt, n),
                        process_noise(state.dt, state.process_std, n))
    mean, cov = correct(mean, cov, measurement, state.noise_std ** 2)
    new = VelocityFilter(mean, cov, state.dt, state.process_std, state.noise_std)
    return new, mean[:, 1].copy()


def steady_state_gain(dt: float, accel_std: float, noise_std: float) -> np.ndarray:
    """Steady-state Kalman gain ``[alpha, beta/dt]`` of the order-2 filter (an alpha-beta filter).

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


def kalman_model(config: Any) -> tuple[int, float, str] | None:
    """The Kalman velocity estimate of ``config`` (a ``BulletConfig`` or a ``ball_plate``
    system spec: the same field names): the order of its model, the std of its
    white-noise highest derivative and that std's field; None for the difference."""
    if config.velocity_estimate == "kalman":
        return 2, config.kalman_accel_std, "kalman_accel_std"
    if config.velocity_estimate == "kalman_ca":
        return 3, config.kalman_jerk_std, "kalman_jerk_std"
    if config.velocity_estimate == "difference":
        return None
    raise ValueError(f"unknown velocity estimate {config.velocity_estimate!r}")


def steady_state_filter_gain(dt: float, process_std: float, noise_std: float, order: int = 2) -> np.ndarray:
    """Steady-state Kalman gain ``K (order,)`` of the filter of ``order``: ``K = P H^T / (P_pp + R)``
    with the prior covariance ``P`` solving the filter's discrete algebraic Riccati equation
    ``P = F P F^T - F P H^T (H P H^T + R)^{-1} H P F^T + Q`` (``scipy.linalg.solve_discrete_are``
    on the dual system).  For order 2 it is Kalata's closed form (:func:`steady_state_gain`)."""
    if not noise_std > 0.0:
        raise ValueError(f"the steady-state gain needs a positive measurement std, got {noise_std}")
    F = transition(dt, order)
    H = np.eye(order)[:1]
    P = scipy.linalg.solve_discrete_are(F.T, H.T, process_noise(dt, process_std, order),
                                        np.array([[noise_std ** 2]]))
    return P[:, 0] / (P[0, 0] + noise_std ** 2)


def settling_steps(dt: float, process_std: float, noise_std: float, order: int = 2,
                   tol: float = SETTLING_TOL) -> int:
    """Filter updates after a jump of the true velocity (a bounce off a fence, positions
    continuous) until the steady-state filter's velocity error stays within ``tol`` times the jump.

    Noise-free, the posterior error follows ``e_{k+1} = (I - K H) F e_k`` from ``e_0 = (0, 1, 0..)``
    (``K``: :func:`steady_state_filter_gain`); the DARE's stabilising solution makes ``(I - K H) F``
    stable, so the error decays geometrically and is followed until its norm is below ``tol / 1000``.
    """
    F = transition(dt, order)
    H = np.eye(order)[0]
    A = (np.eye(order) - np.outer(steady_state_filter_gain(dt, process_std, noise_std, order), H)) @ F
    e = np.eye(order)[1]
    last_bad, k = 0, 0
    while np.linalg.norm(e) >= 1e-3 * tol:
        e = A @ e
        k += 1
        if abs(e[1]) >= tol:
            last_bad = k
    return last_bad + 1
