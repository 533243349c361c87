"""Control-limited iterative LQR (thesis section 2.5, eqs. 2.68-2.89).

Gauss-Newton DDP (second-order dynamics terms dropped, eq. 2.76) with the control
limits handled by the projected-Newton box QP of :mod:`pirem.control.boxqp`
(eq. 2.81), following Tassa, Mansard & Todorov (2014) and their ``iLQG.m``:

* backward pass (eqs. 2.76-2.79) with Levenberg-Marquardt regularisation
  ``Q_uu + lambda I`` and Tassa's multiplicative ``dlambda`` schedule;
* open-loop term ``k`` from the box QP warm-started at the previous iteration's ``k``;
  feedback rows of clamped controls set to zero, ``K_f = -H_ff^{-1} Q_ux,f`` with the
  box QP's Cholesky factor;
* forward pass (eq. 2.80) over all line-search parameters ``alpha`` at once (the batch
  axis is ``alpha``), controls clamped to the box, the candidate with the largest cost
  reduction accepted when actual / expected reduction > 0.

Callables are batched: ``dynamics(x (B,n), u (B,m)) -> (B,n)``,
``running_cost(x (B,n), u (B,m), t (B,) int) -> (B,)``, ``final_cost(x (B,n)) -> (B,)``.
Derivatives not supplied analytically are taken by batched central finite differences
(:func:`finite_difference_derivatives`, :func:`finite_difference_cost_derivatives`,
:func:`finite_difference_final_cost_derivatives`), each in a single batched call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky

from .boxqp import box_qp

__all__ = [
    "ILQROptions",
    "ILQRResult",
    "NonFiniteRolloutError",
    "ilqr",
    "rollout",
    "finite_difference_derivatives",
    "finite_difference_cost_derivatives",
    "finite_difference_final_cost_derivatives",
]

DEFAULT_ALPHAS = 10.0 ** np.linspace(0.0, -3.0, 11)


# ----------------------------------------------------------------------------------
# finite differences
# ----------------------------------------------------------------------------------
def _steps(z: np.ndarray, eps: float) -> np.ndarray:
    """Per-coordinate step ``eps * max(1, |z|)``."""
    return eps * np.maximum(1.0, np.abs(z))


def finite_difference_derivatives(dynamics: Callable, x, u, eps: float = 1e-6,
                                  time_varying: bool = False):
    """Jacobians ``f_x (T,n,n)``, ``f_u (T,n,m)`` of ``dynamics`` along ``(x, u)`` (eq. 2.76).

    Central differences with step ``eps * max(1, |z_j|)`` for every coordinate ``z_j``
    of ``z = [x, u]``; all ``T (n+m)`` perturbation pairs are evaluated in ONE call of
    ``dynamics`` with a batch of ``2 T (n+m)`` rows (``time_varying``: called as
    ``dynamics(x, u, t)`` with row ``t`` the time index of the perturbed step).
    """
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    T, n = x.shape
    m = u.shape[1]
    d = n + m
    z = np.concatenate([x, u], axis=1)                      # (T, d)
    h = _steps(z, eps)                                      # (T, d)
    pert = np.eye(d)[None] * h[:, :, None]                  # (T, d, d): row j perturbs dim j
    zz = np.stack([z[:, None, :] + pert, z[:, None, :] - pert])  # (2, T, d, d)
    zz = zz.reshape(-1, d)
    if time_varying:
        tt = np.tile(np.repeat(np.arange(T), d), 2)
        f = dynamics(zz[:, :n], zz[:, n:], tt)
    else:
        f = dynamics(zz[:, :n], zz[:, n:])
    f = np.asarray(f, dtype=np.float64).reshape(2, T, d, n)
    J = (f[0] - f[1]) / (2.0 * h[:, :, None])               # (T, d, n): dJ[t, j, i] = df_i/dz_j
    J = np.swapaxes(J, 1, 2)                                # (T, n, d)
    return J[:, :, :n].copy(), J[:, :, n:].copy()


def _fd_grad_hess(fun: Callable, z: np.ndarray, eps: float):
    """Gradient (central differences, step ``eps``) and Hessian (second differences,
    step ``eps**(2/3)``) of a batched scalar function ``fun(z (B,d)) -> (B,)`` at each row
    of ``z (T,d)``, using one batched call of ``1 + 4d + d(d-1)`` points per row."""
    T, d = z.shape
    hg = _steps(z, eps)                                     # gradient steps
    hh = _steps(z, eps ** (2.0 / 3.0))                      # Hessian steps
    eye = np.eye(d)
    Pg = eye[None] * hg[:, :, None]                         # (T, d, d)
    Ph = eye[None] * hh[:, :, None]
    iu, ju = np.triu_indices(d, 1)
    pts = [
        z[:, None, :],                                      # 1
        z[:, None, :] + Pg, z[:, None, :] - Pg,             # 2d  (gradient)
        z[:, None, :] + Ph, z[:, None, :] - Ph,             # 2d  (Hessian diagonal)
        z[:, None, :] + Ph[:, iu] + Ph[:, ju],              # d(d-1)/2
        z[:, None, :] - Ph[:, iu] - Ph[:, ju],              # d(d-1)/2
    ]
    sizes = [p.shape[1] for p in pts]
    allp = np.concatenate(pts, axis=1)                      # (T, P, d)
    P = allp.shape[1]
    vals = np.asarray(fun(allp.reshape(T * P, d)), dtype=np.float64).reshape(T, P)
    offs = np.cumsum([0] + sizes)
    f0 = vals[:, 0]
    fpg, fmg, fph, fmh, fpp, fmm = (vals[:, offs[i]:offs[i + 1]] for i in range(1, 7))
    grad = (fpg - fmg) / (2.0 * hg)
    hess = np.empty((T, d, d))
    diag = (fph - 2.0 * f0[:, None] + fmh) / hh**2
    hess[:, np.arange(d), np.arange(d)] = diag
    if iu.size:
        # f(z+hi+hj) - f(z+hi) - f(z+hj) + 2f(z) - f(z-hi) - f(z-hj) + f(z-hi-hj) = 2 hi hj Hij
        off = (fpp - fph[:, iu] - fph[:, ju] + 2.0 * f0[:, None] - fmh[:, iu] - fmh[:, ju] + fmm) / (
            2.0 * hh[:, iu] * hh[:, ju])
        hess[:, iu, ju] = off
        hess[:, ju, iu] = off
    return grad, hess


def finite_difference_cost_derivatives(running_cost: Callable, x, u, t, eps: float = 1e-6):
    """``l_x (T,n), l_u (T,m), l_xx (T,n,n), l_uu (T,m,m), l_ux (T,m,n)`` of the running
    cost along ``(x, u, t)`` (eq. 2.76) from one batched call of ``running_cost``:
    central differences for the gradient, second differences for the Hessian."""
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    t = np.asarray(t)
    T, n = x.shape
    m = u.shape[1]
    d = n + m
    z = np.concatenate([x, u], axis=1)
    P = 1 + 4 * d + d * (d - 1)
    tt = np.repeat(t, P)

    def fun(zz):
        return running_cost(zz[:, :n], zz[:, n:], tt)

    grad, hess = _fd_grad_hess(fun, z, eps)
    return (grad[:, :n], grad[:, n:], hess[:, :n, :n].copy(), hess[:, n:, n:].copy(),
            hess[:, n:, :n].copy())


def finite_difference_final_cost_derivatives(final_cost: Callable, x, eps: float = 1e-6):
    """``l_x (n,), l_xx (n,n)`` of the final cost at ``x (n,)`` from one batched call."""
    x = np.asarray(x, dtype=np.float64).reshape(1, -1)
    grad, hess = _fd_grad_hess(final_cost, x, eps)
    return grad[0], hess[0]


# ----------------------------------------------------------------------------------
# result
# ----------------------------------------------------------------------------------
class NonFiniteRolloutError(ValueError):
    """The rollout of the initial controls is not finite (state or cost)."""


@dataclass
class ILQRResult:
    """Result of :func:`ilqr`.

    ``x (T+1,n)``, ``u (T,m)`` is the final (accepted) trajectory and ``cost`` its total
    cost (eq. 2.69).  ``k (T,m)``, ``K (T,m,n)`` and ``free (T,m)`` (bool, the box QP's
    free controls; ``K`` rows of clamped controls are zero): after convergence, from one
    backward pass about the returned trajectory without regularisation (at ``reg_min``
    where ``Q_uu`` is not positive definite), so that a linear-quadratic problem returns
    its Riccati gains (eq. 2.78); otherwise from the last successful backward pass, about
    the trajectory the last accepted step started from (as in ``iLQG.m``).  ``trace`` holds one dict per
    iteration with keys ``iteration, cost, alpha, reg, expected_reduction,
    actual_reduction, grad_norm, accepted, time_s``.
    """

    x: np.ndarray
    u: np.ndarray
    k: np.ndarray
    K: np.ndarray
    cost: float
    iterations: int
    converged: bool
    message: str
    trace: list[dict] = field(default_factory=list)
    free: np.ndarray | None = None
    reg: float = 0.0


# ----------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------
def _bounds(v, m: int, default: float):
    if v is None:
        return np.full(m, default)
    b = np.broadcast_to(np.asarray(v, dtype=np.float64), (m,)).copy()
    if np.any(np.isnan(b)):
        raise ValueError("ilqr: control limits contain NaN")
    return b


def rollout(dynamics: Callable, running_cost: Callable, final_cost: Callable, x0, u,
            time_varying: bool = False):
    """Open-loop rollout ``x_{i+1} = f(x_i, u_i)`` (eq. 2.68) and its costs.

    Returns ``x (T+1,n)``, running costs ``(T,)`` and the final cost (float).
    ``time_varying``: ``dynamics(x, u, t)`` with ``t (B,)`` integer time indices.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    T = u.shape[0]
    x = np.empty((T + 1, x0.shape[0]))
    x[0] = x0
    for i in range(T):
        args = (x[i:i + 1], u[i:i + 1]) + ((np.array([i]),) if time_varying else ())
        x[i + 1] = np.asarray(dynamics(*args), dtype=np.float64).reshape(-1)
    c = np.asarray(running_cost(x[:-1], u, np.arange(T)), dtype=np.float64).reshape(T)
    cf = float(np.asarray(final_cost(x[-1:]), dtype=np.float64).reshape(-1)[0])
    return x, c, cf


