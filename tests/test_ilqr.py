"""Oracle tests of control-limited iLQR (thesis section 2.5)."""

import numpy as np
import pytest

from pirem.control.ilqr import (
    finite_difference_cost_derivatives,
    finite_difference_derivatives,
    finite_difference_final_cost_derivatives,
    ilqr,
)
from pirem.systems.pendulum import Pendulum

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier


# ----------------------------------------------------------------------------- LQ
def make_lq(seed=0, n=4, m=2, T=15):
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    M = rng.standard_normal((n, n))
    Q = M @ M.T / n + 0.1 * np.eye(n)
    R = np.diag(rng.uniform(0.5, 2.0, m))
    N = 0.05 * rng.standard_normal((n, m))          # cross term x^T N u
    Mf = rng.standard_normal((n, n))
    Qf = Mf @ Mf.T + np.eye(n)
    x0 = rng.standard_normal(n)
    u0 = rng.standard_normal((T, m))
    return A, B, Q, R, N, Qf, x0, u0


def riccati(A, B, Q, R, N, Qf, T):
    """Finite-horizon discrete Riccati recursion; u_t = K_t x_t."""
    P = Qf
    Ks = []
    for _ in range(T):
        S = R + B.T @ P @ B
        K = -np.linalg.solve(S, B.T @ P @ A + N.T)
        P = Q + A.T @ P @ A + (A.T @ P @ B + N) @ K
        P = 0.5 * (P + P.T)
        Ks.append(K)
    return np.array(Ks[::-1])


def lq_callables(A, B, Q, R, N, Qf):
    def dyn(x, u):
        return x @ A.T + u @ B.T

    def rc(x, u, t):
        return (0.5 * np.einsum("bi,ij,bj->b", x, Q, x) + 0.5 * np.einsum("bi,ij,bj->b", u, R, u)
                + np.einsum("bi,ij,bj->b", x, N, u))

    def fc(x):
        return 0.5 * np.einsum("bi,ij,bj->b", x, Qf, x)

    def dyn_d(x, u):
        T = x.shape[0]
        return np.broadcast_to(A, (T,) + A.shape).copy(), np.broadcast_to(B, (T,) + B.shape).copy()

    def rc_d(x, u, t):
        T = x.shape[0]
        tile = lambda M: np.broadcast_to(M, (T,) + M.shape).copy()
        return x @ Q + u @ N.T, u @ R + x @ N, tile(Q), tile(R), tile(N.T)

    def fc_d(x):
        return Qf @ x, Qf.copy()

    return dyn, rc, fc, dyn_d, rc_d, fc_d


