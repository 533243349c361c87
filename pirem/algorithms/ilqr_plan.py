"""Model-based iLQR: plan on the approximate model, execute the feedback policy.

The baseline every learning algorithm is compared with: control-limited iLQR
(thesis 2.5) on the approximate model from the mean start state gives the nominal
trajectory and gains, executed on the real plant as ``u = u_bar + K (x - x_bar)``.
PIREM-iLQR starts from exactly this plan (Algorithm 4, init).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..control.ilqr import ilqr
from ..control.policies import TimeVaryingAffinePolicy
from ..spec import ExperimentSpec
from ..systems import Model, Rollout
from .loop import Plan


@dataclass
class DeterministicCost:
    """A batched running/final cost pair for iLQR (with optional analytic derivatives)."""

    running: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    final: Callable[[np.ndarray], np.ndarray]
    running_derivatives: Callable | None = None
    final_derivatives: Callable | None = None


def initial_controls(spec: ExperimentSpec, control_dim: int) -> np.ndarray:
    """The iLQR initial control sequence ``(T, m)`` from ``ilqr.init_control``."""
    value = np.broadcast_to(np.asarray(spec.ilqr.init_control, float), (control_dim,))
    return np.tile(value, (spec.horizon, 1))


def plan_on_model(spec: ExperimentSpec, model: Model, cost: DeterministicCost, u_max: np.ndarray,
                  x0: np.ndarray | None = None, u_init: np.ndarray | None = None):
    """Control-limited iLQR on ``model`` from ``x0`` (default: the start mean)."""
    s = spec.ilqr
    x0 = np.asarray(spec.start.mean, float) if x0 is None else x0
    u_init = initial_controls(spec, model.control_dim) if u_init is None else u_init
    return ilqr(model.step, cost.running, cost.final, x0, u_init, u_min=-u_max, u_max=u_max,
                max_iter=s.max_iter, tol=s.tol, grad_tol=s.grad_tol, reg_init=s.reg_init,
                reg_factor=s.reg_factor, reg_min=s.reg_min, reg_max=s.reg_max,
                running_cost_derivatives=cost.running_derivatives,
                final_cost_derivatives=cost.final_derivatives)


@dataclass
class ModelIlqr:
    """Algorithm ``ilqr``: one plan on the approximate model, nothing learned."""

    spec: ExperimentSpec
    model: Model
    cost: DeterministicCost
    u_max: np.ndarray
    name: str = "ilqr"
    learns: bool = False

    def plan(self, iteration: int, history: list[Rollout], rng: np.random.Generator) -> Plan:
        t0 = time.perf_counter()
        res = plan_on_model(self.spec, self.model, self.cost, self.u_max)
        elapsed = time.perf_counter() - t0
        policy = TimeVaryingAffinePolicy(res.x, res.u, res.K, -self.u_max, self.u_max)
        return Plan(policy=policy, policy_search_s=elapsed, ilqr_trace=res.trace,
                    trajectory=dict(x=res.x, u=res.u, k=res.k, K=res.K, name="plan"),
                    extras={"converged": res.converged, "iterations": res.iterations, "plan_cost": res.cost})