def _forward_pass(dynamics, running_cost, final_cost, x, u, k, K, alphas, u_min, u_max,
                  time_varying=False):
    """Line-search rollouts for all ``alphas`` in one batch (eq. 2.80).

    ``u_hat_i = clamp(u_i + alpha k_i + K_i (x_hat_i - x_i))``; returns ``xs (A,T+1,n)``,
    ``us (A,T,m)`` and total costs ``(A,)``.
    """
    A = alphas.shape[0]
    T, m = u.shape
    n = x.shape[1]
    xs = np.empty((A, T + 1, n))
    us = np.empty((A, T, m))
    xs[:, 0] = x[0]
    with np.errstate(all="ignore"):
        for i in range(T):
            dx = xs[:, i] - x[i]
            ui = u[i] + alphas[:, None] * k[i] + dx @ K[i].T
            ui = np.minimum(np.maximum(ui, u_min), u_max)
            us[:, i] = ui
            args = (xs[:, i], ui) + ((np.full(A, i),) if time_varying else ())
            xs[:, i + 1] = np.asarray(dynamics(*args), dtype=np.float64).reshape(A, n)
        tt = np.tile(np.arange(T), A)
        c = np.asarray(running_cost(xs[:, :-1].reshape(A * T, n), us.reshape(A * T, m), tt),
                       dtype=np.float64).reshape(A, T).sum(axis=1)
        c = c + np.asarray(final_cost(xs[:, -1]), dtype=np.float64).reshape(A)
    return xs, us, c


