"""Model-based iLQR: plan on the approximate model, execute the feedback policy.

The baseline every learning algorithm is compared with: control-limited iLQR
(thesis 2.5) on the approximate model from the mean start state gives the nominal
trajectory and gains, executed on the real plant as ``u = u_bar + K (x - x_bar)``.
PIREM-iLQR starts from exactly this plan (Algorithm 4, init).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..control.ilqr import finite_difference_derivatives, ilqr
from ..control.policies import TimeVaryingAffinePolicy
from ..spec import ExperimentSpec
from ..systems import Model, Rollout
from .costs import DeterministicCost
from .loop import Plan, PlanRecord


def model_prior(model: Model, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``G_t = [A_t - I, B_t] (T, n, n+m)``: the approximate model's linearisation along the
    trajectory ``x (T+1, n)``, ``u (T, m)`` (central differences), the residual GP's prior mean
    ``G_t [dx; du]`` (``gp.residual_prior: model``)."""
    A, B = finite_difference_derivatives(model.step, x[:-1], u)
    return np.concatenate([A - np.eye(x.shape[1]), B], axis=2)


def ilqr_record(kind: str, res, gp_fit_s: float | None, improve_s: float, n_data: int | None = None,
                restarts: int | None = None) -> PlanRecord:
    """The :class:`PlanRecord` of an iLQR plan (``res`` an :class:`~pirem.control.ilqr.ILQRResult`)."""
    return PlanRecord(kind, gp_fit_s=gp_fit_s, improve_s=improve_s, n_data=n_data,
                      initial_cost=float(res.trace[0]["cost"]) if res.trace else None,
                      predicted_cost=float(res.cost), iterations=res.iterations, converged=bool(res.converged),
                      restarts=restarts, message=res.message)


def belief_record(bp, gp_fit_s: float, improve_s: float, n_data: int) -> PlanRecord:
    """The :class:`PlanRecord` of a belief-space iLQR plan (a ``BeliefPlan``)."""
    rec = ilqr_record("belief-ilqr", bp.result, gp_fit_s, improve_s, n_data, bp.restarts)
    rec.failed_evaluations = bp.failed_candidates
    if bp.warm_start_failed:
        rec.message = f"warm start not finite, planned from a fresh start; {rec.message}"
    return rec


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
                    record=ilqr_record("model-ilqr", res, None, elapsed))
