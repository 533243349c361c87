"""PILCO-iLQR (thesis Algorithm 3, section 2.6).

* Iterations ``k < stop.initial_random_rollouts``: random controls, uniform in
  ``[-u_max, u_max]``, i.i.d. per step (thesis Algorithm 3) or each level held for
  ``stop.random_hold_s`` where the spec sets it.
* Later: a GP on all real transitions, inputs ``[x, sin/cos(angles), u]`` (the raw
  angle is kept, as the policy search and belief iLQR expect), targets ``x_{t+1} - x_t`` (eq. 2.18);
  control-limited iLQR in belief space ``b = (mu, vech Sigma)`` with a deterministic
  control (zero state-control covariance, thesis 2.6), analytic belief Jacobians and the
  expected saturating cost plus covariance and control terms
  (:mod:`pirem.algorithms.belief_ilqr`).  iLQR is warm-started from the previous
  iteration's controls, the GP hyperparameters from the previous fit (both restored on
  ``--resume`` by :meth:`PilcoIlqr.restore`).  With ``ilqr.belief_feedback`` the belief is
  propagated with the previous policy search's feedback ``K^mu`` on ``x - mu`` (closed-loop
  covariance; not in the thesis, which keeps the control deterministic).
* Executed policy: ``u_t = clip(u_bar_t + K^mu_t (x_t - mu_bar_t))`` with ``K^mu`` the
  mean columns of the belief-space feedback.
"""
from __future__ import annotations

import time

import numpy as np

from ..control.policies import TimeVaryingAffinePolicy
from ..spec import ExperimentSpec
from ..systems import Model, Rollout, angle_dims, contact_margin, training_smoother
from ..dataset import gp_snapshot, training_set
from .belief_ilqr import GPBeliefDynamics, belief_cost_from_spec, belief_ilqr_restarts, start_belief
from .ilqr_plan import belief_record
from .loop import Plan, is_success
from .pilco import fit_dynamics_gp, random_policy

__all__ = ["PilcoIlqr"]


class PilcoIlqr:
    """Algorithm ``pilco-ilqr``: GP transition model + belief-space iLQR."""

    name = "pilco-ilqr"
    learns = True

    def __init__(self, spec: ExperimentSpec, model: Model, u_max: np.ndarray):
        self.spec = spec
        self.u_max = np.asarray(u_max, dtype=np.float64)
        self.n = len(spec.target)
        self.angle_idx = angle_dims(spec)
        self._u_prev: np.ndarray | None = None
        self._K_prev: np.ndarray | None = None
        self._log_hyp: np.ndarray | None = None

    def restore(self, policy, gp_snapshot: dict | None) -> None:
        """Warm starts of a resumed run: the last plan's controls and feedback, GP hyperparameters."""
        if isinstance(policy, TimeVaryingAffinePolicy) and np.any(policy.K):
            self._u_prev = np.array(policy.u_ref)
            self._K_prev = np.array(policy.K)
        if gp_snapshot is not None:
            self._log_hyp = np.asarray(gp_snapshot["log_hyp"], dtype=np.float64)

    def _warm_start(self, history: list[Rollout]) -> np.ndarray:
        """The previous plan's controls, else those of the last rollout."""
        return self._u_prev if self._u_prev is not None else self._fresh_start(history)

    def _fresh_start(self, history: list[Rollout]) -> np.ndarray:
        T, m = self.spec.horizon, self.u_max.size
        u = np.zeros((T, m))
        last = history[-1].u
        u[:len(last)] = last[:T]
        return u

    def plan(self, iteration: int, history: list[Rollout], rng: np.random.Generator) -> Plan:
        spec = self.spec
        if iteration < spec.stop.initial_random_rollouts or not history:
            # Algorithm 3, init: i.i.d. uniform controls in [-u_max, u_max]
            return Plan(policy=random_policy(spec, self.u_max, rng, hold_s=spec.dt))
        t0 = time.perf_counter()
        X, Y, data = training_set(history, "transition", contact_margin(spec), angle_idx=self.angle_idx,
                                  smoother=training_smoother(spec))
        gp = fit_dynamics_gp(spec, X, Y, rng, self._log_hyp, data["columns"])
        t_gp = time.perf_counter() - t0
        K_c = self._K_prev if spec.ilqr.belief_feedback else None
        dyn = GPBeliefDynamics(gp, self.n, self.angle_idx, K_c, process_noise=spec.gp.noise == "process")
        failed = not is_success(history[-1], spec, measured=True)
        cost = belief_cost_from_spec(spec, u_ref=self._u_prev)      # trust region around the last plan
        bp = belief_ilqr_restarts(dyn, cost, start_belief(spec), self._warm_start(history),
                                  self.u_max, spec.ilqr, rng, failed, dyn.time_varying,
                                  fresh_u=self._fresh_start(history))
        elapsed = time.perf_counter() - t0
        res = bp.result
        self._u_prev = res.u.copy()
        self._K_prev = bp.K_mean.copy()
        self._log_hyp = np.array(gp.log_hyp)
        policy = TimeVaryingAffinePolicy(bp.mean, res.u, bp.K_mean, -self.u_max, self.u_max)
        return Plan(policy=policy, policy_search_s=elapsed, ilqr_trace=res.trace,
                    trajectory=dict(x=res.x, u=res.u, k=res.k, K=res.K, name="belief-plan"),
                    prediction=(bp.mean, bp.cov),
                    gp_snapshot=gp_snapshot(gp, data, X),
                    record=belief_record(bp, t_gp, elapsed - t_gp, X.shape[0]))