@pytest.mark.parametrize("analytic", [True, False])
def test_lq_one_iteration_reproduces_riccati(analytic):
    A, B, Q, R, N, Qf, x0, u0 = make_lq()
    T = u0.shape[0]
    dyn, rc, fc, dyn_d, rc_d, fc_d = lq_callables(A, B, Q, R, N, Qf)
    K_ref = riccati(A, B, Q, R, N, Qf, T)
    x_ref = np.empty((T + 1, len(x0)))
    u_ref = np.empty_like(u0)
    x_ref[0] = x0
    for t in range(T):
        u_ref[t] = K_ref[t] @ x_ref[t]
        x_ref[t + 1] = A @ x_ref[t] + B @ u_ref[t]
    kw = dict(dynamics_derivatives=dyn_d, running_cost_derivatives=rc_d,
              final_cost_derivatives=fc_d) if analytic else {}
    res = ilqr(dyn, rc, fc, x0, u0, max_iter=1, reg_init=0.0, **kw)
    tol = 1e-8 if analytic else 1e-5
    assert res.iterations == 1
    assert res.trace[0]["accepted"] and res.trace[0]["alpha"] == 1.0
    scale = 1 + np.abs(K_ref).max()
    np.testing.assert_allclose(res.K, K_ref, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(res.u, u_ref, atol=tol * (1 + np.abs(u_ref).max()), rtol=0)
    np.testing.assert_allclose(res.x, x_ref, atol=tol * (1 + np.abs(x_ref).max()), rtol=0)
    # k is the step from the initial controls to the optimum along the initial trajectory
    x_init = np.empty_like(x_ref)
    x_init[0] = x0
    for t in range(T):
        x_init[t + 1] = A @ x_init[t] + B @ u0[t]
    k_ref = u_ref[0] - u0[0]
    np.testing.assert_allclose(res.k[0], k_ref, atol=tol * (1 + np.abs(k_ref).max()), rtol=0)
    # the expected reduction of the quadratic model is exact
    tr = res.trace[0]
    np.testing.assert_allclose(tr["actual_reduction"], tr["expected_reduction"], rtol=1e-6)


@pytest.mark.parametrize("box", [None, 100.0])
def test_lq_converges_from_default_regularisation(box):
    """From the default lambda = 1 the last backward pass is still regularised; the
    returned gains must nevertheless be the Riccati gains (closed-loop execution uses them)."""
    A, B, Q, R, N, Qf, x0, u0 = make_lq(seed=1)
    dyn, rc, fc, dyn_d, rc_d, fc_d = lq_callables(A, B, Q, R, N, Qf)
    K_ref = riccati(A, B, Q, R, N, Qf, u0.shape[0])
    limits = {} if box is None else dict(u_min=-box, u_max=box)     # box QP path, nothing clamped
    res = ilqr(dyn, rc, fc, x0, u0, dynamics_derivatives=dyn_d,
               running_cost_derivatives=rc_d, final_cost_derivatives=fc_d, **limits)
    assert res.converged
    assert res.message.startswith("relative cost change")
    assert res.trace[-1]["reg"] > 1e-4                  # the loop ended regularised
    np.testing.assert_allclose(res.K, K_ref, atol=1e-6 * np.abs(K_ref).max(), rtol=0)
    np.testing.assert_allclose(res.k, 0.0, atol=1e-4)   # the returned trajectory is (nearly) the optimum
    # optimal closed-loop trajectory and cost
    x = x0.copy()
    u_ref = []
    cost_ref = 0.0
    for t in range(u0.shape[0]):
        u_ref.append(K_ref[t] @ x)
        cost_ref += rc(x[None], u_ref[-1][None], None)[0]
        x = A @ x + B @ u_ref[-1]
    cost_ref += fc(x[None])[0]
    np.testing.assert_allclose(res.u, np.array(u_ref), atol=1e-3)
    assert cost_ref <= res.cost <= cost_ref * (1 + 1e-6)
    regs = [tr["reg"] for tr in res.trace]
    assert regs[0] == 1.0 and all(b < a for a, b in zip(regs, regs[1:]))


# ----------------------------------------------------------------------------- pendulum
TARGET = np.array([0.0, np.pi])
Qrun = np.diag([0.01, 0.1])
Qfin = np.diag([10.0, 100.0])
R_U = 0.01


def pend_rc(x, u, t):
    e = x - TARGET
    return 0.5 * np.einsum("bi,ij,bj->b", e, Qrun, e) + 0.5 * R_U * u[:, 0] ** 2


def pend_fc(x):
    e = x - TARGET
    return 0.5 * np.einsum("bi,ij,bj->b", e, Qfin, e)


def test_pendulum_swing_up_converges_within_limits():
    p = Pendulum(friction=0.1, dt=0.1)
    T = 40
    res = ilqr(p.step, pend_rc, pend_fc, np.zeros(2), np.zeros((T, 1)), u_min=-5.0, u_max=5.0)
    assert res.converged, res.message
    assert abs(res.x[-1, 1] - np.pi) < 0.05
    assert np.all(np.abs(res.u) <= 5.0)
    # returned trajectory is the rollout of the returned controls, cost consistent
    x = np.zeros((T + 1, 2))
    for t in range(T):
        x[t + 1] = p.step(x[t:t + 1], res.u[t:t + 1])[0]
    np.testing.assert_allclose(res.x, x, atol=1e-12)
    cost = pend_rc(x[:-1], res.u, np.arange(T)).sum() + pend_fc(x[-1:])[0]
    np.testing.assert_allclose(res.cost, cost, rtol=1e-12)
    costs = [tr["cost"] for tr in res.trace]
    assert all(b <= a + 1e-12 for a, b in zip(costs, costs[1:]))     # monotone
    keys = {"iteration", "cost", "alpha", "reg", "expected_reduction", "actual_reduction",
            "grad_norm", "accepted", "time_s"}
    assert keys <= set(res.trace[0])
    assert res.iterations == len(res.trace)


def test_pendulum_tight_limit_clamps_and_zeroes_feedback():
    p = Pendulum(friction=0.1, dt=0.1)
    T = 40
    lim = 2.5
    res = ilqr(p.step, pend_rc, pend_fc, np.zeros(2), np.zeros((T, 1)), u_min=-lim, u_max=lim)
    assert np.all(np.abs(res.u) <= lim)
    assert (~res.free).any(), "tight limit should clamp some controls"
    assert np.all(res.K[~res.free] == 0.0)
    assert np.any(res.K[res.free] != 0.0)
    assert np.isclose(np.abs(res.u).max(), lim)
    # with friction 0.1 the swing-up is still feasible at 2.5 N m
    assert res.converged, res.message
    assert abs(res.x[-1, 1] - np.pi) < 0.05


def test_batched_calls():
    """FD Jacobians use one call of batch 2T(n+m); the line search one batch of len(alphas)."""
    p = Pendulum(friction=0.1, dt=0.1)
    T, n, m = 10, 2, 1
    sizes = []

    def dyn(x, u):
        sizes.append(x.shape[0])
        return p.step(x, u)

    ilqr(dyn, pend_rc, pend_fc, np.zeros(2), np.zeros((T, 1)), u_min=-5, u_max=5, max_iter=1)
    assert sizes.count(2 * T * (n + m)) == 1
    assert sizes.count(11) == T
    assert sizes.count(1) == T  # initial rollout


# ----------------------------------------------------------------------------- FD
def pendulum_rk4_jacobian(p, x, u):
    """Hand-derived Jacobian of the pendulum's RK4 step: propagate the variational
    equation through every RK4 stage and substep."""
    I = p.mass * p.length**2 / 3.0
    h = p.dt / p.substeps

    def f(z, uu):
        return np.array([(uu - p.friction * z[0] - p.mass * p.gravity * p.length * np.sin(z[1]) / 2) / I, z[0]])

    def fz(z):
        return np.array([[-p.friction / I, -p.mass * p.gravity * p.length * np.cos(z[1]) / (2 * I)],
                         [1.0, 0.0]])

    fu = np.array([[1.0 / I], [0.0]])
    z = np.array(x, float)
    J = np.hstack([np.eye(2), np.zeros((2, 1))])     # d z / d [x0, u]
    Ju = np.array([[0.0, 0.0, 1.0]])                  # d u / d [x0, u]
    for _ in range(p.substeps):
        k1 = f(z, u); d1 = fz(z) @ J + fu @ Ju
        z2 = z + 0.5 * h * k1; k2 = f(z2, u); d2 = fz(z2) @ (J + 0.5 * h * d1) + fu @ Ju
        z3 = z + 0.5 * h * k2; k3 = f(z3, u); d3 = fz(z3) @ (J + 0.5 * h * d2) + fu @ Ju
        z4 = z + h * k3; k4 = f(z4, u); d4 = fz(z4) @ (J + h * d3) + fu @ Ju
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        J = J + h / 6 * (d1 + 2 * d2 + 2 * d3 + d4)
    return J[:, :2], J[:, 2:]


def test_fd_dynamics_matches_pendulum_analytic():
    p = Pendulum(friction=0.7, dt=0.1)
    rng = np.random.default_rng(2)
    x = rng.uniform(-3, 3, (7, 2))
    u = rng.uniform(-5, 5, (7, 1))
    fx, fu = finite_difference_derivatives(p.step, x, u)
    assert fx.shape == (7, 2, 2) and fu.shape == (7, 2, 1)
    for t in range(7):
        ax, au = pendulum_rk4_jacobian(p, x[t], u[t, 0])
        np.testing.assert_allclose(fx[t], ax, atol=1e-7)
        np.testing.assert_allclose(fu[t], au, atol=1e-7)


def test_fd_dynamics_matches_linear_system():
    A, B, *_ = make_lq(seed=4)
    rng = np.random.default_rng(0)
    x = rng.standard_normal((5, A.shape[0]))
    u = rng.standard_normal((5, B.shape[1]))
    fx, fu = finite_difference_derivatives(lambda x, u: x @ A.T + u @ B.T, x, u)
    np.testing.assert_allclose(fx, np.broadcast_to(A, fx.shape), atol=1e-8)
    np.testing.assert_allclose(fu, np.broadcast_to(B, fu.shape), atol=1e-8)


def test_fd_cost_derivatives_match_analytic():
    A, B, Q, R, N, Qf, _, _ = make_lq(seed=5)
    _, rc, fc, _, rc_d, fc_d = lq_callables(A, B, Q, R, N, Qf)
    rng = np.random.default_rng(1)
    x = rng.standard_normal((6, A.shape[0]))
    u = rng.standard_normal((6, B.shape[1]))
    t = np.arange(6)
    for got, ref in zip(finite_difference_cost_derivatives(rc, x, u, t), rc_d(x, u, t)):
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, atol=1e-6)
    for got, ref in zip(finite_difference_final_cost_derivatives(fc, x[0]), fc_d(x[0])):
        np.testing.assert_allclose(got, ref, atol=1e-6)

    # a non-quadratic, time-dependent cost
    def sat(x, u, t):
        return 1 - np.exp(-0.5 * np.sum(x**2, 1) * (1 + 0.1 * t)) + np.sin(u[:, 0]) * x[:, 0]

    x2 = rng.standard_normal((3, 2))
    u2 = rng.standard_normal((3, 1))
    lx, lu, lxx, luu, lux = finite_difference_cost_derivatives(sat, x2, u2, np.arange(3))
    for i in range(3):
        a = 1 + 0.1 * i
        e = np.exp(-0.5 * a * x2[i] @ x2[i])
        gx = a * x2[i] * e + np.array([np.sin(u2[i, 0]), 0.0])
        hxx = a * e * (np.eye(2) - a * np.outer(x2[i], x2[i]))
        np.testing.assert_allclose(lx[i], gx, atol=1e-7)
        np.testing.assert_allclose(lu[i], [np.cos(u2[i, 0]) * x2[i, 0]], atol=1e-7)
        np.testing.assert_allclose(lxx[i], hxx, atol=1e-6)
        np.testing.assert_allclose(luu[i], [[-np.sin(u2[i, 0]) * x2[i, 0]]], atol=1e-6)
        np.testing.assert_allclose(lux[i], [[np.cos(u2[i, 0]), 0.0]], atol=1e-6)


# ----------------------------------------------------------------------------- validation
def test_nan_inputs_raise():
    p = Pendulum(friction=0.1, dt=0.1)
    with pytest.raises(ValueError, match="x0"):
        ilqr(p.step, pend_rc, pend_fc, np.array([np.nan, 0.0]), np.zeros((5, 1)))
    u = np.zeros((5, 1))
    u[2] = np.nan
    with pytest.raises(ValueError, match="u_init"):
        ilqr(p.step, pend_rc, pend_fc, np.zeros(2), u)

    def bad_dyn(x, u):
        y = p.step(x, u)
        y[:, 0] = np.where(np.abs(y[:, 1]) >= 0.0, np.nan, y[:, 0])
        return y

    with pytest.raises(ValueError, match="initial rollout"):
        ilqr(bad_dyn, pend_rc, pend_fc, np.zeros(2), np.ones((5, 1)))
