"""PIREM-iLQR, open-loop and closed-loop (thesis Algorithm 4, section 2.6).

* Init: control-limited iLQR on the approximate model (:func:`plan_on_model`, cost
  ``ilqr.model_cost`` if given, else the deterministic saturating cost on trig features
  with the control penalty) gives ``x^a, u^a, K^a``.  The first real rollout executes
  ``u^a_t`` (open-loop) or ``u^a_t + K^a_t (x^r_t - x^a_t)`` (closed-loop).
* Later: a residual GP on ``xi = [x^a_t, u^a_t, Delta x_t, Delta u_t]`` with targets
  ``Delta x_{t+1} - Delta x_t`` (eqs. 2.58-2.62), ``Delta x = x^r - x^a``,
  ``Delta u = u^r - u^a``; belief-space iLQR on the residual system
  (:class:`~pirem.algorithms.belief_ilqr.ResidualBeliefDynamics`), the cost being the
  expected saturating cost of ``x^a_t + Delta x_t`` (moving target, eq. 2.67) plus the
  covariance and control terms; iLQR warm-started from the previous iteration.
* Optionally (``gp.residual_prior: model``, not in the thesis) the residual GP has the
  approximate model's linearisation ``[A_t - I, B_t] [Delta x; Delta u]`` as prior mean, so
  that away from the data the residual system responds like the model does.
* With ``ilqr.belief_feedback`` the belief is propagated with the previous search's
  residual feedback; the first residual search has none, and ``ilqr.belief_feedback_init:
  model`` (not in the thesis) gives it the model plan's gains ``K^a`` instead of letting
  its covariance grow under deterministic controls.
* Executed policy: ``SuperposedPolicy`` of ``u^a_t + K^a_t (x - x^a_t)`` (``K^a = 0``
  open-loop) and ``Delta u_bar_t + K^r_t (x - x^a_t - Delta mu_bar_t)``, i.e.
  ``u = u^a + K^a Delta x + Delta u_bar + K^r (Delta x - Delta mu_bar)``, clipped.
* ``ilqr.model_feedback: deviation`` (closed-loop, not in the thesis): the model's gains act on
  the deviation from the predicted mean only, ``u = c + (K^a + K^r) (Delta x - Delta mu_bar)``.
  The iLQR control ``c`` is then the mean total control, and its box ``|c| <= u_max`` is the
  limit the plant enforces; with ``K^a Delta x`` on the whole residual the planned mean control
  ``w + K^a Delta mu_bar`` leaves the box wherever the real system lags the model (the sponge
  ball), and the belief predicts tilt changes the plant cannot make.
* ``ilqr.model_feedback: learned`` (closed-loop, not in the thesis): once a residual GP is learned
  the executed gains are the belief-space iLQR's alone, ``u = c + K^r (Delta x - Delta mu_bar)``;
  the belief is propagated with the gains executed last (``K^a`` before the first residual
  search).  The model's gains come from a model without the real ball's stiction and lag: on the
  tilt *rate* they act as an integral of the position error, which winds the plate up against a
  ball that sticks short of the centre until it breaks away and rolls through (stick-slip);
  the learned belief knows where the ball does not respond.
"""
from __future__ import annotations

import time

import numpy as np

from ..control.policies import SuperposedPolicy, TimeVaryingAffinePolicy
from ..spec import ExperimentSpec
from ..systems import Model, Rollout, contact_margin, training_smoother
from .belief_ilqr import ResidualBeliefDynamics, belief_cost_from_spec, belief_ilqr_restarts, start_belief
from .costs import DeterministicCost, deterministic_cost
from ..dataset import gp_snapshot, training_set
from .ilqr_plan import belief_record, ilqr_record, model_prior, plan_on_model
from .loop import Plan, is_success
from .pilco import fit_dynamics_gp

__all__ = ["PiremIlqr", "model_plan_cost", "superposed_policy"]


def model_plan_cost(spec: ExperimentSpec) -> DeterministicCost:
    """Cost of the approximate-model plan: ``ilqr.model_cost`` (quadratic) if given, else
    the spec's cost as a deterministic cost (eq. 2.48 on trig features)."""
    return deterministic_cost(spec, spec.ilqr.model_cost)


def superposed_policy(x_a, u_a, K_a, dmu, du_bar, K_r, u_max) -> SuperposedPolicy:
    """``u = clip(u^a + K^a (x - x^a) + du_bar + K^r (x - x^a - dmu))`` (Algorithm 4)."""
    T, m, n = K_r.shape
    base = TimeVaryingAffinePolicy(x_a, u_a, np.zeros((T, m, n)) if K_a is None else K_a)
    residual = TimeVaryingAffinePolicy(np.asarray(x_a) + dmu, du_bar, K_r)
    return SuperposedPolicy(base, residual, -u_max, u_max)


