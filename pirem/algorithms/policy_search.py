"""PILCO/PIREM policy evaluation and improvement (thesis 2.2.2-2.2.5, 2.4).

The expected long-term cost ``J(theta) = sum_{t=1..T} E[c(x_t)]`` (eq. 2.15) is computed
by moment matching (eqs. 2.21-2.35) through the squashed RBF policy (eqs. 2.40-2.47),
the sin/cos features of the angles and the GP; its gradient ``dJ/dtheta`` follows the
forward chain rule through the belief steps (eqs. 2.36-2.39).

Implementation: *tangent propagation* (forward mode) through the one belief chain of
:mod:`pirem.belief`.  Every Gaussian of a step carries its derivative w.r.t. all ``K`` raw
policy parameters as a trailing axis (``dm (1,n,K)``, ``ds (1,n,n,K)``); each block (policy,
trig features, GP, cost) pushes them through its local Jacobians.  The gradient w.r.t. the raw parameters
``(centres, alpha, log_ell)`` (``alpha = (K + sigma_pi^2 I)^{-1} t``, eq. 2.41) is chained
once per evaluation to the flat parameters of :class:`~pirem.control.policies.RBFPolicy`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import minimize

from ..belief import (Belief, expected_cost as expected_state_cost, gp_moments, next_state, policy_step_input,
                      residual_increment, residual_input, trig_features)
from ..control.policies import RBFPolicy, TrigInputPolicy
from ..control.squash import squash, squash_slope
from ..control.trig_cost import TrigSaturatingCost
from ..gp.moments import SEFunction, se_function_of

__all__ = [
    "prepare_gp",
    "expected_cost",
    "predict_trajectory",
    "ResidualTask",
    "minimize_policy",
    "OptimResult",
    "PolicySearchError",
    "deterministic_cost_and_grad",
]


def prepare_gp(gp, process_noise: bool = True) -> SEFunction:
    """The arrays of ``gp`` that every belief step reads, with its pair matrices
    (:func:`~pirem.gp.moments.se_function_of`; ``process_noise=False``: the GP's noise is
    measurement noise and is not added per step); pass them instead of ``gp`` to
    :func:`expected_cost` to form them once for many evaluations."""
    return se_function_of(gp, pair_matrices=True, process_noise=process_noise)


@dataclass
class ResidualTask:
    """PIREM's residual prediction (eqs. 2.61-2.67): the nominal approximate-model
    trajectory ``x_a (T+1,n)``, ``u_a (T,m)`` and the pre-squash nominal policy
    values ``p_a (T,m)`` (``u_a = u_max sigma(p_a)``).  The GP input is
    ``[x_a, u_a, dx, du]`` (column order of :func:`~pirem.algorithms.dataset.residual_dataset`)
    and the control is ``u = u_max sigma(p_a + pi~_r(dx))``, ``du = u - u_a``.
    ``proximal_weight`` ``w`` adds ``w/2 |E[u_t] - u_a,t|^2`` per step to ``J``: a trust region
    around the nominal controls (``policy.residual_proximal_weight``, not in the thesis).
    ``prior (T,n,n+m)``: the GP's linear prior mean ``G_t [dx; du]`` (``gp.residual_prior:
    model``); ``state_inputs``: the GP reads the real ``[x_a + dx, u_a + du]``
    (``gp.residual_inputs: state``)."""

    x_a: np.ndarray
    u_a: np.ndarray
    p_a: np.ndarray
    proximal_weight: float = 0.0
    prior: np.ndarray | None = None
    state_inputs: bool = False

    def __post_init__(self):
        if self.state_inputs and self.prior is None:
            raise ValueError("a residual GP on the real state needs the model's linear prior mean")

    def increment(self, g: SEFunction, z: Belief, t: int):
        """Moments of ``dx_{t+1} - dx_t`` from the GP input ``z = [x_a, u_a, dx, du]``
        (:func:`~pirem.belief.residual_input`), ``C`` over the rows ``dx``."""
        if self.prior is None:
            n, m = self.x_a.shape[1], self.u_a.shape[1]
            return gp_moments(g, z, np.arange(n + m, 2 * n + m))
        return residual_increment(g, z, self.x_a[t][None], self.u_a[t][None], self.prior[t][None], self.state_inputs)


def _start(m0, s0, K: int, gradient: bool) -> Belief:
    """The start belief with zero tangents w.r.t. the ``K`` raw policy parameters."""
    n = m0.size
    tangents = (np.zeros((1, n, K)), np.zeros((1, n, n, K))) if gradient else ()
    return Belief(np.asarray(m0, float).copy()[None], np.asarray(s0, float).copy()[None], *tangents)


def _state_cost(sat, y: Belief):
    """``E[c]`` of one Gaussian and its tangent row (``None`` without tangents)."""
    c, dc = expected_state_cost(sat, y)
    return c[0], None if dc is None else dc[0]


def _rollout(policy: RBFPolicy | TrigInputPolicy, gp, m0, s0, horizon, cost: TrigSaturatingCost, angle_idx=(),
             residual: ResidualTask | None = None, gradient=True, keep=False):
    """Forward pass of the belief (and its tangents) through the chain of :mod:`pirem.belief`;
    returns ``J``, ``dJ/dtheta_raw``, and optionally the trajectory of the predicted
    (real-state) Gaussians."""
    if isinstance(policy, TrigInputPolicy) and (residual is not None or policy.angle_idx != tuple(angle_idx)):
        raise ValueError("a policy on sin/cos reads the GP's angles (PILCO's transition task), "
                         f"got angles {tuple(angle_idx)} and residual={residual is not None}")
    g = prepare_gp(gp)
    n = m0.size
    x = _start(m0, s0, policy.n_raw, gradient)
    J, dJ = 0.0, np.zeros(policy.n_raw)
    offset = np.zeros((horizon + 1, n)) if residual is None else residual.x_a
    rows = np.arange(n)
    means, covs = [offset[0] + x.m[0]], [x.s[0].copy()]
    for t in range(horizon):
        if residual is None:
            z, y = policy_step_input(policy, x, angle_idx)
            if t > 0:  # cost of x_t from the shared sin/cos moments
                c, dc = _state_cost(cost.sat, y)
                J += c
                if gradient:
                    dJ += dc
        else:
            z, u = residual_input(policy, x, residual.x_a[t], residual.u_a[t], residual.p_a[t])
            if residual.proximal_weight:
                du = u.M[0] - residual.u_a[t]
                J += 0.5 * residual.proximal_weight * float(du @ du)
                if gradient:
                    dJ += residual.proximal_weight * (du @ u.dM[0])
        x = next_state(x, gp_moments(g, z, rows) if residual is None else residual.increment(g, z, t), g.sn2)
        real = Belief(offset[t + 1] + x.m if residual is not None else x.m, x.s, x.dm, x.ds)
        if residual is not None or t == horizon - 1:
            # the Gaussian of the real state (eq. 2.50)
            c, dc = _state_cost(cost.sat, trig_features(real, cost.angle_idx))
            w = cost.final_weight if t == horizon - 1 else 1.0
            J += w * c
            if gradient:
                dJ += w * dc
        if keep:
            means.append(real.m[0])
            covs.append(x.s[0].copy())
    out = {"J": float(J), "dJ_raw": dJ}
    if keep:
        out["mean"] = np.array(means)
        out["cov"] = np.array(covs)
    return out


def expected_cost(policy, gp, m0, s0, horizon, cost, angle_idx=(), residual=None, gradient=True):
    """``J = sum_{t=1..T} w_t E[c(x_t)]`` (eq. 2.15; ``w_T = cost.final_weight``, else 1) and, with ``gradient``, ``dJ/dtheta`` w.r.t.
    ``policy.get_params()`` (eqs. 2.36-2.39).  ``residual``: PIREM's residual task."""
    out = _rollout(policy, gp, np.asarray(m0, float), np.asarray(s0, float), horizon, cost,
                   angle_idx, residual, gradient)
    if not gradient:
        return out["J"]
    dJ = out["dJ_raw"]
    if not np.all(np.isfinite(dJ)):  # a numerical failure: reported, not chained
        return out["J"], np.full(policy.get_params().size, np.nan)
    return out["J"], policy.raw_to_flat(dJ)