def _backward_pass(fx, fu, lx, lu, lxx, luu, lux, Vx_N, Vxx_N, lam, u, u_min, u_max,
                   k_prev, limited):
    """Gauss-Newton backward pass (eqs. 2.76-2.79, 2.81) with ``Q_uu + lam I``.

    Returns ``(ok, k, K, free, dV)`` with ``dV = (sum k^T Q_u, sum 1/2 k^T Q_uu k)``.
    """
    T, n, m = fu.shape
    k = np.zeros((T, m))
    K = np.zeros((T, m, n))
    free = np.ones((T, m), dtype=bool)
    dV1 = 0.0
    dV2 = 0.0
    Vx = Vx_N
    Vxx = Vxx_N
    eye_m = np.eye(m)
    for i in range(T - 1, -1, -1):
        fxi = fx[i]
        fui = fu[i]
        Vxx_fx = Vxx @ fxi
        Vxx_fu = Vxx @ fui
        Qx = lx[i] + fxi.T @ Vx                            # eq. 2.76a
        Qu = lu[i] + fui.T @ Vx                            # eq. 2.76b
        Qxx = lxx[i] + fxi.T @ Vxx_fx                      # eq. 2.76c
        Qux = lux[i] + fui.T @ Vxx_fx                      # eq. 2.76d
        Quu = luu[i] + fui.T @ Vxx_fu                      # eq. 2.76e
        QuuF = Quu + lam * eye_m                           # Levenberg-Marquardt
        if limited:
            res = box_qp(QuuF, Qu, u_min - u[i], u_max - u[i], x0=k_prev[i])   # eq. 2.81
            if res.status < 1:
                return False, None, None, None, None
            k_i = res.x
            K_i = np.zeros((m, n))
            fr = res.free
            if fr.any():
                K_i[fr] = -cho_solve((res.chol, False), Qux[fr], check_finite=False)
            free[i] = fr
        else:
            try:
                R = cholesky(QuuF, lower=False, check_finite=False)
            except LinAlgError:
                return False, None, None, None, None
            if not np.all(np.isfinite(R)):
                return False, None, None, None, None
            kK = -cho_solve((R, False), np.column_stack([Qu, Qux]), check_finite=False)  # eq. 2.78
            k_i = kK[:, 0]
            K_i = kK[:, 1:]
        # value update with the k, K cross terms (Tassa; reduces to eq. 2.79 unconstrained)
        Quu_k = Quu @ k_i
        dV1 += float(k_i @ Qu)
        dV2 += 0.5 * float(k_i @ Quu_k)
        Vx = Qx + K_i.T @ Quu_k + K_i.T @ Qu + Qux.T @ k_i
        Vxx = Qxx + K_i.T @ Quu @ K_i + K_i.T @ Qux + Qux.T @ K_i
        Vxx = 0.5 * (Vxx + Vxx.T)
        k[i] = k_i
        K[i] = K_i
    return True, k, K, free, (dV1, dV2)