class PiremIlqr:
    """Algorithms ``pirem-ilqr-open`` and ``pirem-ilqr-closed``."""

    learns = True

    def __init__(self, spec: ExperimentSpec, model: Model, u_max: np.ndarray, closed_loop: bool):
        self.spec = spec
        self.model = model
        self.u_max = np.asarray(u_max, dtype=np.float64)
        self.closed_loop = bool(closed_loop)
        self.name = "pirem-ilqr-closed" if closed_loop else "pirem-ilqr-open"
        self.n = len(spec.target)
        self._nominal = None
        self._prior: np.ndarray | None = None
        self._w_prev: np.ndarray | None = None
        self._Kr_prev: np.ndarray | None = None
        self._log_hyp: np.ndarray | None = None

    def nominal(self):
        """The approximate-model iLQR result ``(res, seconds)`` (computed once; deterministic)."""
        if self._nominal is None:
            t0 = time.perf_counter()
            res = plan_on_model(self.spec, self.model, model_plan_cost(self.spec), self.u_max)
            self._nominal = (res, time.perf_counter() - t0)
        return self._nominal

    @property
    def on_deviation(self) -> bool:
        """Whether the model's gains act on the deviation from the predicted mean (``ilqr.model_feedback``)."""
        return self.closed_loop and self.spec.ilqr.model_feedback == "deviation"

    @property
    def learned_gains_only(self) -> bool:
        """Whether the residual plans execute the learned gains alone (``ilqr.model_feedback: learned``)."""
        return self.closed_loop and self.spec.ilqr.model_feedback == "learned"

    def restore(self, policy, gp_snapshot: dict | None) -> None:
        """Warm starts of a resumed run: the last residual plan and GP hyperparameters."""
        if isinstance(policy, SuperposedPolicy):
            self._w_prev = np.asarray(policy.base.u_ref) + np.asarray(policy.residual.u_ref)
            self._Kr_prev = np.array(policy.residual.K)
            if self.on_deviation:                     # the stored gains are K^a + K^r
                self._Kr_prev = self._Kr_prev - self.nominal()[0].K
        if gp_snapshot is not None:
            self._log_hyp = np.asarray(gp_snapshot["log_hyp"], dtype=np.float64)

    def prior_gains(self) -> np.ndarray:
        """``G_t = [A_t - I, B_t] (T, n, n+m)``: the approximate model's linearisation along
        its plan (central differences), the residual GP's prior mean ``G_t [dx; du]``."""
        if self._prior is None:
            res = self.nominal()[0]
            self._prior = model_prior(self.model, res.x, res.u)
        return self._prior

    def plan(self, iteration: int, history: list[Rollout], rng: np.random.Generator) -> Plan:
        spec = self.spec
        res_a, t_model = self.nominal()
        x_a, u_a = res_a.x, res_a.u
        K_a = res_a.K if self.closed_loop else None
        T, m, n = res_a.K.shape
        if iteration == 0 or not history:
            policy = TimeVaryingAffinePolicy(x_a, u_a, res_a.K if self.closed_loop else np.zeros((T, m, n)),
                                             -self.u_max, self.u_max)
            return Plan(policy=policy, policy_search_s=t_model, ilqr_trace=res_a.trace,
                        trajectory=dict(x=x_a, u=u_a, k=res_a.k, K=res_a.K, name="model-plan"),
                        prediction=(x_a, np.zeros((T + 1, n, n))),
                        record=ilqr_record("model-ilqr", res_a, None, t_model))
        t0 = time.perf_counter()
        G = self.prior_gains() if spec.gp.residual_prior == "model" else None
        X, Y, data = training_set(history, "residual", contact_margin(spec),  # the GP models
                                  x_a=x_a, u_a=u_a, prior=G,                 # y - G_t [dx; du]
                                  inputs=spec.gp.residual_inputs, smoother=training_smoother(spec))
        gp = fit_dynamics_gp(spec, X, Y, rng, self._log_hyp, data["columns"])
        t_gp = time.perf_counter() - t0
        K_c = self._Kr_prev if spec.ilqr.belief_feedback else None
        if self.on_deviation:                   # the model's gains on the deviation from the mean only
            K_mean, K_c = None, res_a.K + (0.0 if K_c is None else K_c)
        elif self.learned_gains_only:           # propagated with the gains executed last
            K_mean = None
            if spec.ilqr.belief_feedback and K_c is None:
                K_c = res_a.K                   # the first residual search: the model plan's gains
        else:
            K_mean = K_a
            if K_c is None and spec.ilqr.belief_feedback and spec.ilqr.belief_feedback_init == "model":
                K_c = res_a.K                   # first residual search: the model plan's gains
        dyn = ResidualBeliefDynamics(gp, x_a, u_a, K_mean, K_c, prior=G, process_noise=spec.gp.noise == "process",
                                     state_inputs=spec.gp.residual_inputs == "state")
        b0 = start_belief(spec)
        b0[:n] -= x_a[0]
        w_init = u_a if self._w_prev is None else self._w_prev
        cost = belief_cost_from_spec(spec, offset=x_a, u_ref=w_init)   # trust region around the last plan
        failed = not is_success(history[-1], spec, measured=True)
        bp = belief_ilqr_restarts(dyn, cost, b0, w_init, self.u_max, spec.ilqr, rng, failed,
                                  time_varying=True, fresh_u=u_a)
        elapsed = time.perf_counter() - t0
        res = bp.result
        self._w_prev = res.u.copy()
        self._Kr_prev = bp.K_mean.copy()
        self._log_hyp = np.array(gp.log_hyp)
        if self.on_deviation:
            policy = superposed_policy(x_a, u_a, None, bp.mean, res.u - u_a, K_a + bp.K_mean, self.u_max)
        elif self.learned_gains_only:
            policy = superposed_policy(x_a, u_a, None, bp.mean, res.u - u_a, bp.K_mean, self.u_max)
        else:
            policy = superposed_policy(x_a, u_a, K_a, bp.mean, res.u - u_a, bp.K_mean, self.u_max)
        return Plan(policy=policy, policy_search_s=elapsed, ilqr_trace=res.trace,
                    trajectory=dict(x=res.x, u=res.u, k=res.k, K=res.K, name="residual-belief-plan"),
                    prediction=(x_a + bp.mean, bp.cov),
                    gp_snapshot=gp_snapshot(gp, data, X),
                    record=belief_record(bp, t_gp, elapsed - t_gp, X.shape[0]))
