"""Belief-space dynamics and cost for iLQR (PILCO-iLQR and PIREM-iLQR, thesis 2.6).

The iLQR "state" is the packed belief ``b = [mu, vech Sigma]`` (:func:`pirem.gaussian.pack`);
without the covariance neither variant converges (thesis 2.6).  The control is
deterministic, i.e. the state-control covariance is zero at prediction (thesis 2.6).

* :class:`GPBeliefDynamics` -- PILCO-iLQR: ``b' = F(b, u)`` by moment matching of the
  transition GP on ``[x, sin/cos(angles), u]`` (eqs. 2.20-2.22); analytic Jacobians: the
  tangents of the chained step (:mod:`pirem.belief`) w.r.t. ``[b, u]``.
* :class:`ResidualBeliefDynamics` -- PIREM-iLQR: belief over ``Delta x = x^r - x^a``,
  residual GP on ``xi = [x^a_t, u^a_t, Delta x, Delta u]`` predicting
  ``Delta x_{t+1} - Delta x_t`` (eqs. 2.58-2.62, 2.66), time-varying through the constant
  ``(x^a_t, u^a_t)``.  The iLQR control is the total nominal control
  ``w_t = u^a_t + Delta u_bar_t`` (so that the box ``|w| <= u_max`` is the control limit);
  closed-loop adds the approximate model's feedback, ``Delta u = K^a_t Delta x + w_t - u^a_t``,
  whose joint Gaussian with ``Delta x`` is formed exactly (:func:`superposed_input`).
* :class:`BeliefCost` -- expected saturating cost of the (real) state on trig
  features (eq. 2.50), plus ``variance_weight * sum_i v_i Sigma_ii`` (target zero, thesis
  2.6) and ``control_weight * |u|^2 / 2``; gradients analytic (chain rule through
  :func:`pirem.features.augment_moments` and :meth:`SaturatingCost.expected`), Hessians
  w.r.t. the belief by second differences of the batched analytic value, projected onto
  the positive semi-definite cone (Gauss-Newton-like; the variance and control terms have
  exact Hessians: zero and ``control_weight I``).

Beyond the thesis (spec switches, off by default): ``ilqr.belief_feedback`` propagates the
belief with the previous policy search's feedback on ``x - mu`` (``K_c``; the open-loop
covariance otherwise explodes at an unstable target and iLQR lets the mean fall),
``gp.residual_prior: model`` gives the residual GP the approximate model's linearisation as
prior mean, ``ilqr.belief_restarts`` restarts a stalled iLQR from perturbed controls
(:func:`belief_ilqr_restarts`).

Both dynamics are one chained step of the blocks of :mod:`pirem.belief` (no moment of their
own): forward passes evaluate all line-search candidates at once, the Jacobians of a whole
trajectory come from one batched pass with the unit tangents of ``[b, u]``;
a candidate whose covariance stops being positive definite is an infinite-cost candidate
(:func:`rowwise`), counted in the plan's record.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..belief import (Belief, gp_moments, gp_transition_input, next_state, packed_jacobian, residual_increment,
                      superposed_belief, unit_tangents)
from ..control.ilqr import ILQRResult, NonFiniteRolloutError, ilqr
from ..control.trig_cost import TrigSaturatingCost
from ..gaussian import belief_dim, pack, unpack, unpack_jacobian
from ..gp.moments import se_function_of
from .costs import saturating_cost

__all__ = [
    "rowwise",
    "BeliefCost",
    "GPBeliefDynamics",
    "ResidualBeliefDynamics",
    "superposed_input",
    "belief_ilqr",
    "belief_ilqr_restarts",
    "belief_cost_from_spec",
    "start_belief",
]


# ------------------------------------------------------------------ failing candidates
def rowwise(fn, *batched, failures: list | None = None):
    """``fn(*batched)`` on the whole batch; where a Cholesky fails (``LinAlgError``: some
    row's covariance is not positive definite) the rows are evaluated one by one and the
    failing rows return NaN, so that a line search rejects exactly those candidates.  Each
    failing row appends its message to ``failures``."""
    try:
        return fn(*batched)
    except np.linalg.LinAlgError:
        pass
    rows = []
    for i in range(np.shape(batched[0])[0]):
        try:
            rows.append(fn(*(b[i:i + 1] for b in batched)))
        except np.linalg.LinAlgError as e:
            rows.append(None)
            if failures is not None:
                failures.append(str(e))
    good = [r for r in rows if r is not None]
    if not good:
        raise np.linalg.LinAlgError("every candidate of the batch failed")
    failed = np.full(good[0].shape, np.nan)
    return np.concatenate([failed if r is None else r for r in rows])


# ------------------------------------------------------------------------------ cost
def _fd_hessian(fun, z: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """Hessian of a batched scalar ``fun(z (B,d)) -> (B,)`` at every row of ``z (T,d)`` by
    second differences (step ``eps max(1, |z_j|)``), all points in one call."""
    T, d = z.shape
    h = eps * np.maximum(1.0, np.abs(z))
    Ph = np.eye(d)[None] * h[:, :, None]
    iu, ju = np.triu_indices(d, 1)
    pts = [z[:, None, :], z[:, None, :] + Ph, z[:, None, :] - Ph,
           z[:, None, :] + Ph[:, iu] + Ph[:, ju], z[:, None, :] - Ph[:, iu] - Ph[:, ju]]
    sizes = np.cumsum([0] + [p.shape[1] for p in pts])
    allp = np.concatenate(pts, axis=1)
    vals = np.asarray(fun(allp.reshape(-1, d)), dtype=np.float64).reshape(T, -1)
    f0 = vals[:, 0]
    fp, fm, fpp, fmm = (vals[:, sizes[i]:sizes[i + 1]] for i in range(1, 5))
    H = np.empty((T, d, d))
    H[:, np.arange(d), np.arange(d)] = (fp - 2.0 * f0[:, None] + fm) / h**2
    if iu.size:
        off = (fpp - fp[:, iu] - fp[:, ju] + 2.0 * f0[:, None] - fm[:, iu] - fm[:, ju] + fmm) / (
            2.0 * h[:, iu] * h[:, ju])
        H[:, iu, ju] = off
        H[:, ju, iu] = off
    return H


class BeliefCost:
    """iLQR cost on packed beliefs ``b`` and controls ``u`` (thesis 2.6).

    ``l(b, u, t) = E[c(x_t)] + variance_weight * sum_i v_i Sigma_ii + control_weight |u|^2 / 2
    + proximal_weight |u - u_ref_t|^2 / 2`` (the last term a trust region around a reference
    plan ``u_ref (T, m)``, e.g. the previous one: not in the thesis)
    and ``l_f(b) = E[c(x_T)] + variance_weight * sum_i v_i Sigma_ii``, times ``final_weight``; with
    ``final_steps = k > 1`` the state terms of the running steps ``t > horizon - k`` weigh
    ``final_weight`` too (the last ``k`` states: the success test's window), where the real state is
    ``x_t ~ N(offset_t + mu, Sigma)`` (``offset = x^a`` for PIREM-iLQR: the moving target
    ``Delta x_{g,t} = x_g - x^a_t`` of eq. 2.67; ``None`` for PILCO-iLQR).
    """

    def __init__(self, sat: TrigSaturatingCost, n: int, variance_weight: float = 0.0,
                 variance_weights=None, control_weight: float = 0.0, offset=None,
                 final_weight: float = 1.0, hess_eps: float = 1e-4, psd_hessian: bool = True,
                 u_ref=None, proximal_weight: float = 0.0, final_steps: int = 1, horizon: int | None = None):
        self.sat = sat
        self.u_ref = None if u_ref is None or proximal_weight <= 0 else np.asarray(u_ref, dtype=np.float64)
        self.pw = float(proximal_weight) if self.u_ref is not None else 0.0
        self.n = n
        self.L = belief_dim(n)
        vw = np.ones(n) if variance_weights is None else np.asarray(variance_weights, float).reshape(n)
        self.var_diag = variance_weight * vw
        self.rw = float(control_weight)
        self.offset = None if offset is None else np.asarray(offset, dtype=np.float64)
        self.final_weight = float(final_weight)
        #: running steps t > horizon - final_steps weigh final_weight too (the last final_steps states)
        self._late = None if final_steps <= 1 or horizon is None else horizon - final_steps
        self.hess_eps = hess_eps
        self.psd_hessian = psd_hessian
        # gradient of sum_i v_i Sigma_ii w.r.t. b (Sigma_ii sits at the vech diagonal slots)
        r, c = np.tril_indices(n)
        self._var_grad = np.zeros(self.L)
        diag_slot = np.flatnonzero(r == c)
        self._var_grad[n + diag_slot] = self.var_diag[r[diag_slot]]
        self._dmdb, self._dsdb = unpack_jacobian(n)
        self.failures: list[str] = []

    def _offset(self, t):
        if self.offset is None:
            return 0.0
        return self.offset[np.asarray(t, dtype=int)]

    def _state_value(self, b, t):
        def value(b, off):
            m, s = unpack(b)
            return self.sat.expected(m + off, s)

        off = np.broadcast_to(self._offset(t), (b.shape[0], self.n))
        return rowwise(value, b, off, failures=self.failures) + b @ self._var_grad

    def _step_weight(self, t, rows: int) -> np.ndarray:
        """Weight of the state cost at running steps ``t``: ``final_weight`` in the final window."""
        if self._late is None:
            return np.ones(rows)
        t = np.broadcast_to(np.asarray(t, dtype=int), (rows,))
        return np.where(t > self._late, self.final_weight, 1.0)

    def _control_change(self, u, t) -> np.ndarray:
        """``u - u_ref_t`` of the trust-region term (zeros without one)."""
        if self.u_ref is None:
            return np.zeros_like(u)
        return u - self.u_ref[np.broadcast_to(np.asarray(t, dtype=int), (u.shape[0],))]

    def running(self, b, u, t) -> np.ndarray:
        b = np.atleast_2d(b)
        u = np.atleast_2d(u)
        du = self._control_change(u, t)
        return (self._step_weight(t, b.shape[0]) * self._state_value(b, t) + 0.5 * self.rw * np.sum(u * u, axis=1)
                + 0.5 * self.pw * np.sum(du * du, axis=1))

    def final(self, b) -> np.ndarray:
        b = np.atleast_2d(b)
        T = None if self.offset is None else np.full(b.shape[0], self.offset.shape[0] - 1)
        return self.final_weight * self._state_value(b, T)

    def _grad(self, b, t) -> np.ndarray:
        m, s = unpack(b)
        off = 0.0 if self.offset is None else self.offset[int(t)]
        _, dm, ds = self.sat.expected(m + off, s, derivatives=True)
        return dm @ self._dmdb + np.einsum("ij,ijk->k", ds, self._dsdb) + self._var_grad

    def _hess(self, b, t) -> np.ndarray:
        tt = None if t is None else np.repeat(np.asarray(t, dtype=int), 1 + 2 * self.L + self.L * (self.L - 1))

        def fun(z):
            m, s = unpack(z)
            return self.sat.expected(m + self._offset(tt), s)

        return _fd_hessian(fun, b, self.hess_eps)

    def running_derivatives(self, b, u, t):
        """``lx (T,L), lu (T,m), lxx (T,L,L), luu (T,m,m), lux (T,m,L)``."""
        b = np.atleast_2d(b)
        u = np.atleast_2d(u)
        T, m = u.shape
        t = np.asarray(t, dtype=int)
        w = self._step_weight(t, T)
        lx = w[:, None] * np.stack([self._grad(b[i], t[i]) for i in range(T)])
        lxx = w[:, None, None] * self._psd(self._hess(b, t if self.offset is not None else None))
        lu = self.rw * u + self.pw * self._control_change(u, t)
        luu = np.broadcast_to((self.rw + self.pw) * np.eye(m), (T, m, m)).copy()
        return lx, lu, lxx, luu, np.zeros((T, m, self.L))

    def _psd(self, H: np.ndarray) -> np.ndarray:
        """Symmetrise and, with ``psd_hessian``, clip negative eigenvalues to zero (a
        Gauss-Newton-like convexification of the saturating cost's curvature)."""
        H = 0.5 * (H + H.mT)
        if not self.psd_hessian:
            return H
        lam, U = np.linalg.eigh(H)
        return np.einsum("...ij,...j,...kj->...ik", U, np.maximum(lam, 0.0), U)

    def final_derivatives(self, b):
        """``(lx (L,), lxx (L,L))`` of the final cost."""
        b = np.asarray(b, dtype=np.float64).reshape(1, -1)
        tN = None if self.offset is None else self.offset.shape[0] - 1
        g = self._grad(b[0], 0 if tN is None else tN)
        H = self._psd(self._hess(b, None if tN is None else np.array([tN])))[0]
        return self.final_weight * g, self.final_weight * H


# -------------------------------------------------------------------------- dynamics
class _PackedDynamics:
    """``b' = F(b, u, t)`` on packed beliefs from one chained step ``_next(x, u, du, t)``
    (:mod:`pirem.belief`): the batched values and, with the unit tangents of ``[b, u]``,
    the Jacobians of a whole trajectory in one batched pass."""

    failures: list[str]

    def __call__(self, b, u, t=None) -> np.ndarray:
        """Batched ``b (B,L), u (B,m) [, t (B,)] -> b' (B,L)`` (eqs. 2.21-2.22); rows whose
        covariance fails to factorise come back as NaN (:func:`rowwise`)."""
        b = np.atleast_2d(b)
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        t = np.zeros(b.shape[0], dtype=int) if t is None else np.broadcast_to(np.asarray(t, dtype=int), b.shape[:1])
        return rowwise(self._step, b, u, t, failures=self.failures)

    def _step(self, b, u, t):
        x = self._next(Belief(*unpack(b)), u, None, t)
        return pack(x.m, x.s)

    def _jacobians(self, b, u, t):
        b = np.atleast_2d(np.asarray(b, dtype=np.float64))
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        x, du = unit_tangents(b, u.shape[1])
        b1, J = packed_jacobian(self._next(x, u, du, np.asarray(t, dtype=int).reshape(-1)))
        L = b.shape[1]   # contiguous blocks: products of strided views round differently downstream
        return b1, np.ascontiguousarray(J[:, :, :L]), np.ascontiguousarray(J[:, :, L:])

    def step_packed(self, b, u, t: int | None = None):
        """``(b', db'/db (L,L), db'/du (L,m))`` of one step (analytic, eqs. 2.21-2.22)."""
        b1, fx, fu = self._jacobians(b, u, [0 if t is None else int(t)])
        return b1[0], fx[0], fu[0]

    def derivatives(self, b, u, t=None):
        """Analytic Jacobians along a trajectory: ``fx (T,L,L)``, ``fu (T,L,m)``."""
        tt = np.arange(np.atleast_2d(b).shape[0]) if t is None else t
        return self._jacobians(b, u, tt)[1:]


class GPBeliefDynamics(_PackedDynamics):
    """PILCO-iLQR belief dynamics ``b' = F(b, u)`` with a deterministic control (thesis 2.6).

    The GP input is ``[x, sin/cos(x[angle_idx]), u]`` (full state kept, the columns of
    :func:`~pirem.algorithms.dataset.transition_dataset`), the target ``x_{t+1} - x_t``; ``u`` has zero covariance.
    With ``K_c (T,m,n)`` (``ilqr.belief_feedback``) the control is ``u + K_c[t] (x - mu)``
    instead: same mean, joint covariance ``[[S, S K^T], [K S, K S K^T]]`` (the feedback that
    will be executed), and the dynamics are time-varying: ``F(b, u, t)``.
    """

    def __init__(self, gp, n: int, angle_idx=(), K_c=None, process_noise: bool = True):
        self.gp = se_function_of(gp, process_noise=process_noise)
        self.n = n
        self.angle_idx = tuple(angle_idx)
        self.K_c = None if K_c is None else np.asarray(K_c, dtype=np.float64)
        self.failures: list[str] = []

    @property
    def time_varying(self) -> bool:
        return self.K_c is not None

    def _next(self, x: Belief, u, du, t) -> Belief:
        K = None if self.K_c is None else self.K_c[t]
        z = gp_transition_input(x, u, du, self.angle_idx, K)
        return next_state(x, gp_moments(self.gp, z).rows(slice(0, self.n)), self.gp.sn2, grouped=False)


def superposed_input(x_a, u_a, K_a, mu, Sigma, v, K_c=None):
    """Gaussian ``(mean (B,D), cov (B,D,D))`` of ``xi = [x^a, u^a, Delta x, Delta u]`` with
    ``Delta x ~ N(mu, Sigma)`` and ``Delta u = K_a Delta x + v`` (closed-loop superposition;
    ``K_a = None``: open-loop, ``Delta u = v`` deterministic), plus ``K_c (Delta x - mu)``
    where given (:func:`pirem.belief.superposed_belief`).  Batched: ``mu (B,n)``,
    ``Sigma (B,n,n)``, ``v (B,m)``, ``x_a (B,n)``, ``u_a (B,m)``, ``K_a (B,m,n)``."""
    mu = np.atleast_2d(mu)
    Bn, n = mu.shape
    v = np.atleast_2d(v)
    k = v.shape[1]

    def rows(K):
        return None if K is None else np.broadcast_to(K, (Bn, k, n))

    z = superposed_belief(np.broadcast_to(x_a, (Bn, n)), np.broadcast_to(u_a, (Bn, k)),
                          Belief(mu, np.asarray(Sigma, dtype=np.float64).reshape(Bn, n, n)), v, None, rows(K_a),
                          rows(K_c))
    return z.m, z.s


class ResidualBeliefDynamics(_PackedDynamics):
    """PIREM-iLQR belief dynamics over ``Delta x`` (eqs. 2.58-2.62, 2.66), time-varying.

    ``b_t = pack(mu_t, Sigma_t)`` of ``Delta x_t``; the iLQR control is the total nominal
    control ``w_t`` (``Delta u_bar_t = w_t - u^a_t``).  The GP input is
    :func:`superposed_input` at ``(x^a_t, u^a_t)``; ``Delta x_{t+1} = Delta x_t + y_t``:
    ``mu' = mu + M``, ``Sigma' = Sigma + S + C_dx + C_dx^T + diag(sn^2)`` with
    ``C_dx = cov[Delta x, y]`` the ``Delta x`` rows of the GP's ``C``.  With ``prior (T,n,n+m)``
    the GP models ``y - G_t [Delta x; Delta u]`` (a linear prior mean, e.g. the approximate
    model's linearisation ``G_t = [A_t - I, B_t]``), added exactly to the moments; with
    ``state_inputs`` the GP reads the real ``[x^a_t + Delta x, u^a_t + Delta u]`` instead
    (:func:`~pirem.belief.residual_increment`).  The deterministic inputs ``x^a, u^a`` are
    constants: only derivatives w.r.t. ``(mu, Sigma, w)`` are formed.
    """

    def __init__(self, gp, x_a, u_a, K_a=None, K_c=None, prior=None, process_noise: bool = True,
                 state_inputs: bool = False):
        self.gp = se_function_of(gp, process_noise=process_noise)
        self.x_a = np.asarray(x_a, dtype=np.float64)
        self.u_a = np.asarray(u_a, dtype=np.float64)
        self.K_a = None if K_a is None else np.asarray(K_a, dtype=np.float64)
        self.K_c = None if K_c is None else np.asarray(K_c, dtype=np.float64)
        self.prior = None if prior is None else np.asarray(prior, dtype=np.float64)
        if state_inputs and self.prior is None:
            raise ValueError("a residual GP on the real state needs the model's linear prior mean")
        self.state_inputs = bool(state_inputs)
        self.n = self.x_a.shape[1]
        self.m = self.u_a.shape[1]
        self._dx = slice(self.n + self.m, 2 * self.n + self.m)
        self.failures: list[str] = []

    def _next(self, x: Belief, w, dw, t) -> Belief:
        Ka = None if self.K_a is None else self.K_a[t]
        Kc = None if self.K_c is None else self.K_c[t]
        z = superposed_belief(self.x_a[t], self.u_a[t], x, w - self.u_a[t], dw, Ka, Kc)
        if self.prior is None:
            f = gp_moments(self.gp, z).rows(self._dx)
        else:                                          # linear prior mean G_t [dx; du]
            f = residual_increment(self.gp, z, self.x_a[t], self.u_a[t], self.prior[t], self.state_inputs)
        return next_state(x, f, self.gp.sn2, grouped=False)

    def __call__(self, b, w, t) -> np.ndarray:
        """Batched ``b (B,L), w (B,m), t (B,) -> b' (B,L)``; rows whose covariance fails to
        factorise come back as NaN (:func:`rowwise`)."""
        return super().__call__(b, w, np.asarray(t, dtype=int).reshape(-1))

    def derivatives(self, b, w, t):
        """Analytic Jacobians along a trajectory: ``fx (T,L,L)``, ``fu (T,L,m)``; the constant
        ``(x^a_t, u^a_t)`` not differentiated (thesis 2.6)."""
        return self._jacobians(b, w, t)[1:]


# ----------------------------------------------------------------------------- iLQR
@dataclass
class BeliefPlan:
    """Result of :func:`belief_ilqr`: the iLQR result and the unpacked belief trajectory."""

    result: ILQRResult
    mean: np.ndarray     # (T+1, n)
    cov: np.ndarray      # (T+1, n, n)
    restarts: int = 0
    warm_start_failed: bool = False
    failed_candidates: int = 0

    @property
    def K_mean(self) -> np.ndarray:
        """Feedback on the mean part of the belief, ``(T, m, n)``."""
        return self.result.K[:, :, :self.mean.shape[1]]


def belief_ilqr(dynamics, cost: BeliefCost, b0, u_init, u_max, ilqr_spec, time_varying: bool = False,
                alphas=None, max_iter: int | None = None, tol: float | None = None) -> BeliefPlan:
    """Control-limited iLQR (thesis 2.5) in belief space with analytic dynamics Jacobians."""
    if alphas is None:
        alphas = ilqr_spec.belief_alphas
    kw = {} if alphas is None else {"alphas": np.asarray(alphas, dtype=np.float64)}
    if max_iter is None:
        max_iter = ilqr_spec.belief_max_iter or ilqr_spec.max_iter
    if tol is None:
        tol = ilqr_spec.belief_tol or ilqr_spec.tol
    res = ilqr(dynamics, cost.running, cost.final, b0, u_init, u_min=-u_max, u_max=u_max,
               max_iter=max_iter, tol=tol, grad_tol=ilqr_spec.grad_tol,
               reg_init=ilqr_spec.reg_init, reg_factor=ilqr_spec.reg_factor,
               reg_min=ilqr_spec.reg_min, reg_max=ilqr_spec.reg_max,
               dynamics_derivatives=dynamics.derivatives,
               running_cost_derivatives=cost.running_derivatives,
               final_cost_derivatives=cost.final_derivatives, time_varying=time_varying, **kw)
    mean, cov = unpack(res.x)
    return BeliefPlan(res, mean, cov)


def belief_cost_from_spec(spec, offset=None, u_ref=None) -> BeliefCost:
    """The :class:`BeliefCost` of a spec with a saturating cost (``spec.cost``): trig
    features on ``angle_dims(spec)``, width/weights/variance and control weights, and the
    trust region ``ilqr.belief_proximal_weight`` around ``u_ref`` (none without one)."""
    c = spec.cost
    sat = saturating_cost(spec)
    return BeliefCost(sat, len(spec.target), c.variance_weight, c.variance_weights, c.control_weight, offset,
                      final_weight=c.final_weight, u_ref=u_ref, proximal_weight=spec.ilqr.belief_proximal_weight,
                      final_steps=c.final_steps, horizon=spec.horizon)


def start_belief(spec) -> np.ndarray:
    """Packed start belief ``pack(start.mean, diag(start.std^2))``."""
    std = np.asarray(spec.start.std_vector(), dtype=np.float64)
    return pack(np.asarray(spec.start.mean, dtype=np.float64), np.diag(std**2))


def belief_ilqr_restarts(dynamics, cost: BeliefCost, b0, u_init, u_max, ilqr_spec, rng,
                         stalled_ok: bool, time_varying: bool = False, fresh_u=None) -> BeliefPlan:
    """:func:`belief_ilqr` from ``u_init``; if it stalls (at most 2 iterations) and
    ``stalled_ok`` (the last real rollout failed), ``ilqr.belief_restarts`` further runs
    from ``clip(c + N(0, (u_max/2)^2))`` (drawn from ``rng``) with the centre ``c`` the
    warm start ``u_init`` or zero (``ilqr.belief_restart_centre``); the plan with the lowest
    predicted cost is returned, with ``restarts`` made.  A warm start ``u_init`` whose
    belief rollout is not finite falls back to ``fresh_u`` (``warm_start_failed``).
    ``failed_candidates``: line-search candidates rejected for an indefinite covariance."""
    cost.failures.clear()
    warm_failed = False
    try:
        best = belief_ilqr(dynamics, cost, b0, u_init, u_max, ilqr_spec, time_varying)
    except NonFiniteRolloutError:
        if fresh_u is None:
            raise
        warm_failed = True
        u_init = fresh_u
        best = belief_ilqr(dynamics, cost, b0, u_init, u_max, ilqr_spec, time_varying)
    restarts = 0
    if stalled_ok and best.result.iterations <= 2:
        centre = u_init if ilqr_spec.belief_restart_centre == "warm" else np.zeros(np.shape(u_init))
        for _ in range(ilqr_spec.belief_restarts):
            u0 = np.clip(centre + 0.5 * u_max * rng.standard_normal(np.shape(u_init)), -u_max, u_max)
            cand = belief_ilqr(dynamics, cost, b0, u0, u_max, ilqr_spec, time_varying)
            restarts += 1
            if cand.result.cost < best.result.cost:
                best = cand
    best.restarts = restarts
    best.warm_start_failed = warm_failed
    best.failed_candidates = len(dynamics.failures) + len(cost.failures)
    return best
