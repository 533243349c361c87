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

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Time derivative ``[theta'', theta']`` of a batch of states under torques ``u``."""
        dtheta, theta = x[..., 0], x[..., 1]
        inertia = self.mass * self.length**2 / 3.0
        ddtheta = (u[..., 0] - self.friction * dtheta
                   - self.mass * self.gravity * self.length * np.sin(theta) / 2.0) / inertia
        return np.stack([ddtheta, dtheta], axis=-1)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One control step of length ``dt`` with the torque held constant (RK4)."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = self.derivative(x, u)
            k2 = self.derivative(x + 0.5 * h * k1, u)
            k3 = self.derivative(x + 0.5 * h * k2, u)
            k4 = self.derivative(x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x


@dataclass
class PendulumPlant:
    """The "real" pendulum: Gaussian start state, optional Gaussian measurement noise.

    ``reset(rng)`` samples the start state; the same generator then draws the
    measurement noise, so one seed gives one rollout.
    """

    model: Pendulum
    start_mean: np.ndarray
    start_std: np.ndarray
    noise_std: float = 0.0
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
        if self.noise_std == 0.0:
            return self._state.copy()
        return self._state + self.noise_std * self._rng.standard_normal(self.state_dim)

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
