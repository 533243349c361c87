"""Delay-compensated state: the plant seen through a Smith predictor (not in the thesis).

A plate whose tilt follows the command ``d`` control steps late is not Markov in the measured
``(x, v, theta)``: the next tilt depends on commands already sent.  The controller knows those
commands, so it can predict where the measured state goes once they have acted,
``x~_t = f^d(x_t; u_{t-d}, ..., u_{t-1})`` through the approximate model ``f``.  With a pure input
delay and an exact model, ``x~_{t+1} = f(x~_t, u_t)``: the predicted state is Markov again, a
delay-free system that every algorithm plans and learns on unchanged (the residual GP learns the
model's error, not the delay).  At rest with nothing in flight ``x~ = x``.

The plant's measured state stays in ``info["measured_state"]`` (stored with the rollout);
``info["true_state"]``, which judges a hold, is untouched.
"""
from __future__ import annotations

from collections import deque
from typing import Any, Callable

import numpy as np

from .base import Model, Plant


class DelayCompensatedPlant:
    """A :class:`~pirem.systems.base.Plant` whose state is the prediction ``steps`` control steps
    ahead; ``model`` clips a control to the rate limit as the plant does (``model_from_spec``'s)."""

    def __init__(self, plant: Plant, model: Model, steps: int):
        if steps < 1:
            raise ValueError(f"delay compensation needs at least 1 step, got {steps}")
        self.plant, self.model, self.steps = plant, model, int(steps)
        self.state_dim, self.control_dim, self.dt = plant.state_dim, plant.control_dim, plant.dt
        self._in_flight: deque[np.ndarray] = deque(maxlen=self.steps)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``f^d(x; commands in flight)``: the approximate model run over the last ``steps`` commands."""
        for u in self._in_flight:
            x = self.model.step(x[None], u[None])[0]
        return x

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Reset the plant; nothing is in flight (zero commands), so the ball at rest on a level
        plate is where it is measured."""
        x = np.asarray(self.plant.reset(rng), dtype=float)
        self._in_flight.extend(np.zeros((self.steps, self.control_dim)))
        return self.predict(x)

    def step(self, u: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """Step the plant; the predicted state, the measurement in ``info["measured_state"]``."""
        x, info = self.plant.step(u)
        x = np.asarray(x, dtype=float)
        applied = np.asarray(info.get("applied_control", u), dtype=float).reshape(self.control_dim)
        self._in_flight.append(applied)
        info = dict(info, measured_state=x.copy())
        if not np.all(np.isfinite(x)):      # a failed step: no prediction from a NaN state
            return x, info
        return self.predict(x), info

    def admit(self, policy: Callable[[np.ndarray, int], np.ndarray], x: np.ndarray, horizon: int) -> float:
        """A served plant's admission test (:meth:`~pirem.systems.RemotePlant.admit`) of the
        prediction and ``policy`` together: the period must fit both.  0 for a plant without one."""
        admit = getattr(self.plant, "admit", None)
        if admit is None:
            return 0.0
        return admit(lambda xm, t: policy(self.predict(xm), t), x, horizon)

    def close(self) -> None:
        self.plant.close()