# ----------------------------------------------------------------------------------
# options and the regularisation schedule
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ILQROptions:
    """Options of :func:`ilqr` (the defaults follow Tassa's ``iLQG.m`` where it has them).

    ============  ===========  =====================================================
    option        default      meaning
    ============  ===========  =====================================================
    max_iter      100          iterations (backward pass + line search)
    tol           1e-7         stop when the accepted relative reduction dJ/|J| < tol
    grad_tol      1e-4         stop when mean_i max_j |k_ij| / (|u_ij| + 1) < grad_tol
                               and the regularisation is below 1e-5
    reg_init      1.0          initial Levenberg-Marquardt lambda on Q_uu
    reg_factor    1.6          factor f of the multiplicative lambda schedule
    reg_min       1e-6         lambda below it is set to 0 (on success), floor on failure
    reg_max       1e10         stop when lambda exceeds it
    alphas        1 .. 1e-3    line-search parameters, 11 log-spaced, one batch (eq. 2.80)
    fd_eps        1e-6         finite-difference step for derivatives not given
    ============  ===========  =====================================================
    """

    max_iter: int = 100
    tol: float = 1e-7
    grad_tol: float = 1e-4
    reg_init: float = 1.0
    reg_factor: float = 1.6
    reg_min: float = 1e-6
    reg_max: float = 1e10
    alphas: tuple[float, ...] = tuple(DEFAULT_ALPHAS)
    fd_eps: float = 1e-6