def predict_trajectory(policy, gp, m0, s0, horizon, cost, angle_idx=(), residual=None):
    """Predicted Gaussians of the real state ``(mean (T+1,n), cov (T+1,n,n))`` and ``J``."""
    out = _rollout(policy, gp, np.asarray(m0, float), np.asarray(s0, float), horizon, cost,
                   angle_idx, residual, gradient=False, keep=True)
    return out["mean"], out["cov"], out["J"]


# ============================================================================ optimiser
class PolicySearchError(RuntimeError):
    """Policy search could not evaluate its objective (first evaluation or most of them failed)."""


@dataclass
class OptimResult:
    theta: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    evaluations: int
    message: str
    failed_evaluations: int = 0
    failures: list[str] = field(default_factory=list)
    trace: list[dict] = field(default_factory=list)


def minimize_policy(fun: Callable[[np.ndarray], tuple[float, np.ndarray]], theta0, max_iter: int,
                    bounds=None) -> OptimResult:
    """L-BFGS-B on ``fun(theta) -> (J, dJ)`` with a per-iteration trace
    ``{iteration, cost, grad_norm, time_s}``; returns the best parameters seen.

    Only genuine numerical failures of an evaluation are tolerated: a Cholesky that fails
    (``LinAlgError``) or a non-finite cost or gradient.  They are counted (and their first
    messages kept in ``failures``); the optimiser sees a large cost with zero gradient and
    backs off.  If the first evaluation fails, or at least half of all evaluations do,
    :class:`PolicySearchError` is raised.  Any other exception propagates.
    """
    t0 = time.perf_counter()
    best = {"J": np.inf, "theta": np.array(theta0, float)}
    last = {}
    trace: list[dict] = []
    count = [0]
    failures: list[str] = []

    def failed(th, why: str):
        failures.append(why)
        if count[0] == 1:
            raise PolicySearchError(f"policy search: the first evaluation of the expected cost failed ({why})")
        return 1e10, np.zeros_like(th)

    def f(th):
        count[0] += 1
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
                J, g = fun(th)
        except np.linalg.LinAlgError as e:
            return failed(th, f"LinAlgError: {e}")
        if not np.isfinite(J) or not np.all(np.isfinite(g)):
            return failed(th, "non-finite cost or gradient")
        if J < best["J"]:
            best.update(J=J, theta=th.copy())
        last.update(J=J, g=g)
        return J, g

    J0, g0 = f(np.asarray(theta0, float))
    trace.append({"iteration": 0, "cost": float(J0), "grad_norm": float(np.linalg.norm(g0)),
                  "time_s": time.perf_counter() - t0})

    def cb(xk):
        trace.append({"iteration": len(trace), "cost": float(last.get("J", np.nan)),
                      "grad_norm": float(np.linalg.norm(last.get("g", np.zeros(1)))),
                      "time_s": time.perf_counter() - t0})

    res = minimize(f, np.asarray(theta0, float), jac=True, method="L-BFGS-B", bounds=bounds, callback=cb,
                   options={"maxiter": int(max_iter), "maxfun": int(2 * max_iter + 10), "ftol": 1e-13, "gtol": 1e-12})
    if 2 * len(failures) >= count[0]:
        raise PolicySearchError(f"policy search: {len(failures)} of {count[0]} evaluations of the expected cost "
                                f"failed (first: {failures[0]})")
    return OptimResult(theta=best["theta"], cost=float(best["J"]), initial_cost=float(J0),
                       iterations=int(res.nit), evaluations=count[0], message=str(res.message),
                       failed_evaluations=len(failures), failures=failures[:5], trace=trace)


