"""Pendulum swing-up (thesis 3.1, eq. 3.1): batched model and the "real" plant.

State ``x = [dtheta, theta]`` with ``theta = 0`` hanging down, control ``u`` a torque.
``theta'' = (u - b theta' - m g l sin(theta) / 2) / (m l^2 / 3)``, zero-order hold
over ``dt`` integrated with RK4 substeps.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base import STATUS_OK


@dataclass(frozen=True)
class Pendulum:
    """Deterministic batched pendulum dynamics ``step((B,2), (B,1)) -> (B,2)`` (eq. 3.1)."""

    friction: float = 0.7
    mass: float = 1.0
    length: float = 1.0
    gravity: float = 9.82
    dt: float = 0.1
    substeps: int = 10
    state_dim: int = 2
    control_dim: int = 1
    angle_dims: tuple[int, ...] = (1,)

    def acceleration(self, dtheta: np.ndarray, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``theta''`` of eq. 3.1 for batches of angular velocities, angles and torques."""
        inertia = self.mass * self.length**2 / 3.0
        return (u - self.friction * dtheta - 0.5 * self.mass * self.gravity * self.length * np.sin(theta)) / inertia

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One control step of length ``dt`` with the torque held constant (RK4 substeps)."""
        x = np.asarray(x, dtype=float)
        w, th = x[..., 0], x[..., 1]
        tau = np.asarray(u, dtype=float)[..., 0]
        h = self.dt / self.substeps
        acc = self.acceleration
        for _ in range(self.substeps):
            a1 = acc(w, th, tau)
            w2 = w + 0.5 * h * a1
            a2 = acc(w2, th + 0.5 * h * w, tau)
            w3 = w + 0.5 * h * a2
            a3 = acc(w3, th + 0.5 * h * w2, tau)
            w4 = w + h * a3
            a4 = acc(w4, th + h * w3, tau)
            th = th + (h / 6.0) * (w + 2.0 * w2 + 2.0 * w3 + w4)
            w = w + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return np.stack([w, th], axis=-1)


@dataclass
class PendulumPlant:
    """The "real" pendulum: Gaussian start state, optional Gaussian measurement noise
    (``noise_std``: a scalar or one std per state).

    ``reset(rng)`` samples the start state; the same generator then draws the
    measurement noise, so one seed gives one rollout.
    """

    model: Pendulum
    start_mean: np.ndarray
    start_std: np.ndarray
    noise_std: float | np.ndarray = 0.0
    _state: np.ndarray | None = field(default=None, repr=False)
    _rng: np.random.Generator | None = field(default=None, repr=False)

    @property
    def state_dim(self) -> int:
        return self.model.state_dim

    @property
    def control_dim(self) -> int:
        return self.model.control_dim

    @property
    def dt(self) -> float:
        return self.model.dt

    def _measure(self) -> np.ndarray:
        std = np.broadcast_to(np.asarray(self.noise_std, dtype=float), (self.state_dim,))
        if not np.any(std):
            return self._state.copy()
        return self._state + std * self._rng.standard_normal(self.state_dim)

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        self._rng = rng
        self._state = np.asarray(self.start_mean, float) + np.asarray(self.start_std, float) * rng.standard_normal(self.state_dim)
        return self._measure()

    def step(self, u: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("PendulumPlant.step called before reset")
        self._state = self.model.step(self._state[None], np.asarray(u, float).reshape(1, -1))[0]
        status = STATUS_OK if np.all(np.isfinite(self._state)) else "nan"
        return self._measure(), {"status": status, "true_state": self._state.copy()}

    def close(self) -> None:
        self._state = None
