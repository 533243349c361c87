"""PILCO (thesis Algorithm 1, section 2.2).

Iteration 0 (and up to ``stop.initial_random_rollouts``) applies random controls.
Every later iteration fits the dynamics GP on all real transitions so far
(:func:`~pirem.algorithms.dataset.transition_dataset`, inputs ``[x, sin/cos(angles), u]``,
targets ``x_{t+1} - x_t``) and minimises the expected long-term saturating cost
``J(theta)`` (eq. 2.15) of the squashed RBF policy by L-BFGS-B with the analytic
gradient (eqs. 2.36-2.39, :mod:`~pirem.algorithms.policy_search`), warm-started from
the previous iteration's policy.  With ``policy.restarts`` (not in the thesis) further
searches start from fresh random policies and the lowest expected cost wins; with
``policy.search_workers`` they run at once in worker processes (same results,
:mod:`~pirem.algorithms.parallel_searches`).

``policy_search_s`` is the wall time of GP training plus policy optimisation (thesis
table 3.1).  Warm starts (GP hyperparameters, policy parameters) live in the
algorithm object; a resumed run gets them back from the store through ``restore``.
"""
from __future__ import annotations

import time

import numpy as np

from ..control.policies import RBFPolicy, TimeVaryingAffinePolicy, TrigInputPolicy
from ..gp import GPError, fit_gp
from ..gp.exact import pin_inactive
from ..spec import ExperimentSpec
from ..systems import Model, Rollout, angle_dims, contact_margin, training_smoother
from .costs import saturating_cost
from ..dataset import active_inputs, gp_snapshot, training_set
from .loop import Plan, PlanRecord, stage
from .parallel_searches import run_searches
from .policy_search import expected_cost, minimize_policy, predict_trajectory, prepare_gp

__all__ = ["Pilco", "random_policy", "fit_dynamics_gp", "init_rbf_policy", "init_policy", "policy_input_mask",
           "start_distribution", "search_from_previous", "best_search"]