@dataclass
class _Regularisation:
    """Tassa's schedule: on success ``dl = min(dl / f, 1 / f)``, ``lambda *= dl`` (0 below
    ``reg_min``); on failure ``dl = max(dl f, f)``, ``lambda = max(lambda dl, reg_min)``."""

    lam: float
    options: ILQROptions
    dlam: float = 1.0

    def decrease(self) -> None:
        f = self.options.reg_factor
        self.dlam = min(self.dlam / f, 1.0 / f)
        self.lam = self.lam * self.dlam * (self.lam > self.options.reg_min)

    def increase(self) -> None:
        f = self.options.reg_factor
        self.dlam = max(self.dlam * f, f)
        self.lam = max(self.lam * self.dlam, self.options.reg_min)

    @property
    def exceeded(self) -> bool:
        return self.lam > self.options.reg_max


# ----------------------------------------------------------------------------------
# main
# ----------------------------------------------------------------------------------
def _checked_start(x0, u_init, u_min, u_max):
    """``x0 (n,)``, the clamped controls ``u (T,m)``, the box and whether it limits anything."""
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.ndim != 1:
        raise ValueError(f"ilqr: x0 must have shape (n,), got {x0.shape}")
    u = np.array(u_init, dtype=np.float64)
    if u.ndim == 1:
        u = u[:, None]
    if u.ndim != 2 or u.shape[0] < 1:
        raise ValueError(f"ilqr: u_init must have shape (T, m), got {np.shape(u_init)}")
    if not np.all(np.isfinite(x0)):
        raise ValueError("ilqr: x0 contains NaN or inf")
    if not np.all(np.isfinite(u)):
        raise ValueError("ilqr: u_init contains NaN or inf")
    m = u.shape[1]
    u_lo = _bounds(u_min, m, -np.inf)
    u_hi = _bounds(u_max, m, np.inf)
    if np.any(u_lo > u_hi):
        raise ValueError("ilqr: u_min exceeds u_max")
    limited = bool(np.any(np.isfinite(u_lo)) or np.any(np.isfinite(u_hi)))
    return x0, np.minimum(np.maximum(u, u_lo), u_hi), u_lo, u_hi, limited


@dataclass
class _Derivatives:
    """Dynamics and cost derivatives along a trajectory (eq. 2.76), analytic where given,
    else by batched central finite differences."""

    dynamics: Callable
    running_cost: Callable
    final_cost: Callable
    dynamics_derivatives: Callable | None
    running_cost_derivatives: Callable | None
    final_cost_derivatives: Callable | None
    fd_eps: float
    time_varying: bool

    def along(self, x, u, tgrid):
        xs, xN = x[:-1], x[-1]
        if self.dynamics_derivatives is not None:
            fx, fu = (self.dynamics_derivatives(xs, u, tgrid) if self.time_varying
                      else self.dynamics_derivatives(xs, u))
        else:
            fx, fu = finite_difference_derivatives(self.dynamics, xs, u, self.fd_eps, self.time_varying)
        if self.running_cost_derivatives is not None:
            lx, lu, lxx, luu, lux = self.running_cost_derivatives(xs, u, tgrid)
        else:
            lx, lu, lxx, luu, lux = finite_difference_cost_derivatives(self.running_cost, xs, u, tgrid, self.fd_eps)
        if self.final_cost_derivatives is not None:
            Vx_N, Vxx_N = self.final_cost_derivatives(xN)
        else:
            Vx_N, Vxx_N = finite_difference_final_cost_derivatives(self.final_cost, xN, self.fd_eps)
        d = tuple(np.asarray(a, dtype=np.float64) for a in (fx, fu, lx, lu, lxx, luu, lux, Vx_N, Vxx_N))
        return d[:-1] + (0.5 * (d[-1] + d[-1].T),)


def _regularised_backward_pass(derivs, reg: _Regularisation, u, u_lo, u_hi, k, limited):
    """The backward pass, raising ``lambda`` until ``Q_uu + lambda I`` is positive definite
    (or ``reg_max`` is exceeded: ``ok`` False)."""
    while True:
        ok, k_new, K_new, free_new, dV = _backward_pass(*derivs, reg.lam, u, u_lo, u_hi, k, limited)
        if ok:
            return True, k_new, K_new, free_new, dV
        reg.increase()
        if reg.exceeded:
            return False, None, None, None, None


