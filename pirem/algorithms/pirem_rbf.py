"""PIREM (thesis Algorithm 2, section 2.4): policy improvement with residual model learning.

Init (iteration 0): the squashed RBF policy ``pi^a`` is optimised for the approximate
model (:func:`optimise_approximate_policy`): centres seeded on a control-limited iLQR
swing-up of the model, then L-BFGS-B on the mean saturating cost of deterministic
closed-loop rollouts of the model from the start mean and the ``2n`` sigma points of
the start distribution, with exact forward tangents through the model's central
finite-difference Jacobians
(:func:`~pirem.algorithms.policy_search.deterministic_cost_and_grad`).  Deterministic
rollouts were chosen over an EKF-style belief: the model is known and cheap, the
gradient is exact, and the sigma points make ``pi^a`` robust to the start spread.  Its
rollout from the start mean is the nominal trajectory ``x^a_t, u^a_t`` (pre-squash
controls ``p^a_t``, ``u^a_t = u_max sigma(p^a_t)``); ``pi^a`` itself is executed on the
plant (the first real rollout).  The init's wall time is that iteration's
``policy_search_s``.

Later iterations: the residual set (:func:`~pirem.algorithms.dataset.residual_dataset`,
inputs ``[x^a, u^a, Dx, Du]``, targets ``Dx_{t+1} - Dx_t``, eqs. 2.58-2.62) of all real
rollouts trains the GP; the residual ``Dx_t ~ N(mu_t, Sigma_t)`` is predicted by moment
matching with the deterministic ``x^a_t, u^a_t`` inputs (zero variance), the cost is the
saturating cost of ``x^a_t + Dx_t`` (the moving target of eq. 2.67), and the residual
RBF policy ``pi~_r(Dx)`` is optimised by L-BFGS-B with the analytic gradient, warm-started from
the previous iteration's.  Not in the thesis: with ``gp.residual_prior: model`` the GP's prior
mean is the model's linearisation along the nominal, and with ``gp.residual_inputs: state`` the
GP reads the real state and control ``[x^a + Dx, u^a + Du]`` and so learns the model's mismatch
as a function of the real state (:class:`~pirem.algorithms.policy_search.ResidualTask`).  With
``policy.restarts`` (not in the thesis) further searches start
from fresh random residual policies and the lowest expected cost wins (as PILCO's), in
``policy.search_workers`` processes (:mod:`~pirem.algorithms.parallel_searches`, the same result
for any number).

Superposition: the real control is ``u_t = u_max sigma(p^a_t + pi~_r(x_t - x^a_t))``
(:class:`~pirem.control.policies.ResidualPolicy`), i.e. ``u^a_t`` plus a residual
control, superposed *before* the squashing so that the control limits hold exactly
in the prediction as on the plant (an additive ``u^a_t + pi_r`` would be clipped on
the plant but not in the moment-matched prediction).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..control.cost import saturating
from ..control.policies import RBFPolicy, ResidualPolicy
from ..control.squash import inverse_squash
from ..gp.exact import pin_inactive
from ..spec import ExperimentSpec, SaturatingCostSpec
from ..systems import Model, Rollout, angle_dims, contact_margin, training_smoother
from .costs import DeterministicCost, deterministic_cost, saturating_cost
from ..dataset import gp_snapshot, training_set
from .ilqr_plan import model_prior, plan_on_model
from .loop import Plan
from .parallel_searches import run_searches
from .pilco import (best_search, fit_dynamics_gp, init_rbf_policy, optimise_policy, policy_input_mask,
                    search_record, start_distribution)
from .policy_search import ResidualTask, deterministic_cost_and_grad, expected_cost, predict_trajectory, prepare_gp

__all__ = ["Pirem", "optimise_approximate_policy", "policy_on_plan", "sigma_points"]


def sigma_points(mean, std) -> np.ndarray:
    """The mean and ``mean +- sqrt(n) std_i e_i``: ``(2n+1, n)`` start states."""
    mean = np.asarray(mean, dtype=np.float64)
    std = np.broadcast_to(np.asarray(std, dtype=np.float64), mean.shape)
    n = mean.size
    D = np.sqrt(n) * np.diag(std)
    return np.concatenate([mean[None], mean + D, mean - D])


def optimise_approximate_policy(spec: ExperimentSpec, model: Model, u_max, rng, cost=None, max_iter=None):
    """``pi^a``: a squashed RBF policy for the approximate model (Algorithm 2, init).

    1. Control-limited iLQR (thesis 2.5) on the model from the start mean with the
       saturating cost widened 4x (from the hanging state the task's cost is flat) and a
       small control penalty (``1e-3 u^2 / 2``, a smooth trajectory).
    2. RBF fit: ``n_basis`` centres on the iLQR states, pseudo-targets the pre-squash
       values ``sigma^{-1}(u_t / u_max)`` of its controls, length-scales half the state std.
    3. Refinement: L-BFGS-B on the task's saturating cost of deterministic closed-loop
       rollouts of the model from the start mean and the ``2n`` sigma points of the start
       distribution (its std ``policy.approx_start_std``, default ``start.std``), with exact
       forward tangents through the model's finite-difference Jacobians.

    With ``policy.restarts`` (not in the thesis) steps 2-3 run ``1 + restarts`` times, each
    from its own draw of centres on the one iLQR plan (:func:`policy_on_plan`), and the lowest
    refined cost wins: the fitted network follows the iLQR swing-up too poorly to start from
    (its closed loop stays down), so a single refinement can end in a policy that spins through
    upright on the model (docs/pendulum-study.md).  The refinements run in
    ``policy.search_workers`` processes (the same result for any number).

    Returns ``(policy, OptimResult of the winning step 3, iLQR result)``.
    """
    cost = cost or saturating_cost(spec)
    T = spec.horizon
    m0 = np.asarray(spec.start.mean, dtype=np.float64)
    c = spec.cost
    if isinstance(c, SaturatingCostSpec):
        # the saturating cost on the raw state, 4x wider (a gradient all the way down to
        # the hanging start), and a small control penalty for a smooth, fittable hold
        n = len(spec.target)
        w = np.ones(n) if c.weights is None else np.asarray(c.weights, dtype=np.float64)
        sat = saturating(np.asarray(spec.target, dtype=np.float64), w, 4.0 * np.asarray(c.width, dtype=np.float64))
        rw = max(c.control_weight, 1e-3)
        plan_cost = DeterministicCost(lambda x, u, t: sat(x) + 0.5 * rw * np.sum(np.asarray(u) ** 2, axis=-1), sat)
    else:
        plan_cost = deterministic_cost(spec)
    lq = plan_on_model(spec, model, plan_cost, u_max)
    policies = [policy_on_plan(lq, spec.policy.n_basis, u_max, policy_input_mask(spec, u_max), rng)
                for _ in range(1 + spec.policy.restarts)]
    a = spec.policy.approx_start_std
    X0 = sigma_points(m0, spec.start.std_vector() if a is None else a)
    max_iter = max_iter or spec.policy.approx_max_iter

    def objective(pol):
        out = deterministic_cost_and_grad(pol, model, X0, T, cost)
        return out["J"], out["grad"]

    results = run_searches([lambda p=p: optimise_policy(p, objective, max_iter) for p in policies],
                           spec.policy.search_workers)
    best = int(np.argmin([r.cost for r in results]))   # the first of equal costs
    policy, res = policies[best], results[best]
    policy.set_params(res.theta)   # a worker's search left its parameters in the worker
    return policy, res, lq


def policy_on_plan(lq, n_basis: int, u_max: np.ndarray, active, rng) -> RBFPolicy:
    """A squashed RBF policy seeded on an iLQR plan ``lq`` (``x (T+1, n)``, ``u (T, m)``):
    ``n_basis`` centres on its states (evenly spaced steps, the rest drawn from ``rng``, plus
    ``1e-3`` jitter), pseudo-targets the pre-squash values of their controls, length-scales
    half the plan's state std."""
    T, n = lq.u.shape[0], lq.x.shape[1]
    idx = np.unique(np.linspace(0, T, n_basis).round().astype(int))
    idx = np.concatenate([idx, rng.choice(np.setdiff1d(np.arange(T), idx), size=max(0, n_basis - idx.size),
                                          replace=False)])
    idx = np.minimum(idx, T - 1)[:n_basis]
    states = lq.x[idx] + 1e-3 * rng.standard_normal((idx.size, n))
    std = np.std(lq.x, axis=0)
    std = np.where(std > 1e-6, std, 1.0)
    return RBFPolicy(states, inverse_squash(lq.u[idx], u_max),
                     pin_inactive(np.tile(np.log(0.5 * std), (u_max.size, 1)), active, std), u_max, active=active)


class Pirem:
    """Algorithm 2: approximate-model policy, residual GP, residual policy search."""

    name = "pirem"
    learns = True

    def __init__(self, spec: ExperimentSpec, model: Model, u_max: np.ndarray):
        self.spec = spec
        self.model = model
        self.u_max = np.asarray(u_max, dtype=np.float64)
        self.angle_idx = angle_dims(spec)
        self.cost = saturating_cost(spec)
        self.nominal: ResidualTask | None = None
        self.pi_a: RBFPolicy | None = None
        self.theta: np.ndarray | None = None
        self.log_hyp: np.ndarray | None = None

    def _init(self, rng):
        t0 = time.perf_counter()
        pi_a, res, lq = optimise_approximate_policy(self.spec, self.model, self.u_max, rng, self.cost)
        self._ilqr = lq
        m0 = np.asarray(self.spec.start.mean, dtype=np.float64)
        out = deterministic_cost_and_grad(pi_a, self.model, m0[None], self.spec.horizon, self.cost,
                                          gradient=False, keep=True)
        x_a, u_a = out["x"][0], out["u"][0]
        prior = model_prior(self.model, x_a, u_a) if self.spec.gp.residual_prior == "model" else None
        self.nominal = ResidualTask(x_a=x_a, u_a=u_a, p_a=out["p"][0], prior=prior,
                                    state_inputs=self.spec.gp.residual_inputs == "state")
        self.pi_a = pi_a
        return res, time.perf_counter() - t0, float(out["J"])

    def restore(self, policy, gp_snapshot: dict | None) -> None:
        """Warm starts of a resumed run: the last residual policy and GP hyperparameters."""
        if isinstance(policy, ResidualPolicy):
            self.theta = policy.inner.get_params()
        if gp_snapshot is not None:
            self.log_hyp = np.asarray(gp_snapshot["log_hyp"], dtype=np.float64)

    def plan(self, iteration: int, history: list[Rollout], rng: np.random.Generator) -> Plan:
        spec = self.spec
        if self.nominal is None or not history:
            # iteration 0 draws from default_rng([seed, 0]); a resumed run rebuilds the
            # same pi^a (and nominal trajectory) from that generator
            init_rng = rng if not history else np.random.default_rng([spec.seed, 0])
            res, elapsed, J_nom = self._init(init_rng)
            if not history:
                nom = self.nominal
                return Plan(policy=self.pi_a, policy_search_s=elapsed, optimizer_trace=res.trace,
                            trajectory=dict(x=nom.x_a, u=nom.u_a, k=nom.u_a,
                                            K=np.zeros(nom.u_a.shape + (nom.x_a.shape[1],)), name="approximate"),
                            record=search_record("approximate-policy", res, J_nom, None, elapsed, None))
        nom = self.nominal
        t0 = time.perf_counter()
        X, Y, data = training_set(history, "residual", contact_margin(spec), x_a=nom.x_a, u_a=nom.u_a,
                                  prior=nom.prior, inputs=spec.gp.residual_inputs, smoother=training_smoother(spec))
        gp = fit_dynamics_gp(spec, X, Y, rng, self.log_hyp, data["columns"])
        t_gp = time.perf_counter() - t0
        self.log_hyp = np.array(gp.log_hyp)
        dxs = np.concatenate([r.x[: nom.u_a.shape[0] + 1] - nom.x_a[: r.x.shape[0]] for r in history])
        inner, *fresh = [init_rbf_policy(spec.policy.n_basis, dxs, self.u_max, rng,
                                         active=policy_input_mask(spec, self.u_max))
                         for _ in range(1 + spec.policy.restarts)]
        m0, s0 = start_distribution(spec)
        dm0 = m0 - nom.x_a[0]
        T = min(spec.horizon, nom.u_a.shape[0])
        g = prepare_gp(gp, process_noise=spec.gp.noise == "process")
        task = dataclasses.replace(nom, proximal_weight=spec.policy.residual_proximal_weight)

        def objective(pol):
            return expected_cost(pol, g, dm0, s0, T, self.cost, residual=task)

        inner, res, flat = best_search(inner, fresh, self.theta, objective, spec.policy.max_iter,
                                       spec.policy.search_workers)
        self.theta = inner.get_params()
        elapsed = time.perf_counter() - t0
        mean, cov, J = predict_trajectory(inner, g, dm0, s0, T, self.cost, residual=nom)
        policy = ResidualPolicy(inner, nom.x_a, nom.p_a, self.u_max)
        return Plan(policy=policy, policy_search_s=elapsed, optimizer_trace=res.trace,
                    prediction=(mean, cov),
                    gp_snapshot=gp_snapshot(gp, data, X),
                    record=search_record("pirem", res, J, t_gp, elapsed - t_gp, X.shape[0],
                                         restarts=spec.policy.restarts or None, flat_warm_start=flat))