def start_distribution(spec: ExperimentSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(mu_0, Sigma_0)`` of the start state (eq. 2.15)."""
    std = np.asarray(spec.start.std_vector(), dtype=np.float64)
    return np.asarray(spec.start.mean, dtype=np.float64), np.diag(std**2)


def random_policy(spec: ExperimentSpec, u_max: np.ndarray, rng: np.random.Generator,
                  hold_s: float = 0.5) -> TimeVaryingAffinePolicy:
    """Random controls as an open-loop affine policy (``K = 0``): levels held for
    ``stop.random_hold_s`` seconds, or ``hold_s`` (the algorithm's default) where the spec
    leaves it unset (piecewise constant; one step: i.i.d. per step).
    Held values excite the system far more than per-step draws that average out.  Levels are
    ``U(-u_max, u_max)`` (``stop.random_levels: uniform``) or ``+-u_max`` with random signs
    (``extremes``: a random telegraph signal, which pumps more energy into an under-actuated
    swing; not in the thesis)."""
    T, n, m = spec.horizon, len(spec.target), u_max.size
    hold_s = hold_s if spec.stop.random_hold_s is None else spec.stop.random_hold_s
    hold = max(1, int(round(hold_s / spec.dt)))
    shape = (-(-T // hold), m)
    if spec.stop.random_levels == "extremes":
        levels = rng.choice([-1.0, 1.0], size=shape) * u_max
    else:
        levels = rng.uniform(-1.0, 1.0, size=shape) * u_max
    u = np.repeat(levels, hold, axis=0)[:T]
    return TimeVaryingAffinePolicy(np.zeros((T + 1, n)), u, np.zeros((T, m, n)), -u_max, u_max)


def fit_dynamics_gp(spec: ExperimentSpec, X, Y, rng, previous=None, columns=None):
    """``fit_gp`` with the spec's settings, warm-started from ``previous`` log-hyperparameters
    unless ``gp.warm_start`` is false (start 0; the restarts perturb it).  Falls back to the
    data initialisation on failure, recorded as ``fit_info["warm_start_failed"]`` (stored in
    the GP snapshot).  ``columns`` (the training record's column names) map ``gp.input_groups``
    to per-output inputs."""
    g = spec.gp
    kw = dict(sparse_above=g.sparse_above, n_inducing=g.n_inducing, restarts=g.restarts, max_iter=g.max_iter,
              fit_points=g.fit_points,
              active=None if columns is None else active_inputs(columns, g.input_groups, Y.shape[1]))
    with stage("GP fit"):
        if g.warm_start and previous is not None and np.shape(previous) == (Y.shape[1], X.shape[1] + 2):
            try:
                return fit_gp(X, Y, rng, init_log_hyp=previous, **kw)
            except GPError as exc:
                gp = fit_gp(X, Y, rng, **kw)
                gp.fit_info = {**(gp.fit_info or {}), "warm_start_failed": str(exc)}
                return gp
        return fit_gp(X, Y, rng, **kw)


def init_rbf_policy(n_basis: int, states: np.ndarray, u_max: np.ndarray, rng: np.random.Generator,
                    target_scale: float = 0.1, ell_factor: float = 1.0, active=None) -> RBFPolicy:
    """PILCO-style random RBF policy: centres drawn from ``states`` (rows, with a little
    noise), length-scales ``ell_factor`` times the std of ``states``, pseudo-targets
    ``target_scale * N(0, 1)``; ``active (m, n)``: the states each control reads
    (:func:`~pirem.gp.exact.pin_inactive` for the others)."""
    states = np.atleast_2d(np.asarray(states, dtype=np.float64))
    std = np.std(states, axis=0)
    std = np.where(std > 1e-6, std, 1.0)
    rows = rng.choice(states.shape[0], size=n_basis, replace=states.shape[0] < n_basis)
    centres = states[rows] + 0.1 * std * rng.standard_normal((n_basis, states.shape[1]))
    targets = target_scale * rng.standard_normal((n_basis, u_max.size))
    log_ell = pin_inactive(np.tile(np.log(ell_factor * std), (u_max.size, 1)), active, std)
    return RBFPolicy(centres, targets, log_ell, u_max, active=active)


def policy_input_mask(spec: ExperimentSpec, u_max: np.ndarray) -> np.ndarray | None:
    """The states each control of the RBF policy reads, ``(m, n)`` (``policy.input_groups``;
    ``None``: every control reads every state)."""
    groups = spec.policy.input_groups
    if not groups:
        return None
    mask = np.ones((np.asarray(u_max).size, len(spec.target)), dtype=bool)
    for g in groups:
        mask[g.controls] = False
        mask[np.ix_(g.controls, g.states)] = True
    return mask


def init_policy(spec: ExperimentSpec, states: np.ndarray, u_max: np.ndarray,
                rng: np.random.Generator) -> RBFPolicy | TrigInputPolicy:
    """A fresh random policy of ``spec.policy`` (:func:`init_rbf_policy`); with ``policy.inputs:
    trig`` its centres and length-scales live in the sin/cos features of ``states``."""
    p = spec.policy
    if p.inputs == "state":
        return init_rbf_policy(p.n_basis, states, u_max, rng, ell_factor=p.init_ell_factor,
                               active=policy_input_mask(spec, u_max))
    angles = angle_dims(spec)
    inner = init_rbf_policy(p.n_basis, TrigInputPolicy.features(states, angles), u_max, rng,
                            ell_factor=p.init_ell_factor)
    return TrigInputPolicy(inner, states.shape[1], angles)


def search_record(kind: str, res, predicted_cost: float, gp_fit_s: float | None, improve_s: float,
                  n_data: int | None, restarts: int | None = None, flat_warm_start: bool = False) -> PlanRecord:
    """The :class:`PlanRecord` of an L-BFGS policy search (:class:`OptimResult` ``res``, the
    winner of ``restarts`` further searches where there were any; ``flat_warm_start``: the
    previous policy was flat and a fresh one was searched instead, :func:`search_from_previous`)."""
    note = "flat warm start: searched from a fresh random policy; " if flat_warm_start else ""
    return PlanRecord(kind, gp_fit_s=gp_fit_s, improve_s=improve_s, n_data=n_data,
                      initial_cost=res.initial_cost, predicted_cost=float(predicted_cost),
                      iterations=res.iterations, evaluations=res.evaluations,
                      failed_evaluations=res.failed_evaluations, restarts=restarts, message=note + res.message)


def degenerate_kernel(policy: RBFPolicy | TrigInputPolicy, theta: np.ndarray) -> bool:
    """Whether RBF parameters ``theta`` make the policy's kernel matrix non-finite: a
    non-finite parameter, or length-scales whose squares overflow or underflow to zero."""
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        ell2 = np.exp(2.0 * np.asarray(theta[-policy.log_ell.size:], dtype=np.float64))
    return not (np.all(np.isfinite(theta)) and np.all(np.isfinite(ell2)) and np.all(ell2 > 0.0))


def optimise_policy(policy: RBFPolicy | TrigInputPolicy, objective, max_iter: int):
    """Minimise ``objective(policy) -> (J, dJ)`` over ``policy.get_params()`` (L-BFGS-B);
    leaves the best parameters in ``policy`` and returns the :class:`OptimResult`.  The policy's
    :meth:`~pirem.control.policies.RBFPolicy.fixed_params` stay where they are.  A step to
    parameters with a non-finite kernel matrix counts as a failed Cholesky (the optimiser
    backs off) instead of reaching the factorisation."""

    def fun(theta):
        if degenerate_kernel(policy, theta):
            raise np.linalg.LinAlgError("RBF policy kernel matrix is not finite (length-scales overflow)")
        policy.set_params(theta)
        return objective(policy)

    theta0 = policy.get_params()
    fixed = policy.fixed_params()
    bounds = None if fixed is None else [(v, v) if f else (None, None) for v, f in zip(theta0, fixed)]
    res = minimize_policy(fun, theta0, max_iter, bounds)
    policy.set_params(res.theta)
    return res


#: gradient norm at or below which a warm start is flat (L-BFGS-B's gtol: it does not move from there)
FLAT_GRADIENT = 1e-12


def search_from_previous(policy, theta: np.ndarray | None, objective, max_iter: int):
    """:func:`optimise_policy` warm-started from the previous iteration's ``theta`` (where it fits
    ``policy``, which holds fresh random parameters), unless that warm start is flat: L-BFGS-B
    made no iteration from it and its gradient vanishes there (every basis function away from the
    predicted beliefs), so it would be applied unchanged rollout after rollout.  Then the search
    runs from the fresh parameters.  Returns ``(OptimResult, flat)``; detecting flatness costs
    nothing beyond the first search's own evaluations."""
    fresh = policy.get_params()
    if theta is None or theta.size != fresh.size:
        return optimise_policy(policy, objective, max_iter), False
    policy.set_params(theta)
    res = optimise_policy(policy, objective, max_iter)
    if res.iterations > 0 or res.trace[0]["grad_norm"] > FLAT_GRADIENT:
        return res, False
    policy.set_params(fresh)
    return optimise_policy(policy, objective, max_iter), True


def best_search(warm, fresh: list, theta: np.ndarray | None, objective, max_iter: int, workers: int):
    """The warm-started search (:func:`search_from_previous` from ``theta``) and one search from
    each of the ``fresh`` random policies, in ``workers`` processes (the same result for any
    number); the lowest cost wins, the warm start on ties.  Returns ``(policy, OptimResult, flat)``
    with the winner's parameters set on its policy."""
    searches = [lambda: search_from_previous(warm, theta, objective, max_iter)]
    searches += [lambda p=p: (optimise_policy(p, objective, max_iter), False) for p in fresh]
    (res, flat), *others = run_searches(searches, workers)
    policy = warm
    for p, (other, _) in zip(fresh, others):
        if other.cost < res.cost:
            policy, res = p, other
    policy.set_params(res.theta)   # a worker's search left its parameters in the worker
    return policy, res, flat


class Pilco:
    """Algorithm 1: GP dynamics, moment-matching policy evaluation, L-BFGS policy search."""

    name = "pilco"
    learns = True

    def __init__(self, spec: ExperimentSpec, model: Model, u_max: np.ndarray):
        self.spec = spec
        self.model = model
        self.u_max = np.asarray(u_max, dtype=np.float64)
        self.angle_idx = angle_dims(spec)
        self.cost = saturating_cost(spec)
        self.theta: np.ndarray | None = None
        self.log_hyp: np.ndarray | None = None

    def restore(self, policy, gp_snapshot: dict | None) -> None:
        """Warm starts of a resumed run: the last stored policy and GP hyperparameters."""
        if isinstance(policy, (RBFPolicy, TrigInputPolicy)):
            self.theta = policy.get_params()
        if gp_snapshot is not None:
            self.log_hyp = np.asarray(gp_snapshot["log_hyp"], dtype=np.float64)

    def plan(self, iteration: int, history: list[Rollout], rng: np.random.Generator) -> Plan:
        spec = self.spec
        if len(history) < max(1, spec.stop.initial_random_rollouts):
            return Plan(policy=random_policy(spec, self.u_max, rng), policy_search_s=0.0)
        t0 = time.perf_counter()
        X, Y, data = training_set(history, "transition", contact_margin(spec), angle_idx=self.angle_idx,
                                  smoother=training_smoother(spec))
        gp = fit_dynamics_gp(spec, X, Y, rng, self.log_hyp, data["columns"])
        t_gp = time.perf_counter() - t0
        self.log_hyp = np.array(gp.log_hyp)
        states = np.concatenate([r.x for r in history])
        policy = init_policy(spec, states, self.u_max, rng)
        m0, s0 = start_distribution(spec)
        T = spec.horizon
        g = prepare_gp(gp, process_noise=spec.gp.noise == "process")

        def objective(pol):
            return expected_cost(pol, g, m0, s0, T, self.cost, self.angle_idx)

        fresh = [init_policy(spec, states, self.u_max, rng) for _ in range(spec.policy.restarts)]
        policy, res, flat = best_search(policy, fresh, self.theta, objective, spec.policy.max_iter,
                                        spec.policy.search_workers)
        self.theta = policy.get_params()
        elapsed = time.perf_counter() - t0
        mean, cov, J = predict_trajectory(policy, g, m0, s0, T, self.cost, self.angle_idx)
        return Plan(policy=policy, policy_search_s=elapsed, optimizer_trace=res.trace,
                    prediction=(mean, cov),
                    gp_snapshot=gp_snapshot(gp, data, X),
                    record=search_record("pilco", res, J, t_gp, elapsed - t_gp, X.shape[0],
                                         restarts=spec.policy.restarts or None, flat_warm_start=flat))