def _line_search(dynamics, running_cost, final_cost, x, u, k, K, alphas, u_lo, u_hi, time_varying, cost, dV):
    """The batched forward pass (eq. 2.80) and its best candidate: ``(accepted, x, u, cost,
    alpha, expected reduction, actual reduction)``; accepted when actual / expected > 0."""
    xs_c, us_c, costs = _forward_pass(dynamics, running_cost, final_cost, x, u, k, K, alphas, u_lo, u_hi,
                                      time_varying)
    finite = np.isfinite(costs) & np.all(np.isfinite(xs_c), axis=(1, 2))
    dcosts = np.where(finite, cost - costs, -np.inf)
    w = int(np.argmax(dcosts))
    dcost = float(dcosts[w])
    alpha = float(alphas[w])
    expected = -alpha * (dV[0] + alpha * dV[1])
    if not np.isfinite(dcost):
        z = -1.0
    elif expected > 0:
        z = dcost / expected
    else:
        z = float(np.sign(dcost))
    return z > 0.0, xs_c[w], us_c[w], float(costs[w]), alpha, float(expected), dcost


def _trace_entry(it, cost, alpha, reg, expected, actual, grad_norm, accepted, t_start) -> dict:
    return dict(iteration=it, cost=cost, alpha=alpha, reg=reg, expected_reduction=expected,
                actual_reduction=actual, grad_norm=grad_norm, accepted=accepted,
                time_s=time.perf_counter() - t_start)


def _initial_rollout(dynamics, running_cost, final_cost, x0, u, time_varying):
    """The rollout of the start controls ``(x (T+1,n), cost)``; :class:`NonFiniteRolloutError`
    where a state or the cost is not finite."""
    T, n = u.shape[0], x0.shape[0]
    with np.errstate(all="ignore"):
        x, c, cf = rollout(dynamics, running_cost, final_cost, x0, u, time_varying)
    if x.shape != (T + 1, n):
        raise ValueError(f"ilqr: dynamics must return shape (B, {n})")
    bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
    if bad.size:
        raise NonFiniteRolloutError(f"ilqr: dynamics returned a non-finite state at step {bad[0]} "
                                    "of the initial rollout")
    cost = float(c.sum() + cf)
    if not np.isfinite(cost):
        raise NonFiniteRolloutError("ilqr: the cost of the initial rollout is not finite")
    return x, cost


def _unregularised_gains(derivs, reg_min, u, u_lo, u_hi, k, K, free, limited):
    """``(k, K, free)`` of one backward pass at ``lambda = 0`` (else ``reg_min``; else the
    given ones): a regularised pass's gains differ from the Riccati gains (eq. 2.78)."""
    for lam_final in (0.0, reg_min):
        ok, k_new, K_new, free_new, _ = _backward_pass(*derivs, lam_final, u, u_lo, u_hi, k, limited)
        if ok:
            return k_new, K_new, free_new
    return k, K, free


def _end_after_line_search(accepted: bool, dcost: float, old_cost: float, reg: _Regularisation,
                           stop, tol: float) -> tuple[bool, str] | None:
    """``(converged, message)`` when the iterations end after a line search, else ``None``:
    the relative reduction below ``tol``, ``lambda`` beyond ``reg_max`` after a rejected
    step, or the callback's ``True``."""
    if accepted and dcost < tol * abs(old_cost):
        return True, "relative cost change below tol"
    if not accepted and reg.exceeded:
        return False, "regularisation exceeded reg_max in the line search"
    if stop is True:
        return False, "stopped by callback"
    return None


def _gradient_norm(k: np.ndarray, u: np.ndarray) -> float:
    """``mean_i max_j |k_ij| / (|u_ij| + 1)``, the stopping measure of ``iLQG.m``."""
    return float(np.mean(np.max(np.abs(k) / (np.abs(u) + 1.0), axis=1)))


