"""White-noise kinematic models of a measured position and their fixed-interval smoother.

Each axis has the state ``[p, v]`` (order 2, white-noise acceleration) or ``[p, v, a]``
(order 3, white-noise jerk), ``x_{k+1} = F x_k + Gamma w_k`` with ``F`` the Taylor matrix of
the step (``F_ij = dt^(j-i) / (j-i)!``) and ``w_k ~ N(0, q^2)`` held over each step (Bar-Shalom,
Li and Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001,
sec. 6.3.3), and the position is measured, ``z_k = p_k + e_k``, ``e_k ~ N(0, sigma^2)``.
:mod:`pirem.systems.velocity` filters with it while an episode runs; :func:`smooth` is the
Rauch-Tung-Striebel smoother (ibid. sec. 8.6) over a finished episode's measurements.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["transition", "process_noise", "predict", "correct", "smooth", "SMOOTHER_PRIOR_STD"]

#: Prior std of ``[v, a]`` at the first measurement of :func:`smooth` ([m/s, m/s^2]; the position's is
#: the measurement's): broad against a ball on a plate (|v| < 1 m/s, |a| < 5/7 g sin 6 deg ~ 0.7 m/s^2).
SMOOTHER_PRIOR_STD = (1.0, 1.0)


def transition(dt: float, order: int = 2) -> np.ndarray:
    """``F`` of the model of ``order``: ``F_ij = dt^(j-i) / (j-i)!`` (order 2: ``[[1, dt], [0, 1]]``)."""
    F = np.eye(order)
    for i in range(order):
        for j in range(i + 1, order):
            F[i, j] = dt ** (j - i) / math.factorial(j - i)
    return F


def process_noise(dt: float, process_std: float, order: int = 2) -> np.ndarray:
    """``Q = q^2 Gamma Gamma^T`` of the white-noise model, ``Gamma_i = dt^(n-i) / (n-i)!``
    (order 2: ``[dt^2/2, dt]``, order 3: ``[dt^3/6, dt^2/2, dt]``)."""
    gamma = np.array([dt ** (order - i) / math.factorial(order - i) for i in range(order)])
    return process_std ** 2 * np.outer(gamma, gamma)


def predict(mean: np.ndarray, cov: np.ndarray, F: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One step of the model for ``d`` axes at once: ``mean (d, n) -> mean F^T``, ``cov (d, n, n) -> F P F^T + Q``."""
    return mean @ F.T, F @ cov @ F.T + Q


def correct(mean: np.ndarray, cov: np.ndarray, z: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman correction with the positions ``z (d,)`` of variance ``r``, in Joseph form
    ``P = (I - K H) P^- (I - K H)^T + K R K^T`` (symmetric and positive definite); the innovation
    variance ``S = P^-_pp + R`` is a scalar per axis, so ``K = P^- H^T / S`` is its (1x1) solve."""
    n = mean.shape[-1]
    S = cov[:, 0, 0] + r
    K = cov[:, :, 0] / S[:, None]
    innovation = np.asarray(z, dtype=float) - mean[:, 0]
    mean = mean + K * innovation[:, None]
    A = np.eye(n) - K[:, :, None] * np.eye(n)[0]
    return mean, A @ cov @ np.swapaxes(A, -1, -2) + r * K[:, :, None] * K[:, None, :]


def smooth(z: np.ndarray, dt: float, process_std: float, noise_std: float, order: int = 3) -> np.ndarray:
    """Posterior means ``(K, d, order)`` of ``[p, v(, a)]`` given all measurements ``z (K, d)``
    of ``d`` independent axes: the Kalman filter forward (:func:`predict`, :func:`correct`), then
    the RTS backward pass
    ``m_k = m_k|k + C_k (m_{k+1} - m_{k+1|k})``, ``C_k = P_k|k F^T P_{k+1|k}^{-1}`` (a solve).

    The prior at the first measurement is ``N([z_0, 0, 0], diag(sigma^2, 1, 1))``
    (:data:`SMOOTHER_PRIOR_STD`)."""
    z = np.asarray(z, dtype=np.float64)
    K, d = z.shape
    if order not in (2, 3):
        raise ValueError(f"the smoother's model has order 2 or 3, got {order}")
    if not noise_std > 0.0:
        raise ValueError(f"smoothing needs a positive measurement std, got {noise_std}")
    F, Q, r = transition(dt, order), process_noise(dt, process_std, order), noise_std ** 2
    m = np.zeros((d, order))
    m[:, 0] = z[0]
    P = np.broadcast_to(np.diag([r] + [s * s for s in SMOOTHER_PRIOR_STD[:order - 1]]), (d, order, order)).copy()
    filtered, filtered_cov, predicted, predicted_cov = [], [], [], []
    for k in range(K):
        if k:
            m, P = predict(m, P, F, Q)
        predicted.append(m)
        predicted_cov.append(P)
        m, P = correct(m, P, z[k], r)
        filtered.append(m)
        filtered_cov.append(P)
    out = np.empty((K, d, order))
    out[-1] = filtered[-1]
    for k in range(K - 2, -1, -1):
        cross = filtered_cov[k] @ F.T                                   # P_k|k F^T
        C = np.swapaxes(np.linalg.solve(predicted_cov[k + 1], np.swapaxes(cross, -1, -2)), -1, -2)
        out[k] = filtered[k] + np.einsum("dij,dj->di", C, out[k + 1] - predicted[k + 1])
    return out