# ============================================================================ deterministic (approximate model)
def _fd_jacobians(model, X, U, eps=1e-5):
    """Central finite-difference Jacobians ``F_x (B,n,n)``, ``F_u (B,n,m)`` in one batched call."""
    B, n = X.shape
    k = U.shape[1]
    Z = np.concatenate([X, U], axis=1)
    E = np.eye(n + k) * eps
    Zp = (Z[:, None, :] + E[None]).reshape(-1, n + k)
    Zm = (Z[:, None, :] - E[None]).reshape(-1, n + k)
    Zall = np.concatenate([Z, Zp, Zm])
    out = model.step(Zall[:, :n], Zall[:, n:])
    x1 = out[:B]
    p = out[B: B + B * (n + k)].reshape(B, n + k, n)
    mneg = out[B + B * (n + k):].reshape(B, n + k, n)
    Jz = np.swapaxes((p - mneg) / (2 * eps), 1, 2)  # (B,n,n+k)
    return x1, Jz[:, :, :n], Jz[:, :, n:]


def deterministic_cost_and_grad(policy: RBFPolicy, model, X0, horizon, cost: TrigSaturatingCost, gradient=True,
                                keep=False):
    """Mean over start states ``X0 (B,n)`` of ``sum_{t=1..T} w_t c(x_t)`` (``w_T = cost.final_weight``) for the deterministic
    closed loop ``x_{t+1} = f(x_t, pi(x_t))`` of the approximate model, and its gradient
    w.r.t. ``policy.get_params()`` by forward tangents through the model's
    finite-difference Jacobians (PIREM's init, Algorithm 2)."""
    (N, n), mu, K = policy.centres.shape, policy.control_dim, policy.n_raw
    oa, ol = N * n, N * n + mu * N
    X = np.array(X0, float)
    B = X.shape[0]
    dX = np.zeros((B, n, K))
    J, dJ = 0.0, np.zeros(K)
    xs, us, ps = [X.copy()], [], []
    for t in range(horizon):
        d = X[:, None, :] - policy.centres[None]  # (B,N,n)
        kx = np.exp(-0.5 * np.einsum("bid,ad->bai", d * d, policy.lam))  # (B,mu,N)
        ak = kx * policy.alpha[None]  # (B,mu,N)
        p = ak.sum(2)  # (B,mu)
        lam_d = d[:, None, :, :] * policy.lam[None, :, None, :]  # (B,mu,N,n)
        u = squash(p, policy.u_max)
        if keep:
            us.append(u)
            ps.append(p)
        if gradient:
            dpdx = -np.einsum("bai,baid->bad", ak, lam_d)  # (B,mu,n)
            dpth = np.zeros((B, mu, K))
            dpth[:, :, :oa] = np.einsum("bai,baid->baid", ak, lam_d).reshape(B, mu, oa)
            for e in range(mu):
                dpth[:, e, oa + e * N: oa + (e + 1) * N] = kx[:, e]
                dpth[:, e, ol + e * n: ol + (e + 1) * n] = np.einsum("bi,bid->bd", ak[:, e], d * lam_d[:, e])
            dU = squash_slope(p, policy.u_max)[:, :, None] * (np.einsum("bad,bdk->bak", dpdx, dX) + dpth)
            X1, Fx, Fu = _fd_jacobians(model, X, u)
            dX = np.einsum("bij,bjk->bik", Fx, dX) + np.einsum("bij,bjk->bik", Fu, dU)
        else:
            X1 = model.step(X, u)
        X = X1
        w = cost.final_weight if t == horizon - 1 else 1.0
        if gradient:
            c, gx = cost.gradient(X)
            dJ += w * np.einsum("bd,bdk->k", gx, dX) / B
        else:
            c = cost(X)
        J += w * float(np.mean(c))
        if keep:
            xs.append(X.copy())
    out = {"J": J}
    if gradient:
        out["grad"] = policy.raw_to_flat(dJ)
    if keep:
        out["x"] = np.stack(xs, axis=1)  # (B,T+1,n)
        out["u"] = np.stack(us, axis=1)
        out["p"] = np.stack(ps, axis=1)
    return out
