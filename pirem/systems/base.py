"""Model and Plant protocols, and the Rollout record every system produces.

A *model* is a batched, deterministic transition function ``x_next = step(x, u)`` with
shapes ``(B, n), (B, m) -> (B, n)``: the approximate model of PIREM, or the dynamics an
optimiser plans on.  A *plant* is the "real" system: it is reset to a measured start
state, stepped one control at a time, and reports a status per step.  Algorithms only
see these two protocols, so every algorithm runs on every system unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

#: Plant status of a step that went as expected.
STATUS_OK = "ok"


@runtime_checkable
class Model(Protocol):
    """Batched deterministic dynamics ``(B, n), (B, m) -> (B, n)``."""

    state_dim: int
    control_dim: int
    dt: float

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class Plant(Protocol):
    """The system that is executed: reset, step, close.

    ``step`` returns the *measured* next state and an info dict with at least
    ``"status"`` (``STATUS_OK`` or a reason the rollout must end, e.g. ``"nan"``,
    ``"ball_off_plate"``); a plant may add more keys (``"fence_contact"``,
    ``"true_state"``, ``"tilt"``).
    """

    state_dim: int
    control_dim: int
    dt: float

    def reset(self, rng: np.random.Generator) -> np.ndarray: ...

    def step(self, u: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]: ...

    def close(self) -> None: ...


#: A feedback policy executed on a plant: ``u_t = policy(x_t, t)``.
Policy = Callable[[np.ndarray, int], np.ndarray]


@dataclass
class Rollout:
    """One execution of a policy on a plant.

    ``x`` holds the measured states ``(T+1, n)``, ``u`` the applied controls ``(T, m)``,
    ``t`` the times ``(T+1,)``.  A rollout that ended early (status not ``"ok"``) is
    shorter than the horizon.  ``extras`` maps names to per-step arrays of length ``T``
    (e.g. ``fence_contact``, ``true_state``); ``message`` explains a failure.
    """

    x: np.ndarray
    u: np.ndarray
    t: np.ndarray
    status: str = STATUS_OK
    message: str = ""
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(self.u.shape[0])

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK


def clip_control(u: np.ndarray, u_min: np.ndarray | None, u_max: np.ndarray | None) -> np.ndarray:
    """Clip a control (or a batch) to the box ``[u_min, u_max]`` (either may be None)."""
    if u_min is None and u_max is None:
        return u
    return np.clip(u, u_min, u_max)


def run_episode(plant: Plant, policy: Policy, horizon: int, rng: np.random.Generator,
                u_min: np.ndarray | None = None, u_max: np.ndarray | None = None) -> Rollout:
    """Reset ``plant`` with ``rng`` and apply ``policy`` for ``horizon`` steps.

    Controls are clipped to the limits before they are applied; the rollout records the
    control the plant reports as ``info["applied_control"]`` where it has one (a served plant
    holds a late command and clips to its own limits).  The episode stops
    early when the plant reports a status other than ``"ok"``; nothing is raised, the
    rollout carries the status and message instead.
    """
    x = np.asarray(plant.reset(rng), dtype=float)
    xs, us, infos = [x], [], []
    status, message = STATUS_OK, ""
    for t in range(horizon):
        u = clip_control(np.asarray(policy(x, t), dtype=float).reshape(plant.control_dim), u_min, u_max)
        x, info = plant.step(u)
        x = np.asarray(x, dtype=float)
        us.append(np.asarray(info.get("applied_control", u), dtype=float).reshape(plant.control_dim))
        infos.append(info)
        status = info.get("status", STATUS_OK)
        if status != STATUS_OK or not np.all(np.isfinite(x)):
            if status == STATUS_OK:
                status = "nan"
            message = info.get("message", f"plant reported {status!r} at step {t}")
            if np.all(np.isfinite(x)):
                xs.append(x)
            else:
                us.pop()
                infos.pop()
            break
        xs.append(x)
    n_steps = len(us)
    extras: dict[str, np.ndarray] = {}
    for key in (infos[0].keys() if infos else ()):
        if key in ("status", "message", "applied_control"):
            continue
        try:
            extras[key] = np.asarray([info[key] for info in infos[:n_steps]])
        except (KeyError, ValueError):
            continue
    return Rollout(
        x=np.asarray(xs[: n_steps + 1]),
        u=np.asarray(us, dtype=float).reshape(n_steps, plant.control_dim),
        t=np.arange(n_steps + 1) * plant.dt,
        status=status,
        message=message,
        extras=extras,
    )