def ilqr(dynamics: Callable, running_cost: Callable, final_cost: Callable, x0, u_init, u_min=None, u_max=None,
         options: ILQROptions | None = None, *, dynamics_derivatives: Callable | None = None,
         running_cost_derivatives: Callable | None = None, final_cost_derivatives: Callable | None = None,
         callback: Callable | None = None, time_varying: bool = False, **overrides) -> ILQRResult:
    """Control-limited iLQR minimising ``J(x0, U)`` (eqs. 2.69-2.70) from ``u_init (T,m)``.

    ``dynamics``, ``running_cost``, ``final_cost``: batched callables (module docstring);
    ``x0 (n,)``; ``u_init (T,m)`` (clamped into the box); ``u_min``, ``u_max``: scalars or
    ``(m,)`` limits (``None``: unbounded).  ``options`` (:class:`ILQROptions`), with any of its
    fields overridden by keyword (``max_iter=...``, ``tol=...``).  Analytic derivatives, where
    given: ``dynamics_derivatives (x (T,n), u (T,m)[, t]) -> (fx, fu)``,
    ``running_cost_derivatives (x, u, t) -> (lx, lu, lxx, luu, lux)``,
    ``final_cost_derivatives x (n,) -> (lx, lxx)``.  ``callback`` gets each trace dict and
    stops the optimisation by returning ``True``.  ``time_varying``: ``dynamics(x, u, t (B,))``.

    Raises ``ValueError`` on NaN/inf inputs and :class:`NonFiniteRolloutError` on a non-finite
    initial rollout.
    """
    opt = replace(options or ILQROptions(), **overrides)
    x0, u, u_lo, u_hi, limited = _checked_start(x0, u_init, u_min, u_max)
    T, m = u.shape
    n = x0.shape[0]
    alphas = np.asarray(opt.alphas, dtype=np.float64).reshape(-1)
    tgrid = np.arange(T)
    x, cost = _initial_rollout(dynamics, running_cost, final_cost, x0, u, time_varying)
    source = _Derivatives(dynamics, running_cost, final_cost, dynamics_derivatives, running_cost_derivatives,
                          final_cost_derivatives, opt.fd_eps, time_varying)
    reg = _Regularisation(float(opt.reg_init), opt)
    k, K, free = np.zeros((T, m)), np.zeros((T, m, n)), np.ones((T, m), dtype=bool)
    trace: list[dict] = []
    converged, message, derivs, it = False, "maximum number of iterations reached", None, 0
    for it in range(1, opt.max_iter + 1):
        t_start = time.perf_counter()
        if derivs is None:                                 # only when the trajectory changed
            derivs = source.along(x, u, tgrid)
        ok, k_new, K_new, free_new, dV = _regularised_backward_pass(derivs, reg, u, u_lo, u_hi, k, limited)
        if not ok:
            message = "regularisation exceeded reg_max in the backward pass"
            nan = float("nan")
            trace.append(_trace_entry(it, cost, nan, reg.lam, nan, nan, nan, False, t_start))
            break
        k, K, free = k_new, K_new, free_new
        reg_used = reg.lam
        g_norm = _gradient_norm(k, u)
        if g_norm < opt.grad_tol and reg.lam < 1e-5:
            reg.decrease()
            trace.append(_trace_entry(it, cost, 0.0, reg_used, 0.0, 0.0, g_norm, False, t_start))
            converged, message = True, "gradient norm below grad_tol"
            if callback is not None:
                callback(trace[-1])
            break
        accepted, x_c, u_c, cost_c, alpha, expected, dcost = _line_search(
            dynamics, running_cost, final_cost, x, u, k, K, alphas, u_lo, u_hi, time_varying, cost, dV)
        old_cost = cost
        if accepted:
            reg.decrease()
            x, u, cost = x_c, u_c, cost_c
            derivs = None
        else:
            reg.increase()
        trace.append(_trace_entry(it, cost, alpha if accepted else 0.0, reg_used, expected,
                                  dcost if np.isfinite(dcost) else float("nan"), g_norm, bool(accepted), t_start))
        stop = callback(trace[-1]) if callback is not None else False
        end = _end_after_line_search(accepted, dcost, old_cost, reg, stop, opt.tol)
        if end is not None:
            converged, message = end
            break
    if converged:                                          # the executed policy's gains
        derivs = source.along(x, u, tgrid) if derivs is None else derivs
        k, K, free = _unregularised_gains(derivs, opt.reg_min, u, u_lo, u_hi, k, K, free, limited)
    return ILQRResult(x=x, u=u, k=k, K=K, cost=cost, iterations=it, converged=converged,
                      message=message, trace=trace, free=free, reg=reg.lam)
