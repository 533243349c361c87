"""Tangent propagation of the policy search with two controls, and the scalar squashing
path, against central finite differences; the policy search's failure accounting."""
import numpy as np
import pytest

from pirem.algorithms.policy_search import (PolicySearchError, ResidualTask, expected_cost, minimize_policy)
from pirem.control.squash import squash_slope, squash_with_gain
from pirem.control.trig_cost import TrigSaturatingCost
from pirem.gp import ExactGP

from .oracles import fd_m, fd_s, random_cov, rel_err
from .reference import random_rbf_policy


def _two_control_problem(seed=7, N=20):
    """A 3-state, 2-control transition GP on ``[x, sin x_2, cos x_2, u]`` and an RBF policy."""
    rng = np.random.default_rng(seed)
    X = rng.normal(0, 1, (N, 3))
    U = rng.uniform(-2, 2, (N, 2))
    Xin = np.column_stack([X, np.sin(X[:, 2]), np.cos(X[:, 2]), U])
    Y = np.column_stack([0.3 * U[:, 0] - 0.1 * X[:, 1], 0.2 * U[:, 1] * np.cos(X[:, 2]), 0.1 * X[:, 0]])
    Y = Y + 0.01 * rng.standard_normal(Y.shape)
    lh = np.tile(np.r_[np.log([1.5, 1.5, 2.0, 1.0, 1.0, 2.0, 2.0]), np.log(0.6), np.log(0.05)], (3, 1))
    gp = ExactGP.from_log_hyp(Xin, Y, lh)
    pol = random_rbf_policy(4, np.zeros(3), np.ones(3), [2.0, 1.5], rng)
    cost = TrigSaturatingCost([0.0, 0.0, np.pi], [0.5, 0.1, 1.0], 1.0, (2,))
    return gp, pol, cost


def _fd_gradient(pol, J_of, h=1e-5):
    th = pol.get_params()
    fd = np.empty_like(th)
    for i in range(th.size):
        e = np.zeros_like(th)
        e[i] = h
        pol.set_params(th + e)
        a = J_of()
        pol.set_params(th - e)
        b = J_of()
        fd[i] = (a - b) / (2 * h)
    pol.set_params(th)
    return fd


def test_two_control_policy_gradient_matches_central_differences():
    gp, pol, cost = _two_control_problem()
    m0, s0 = np.array([0.1, 0.0, 0.2]), np.diag([0.05, 0.05, 0.05])
    T = 4
    J, g = expected_cost(pol, gp, m0, s0, T, cost, (2,))
    fd = _fd_gradient(pol, lambda: expected_cost(pol, gp, m0, s0, T, cost, (2,), gradient=False))
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) <= 1e-5


def test_two_control_residual_gradient_matches_central_differences():
    """PIREM's residual task: GP input ``[x_a, u_a, dx, du]``, pre-squash superposition."""
    rng = np.random.default_rng(8)
    n, k, T, N = 2, 2, 3, 25
    X = rng.normal(0, 0.5, (N, 2 * n + 2 * k))
    Y = 0.1 * np.column_stack([np.sin(X[:, 4]) + X[:, 2], X[:, 5] - X[:, 3]])
    lh = np.tile(np.r_[np.full(2 * n + 2 * k, np.log(1.5)), np.log(0.3), np.log(0.02)], (n, 1))
    gp = ExactGP.from_log_hyp(X, Y, lh)
    pol = random_rbf_policy(3, np.zeros(n), 0.3 * np.ones(n), [2.0, 3.0], rng)
    task = ResidualTask(x_a=rng.normal(0, 0.3, (T + 1, n)), u_a=rng.uniform(-1, 1, (T, k)),
                        p_a=rng.uniform(-0.5, 0.5, (T, k)))
    cost = TrigSaturatingCost([0.0, 0.0], [1.0, 1.0], 1.0, ())
    m0, s0 = np.array([0.05, -0.05]), np.diag([0.01, 0.02])
    J, g = expected_cost(pol, gp, m0, s0, T, cost, residual=task)
    fd = _fd_gradient(pol, lambda: expected_cost(pol, gp, m0, s0, T, cost, residual=task, gradient=False))
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) <= 1e-5


@pytest.mark.parametrize("D", [1, 2])
def test_squash_with_gain_derivatives(D):
    """The scalar fast path (D = 1) and the vector path against central differences."""
    rng = np.random.default_rng(30 + D)
    m = rng.normal(size=D)
    s = random_cov(rng, D, 0.6)
    scale = rng.uniform(0.5, 3.0, size=D)
    M, S, g, d, dgdm, dgds = squash_with_gain(m, s, scale, derivatives=True)
    x = rng.multivariate_normal(m, s, size=200_000)                     # g = E[du/dx] by Monte Carlo
    slope = squash_slope(x, scale)
    assert np.all(np.abs(slope.mean(0) - g) <= 5 * slope.std(0) / np.sqrt(x.shape[0]))
    for i, (name, dm, ds) in enumerate([("M", d.dMdm, d.dMds), ("S", d.dSdm, d.dSds), ("g", dgdm, dgds)]):
        idx = (0, 1, 2)[i]
        assert rel_err(dm, fd_m(lambda mm: squash_with_gain(mm, s, scale)[idx], m)) < 1e-6, name
        assert rel_err(ds, fd_s(lambda ss: squash_with_gain(m, ss, scale)[idx], s)) < 1e-6, name


def test_minimize_policy_counts_numerical_failures_and_lets_others_through():
    """A Cholesky failure is counted; a programming error is not swallowed."""
    calls = {"n": 0}

    def fun(th):
        calls["n"] += 1
        if calls["n"] == 3:
            raise np.linalg.LinAlgError("Matrix is not positive definite")
        return float(np.sum((th - 1.0) ** 2)), 2.0 * (th - 1.0)

    res = minimize_policy(fun, np.zeros(3), max_iter=20)
    assert res.failed_evaluations == 1 and "LinAlgError" in res.failures[0]
    np.testing.assert_allclose(res.theta, 1.0, atol=1e-6)

    def broken(th):
        raise ValueError("shapes (3,) and (4,) not aligned")

    with pytest.raises(ValueError, match="not aligned"):
        minimize_policy(broken, np.zeros(3), max_iter=5)


def test_minimize_policy_fails_when_the_first_evaluation_or_most_fail():
    def nan_first(th):
        return float("nan"), np.zeros_like(th)

    with pytest.raises(PolicySearchError, match="first evaluation"):
        minimize_policy(nan_first, np.zeros(2), max_iter=5)
    calls = {"n": 0}

    def mostly_failing(th):
        calls["n"] += 1
        if calls["n"] > 1:
            raise np.linalg.LinAlgError("not positive definite")
        return 1.0, np.ones_like(th)

    with pytest.raises(PolicySearchError, match="evaluations of the expected cost failed"):
        minimize_policy(mostly_failing, np.zeros(2), max_iter=10)


def test_final_weight_scales_the_final_expected_cost_and_its_gradient():
    """``cost.final_weight = F``: J grows by (F - 1) E[c(x_T)] of the predicted final state,
    and the gradient still matches central differences."""
    from pirem.algorithms.policy_search import predict_trajectory

    gp, pol, cost = _two_control_problem()
    heavy = TrigSaturatingCost([0.0, 0.0, np.pi], [0.5, 0.1, 1.0], 1.0, (2,), final_weight=5.0)
    m0, s0 = np.array([0.1, 0.0, 0.2]), np.diag([0.05, 0.05, 0.05])
    T = 4
    J1, _ = expected_cost(pol, gp, m0, s0, T, cost, (2,))
    J5, g5 = expected_cost(pol, gp, m0, s0, T, heavy, (2,))
    mean, cov, _ = predict_trajectory(pol, gp, m0, s0, T, cost, (2,))
    final = float(cost.expected(mean[-1], cov[-1]))
    assert J5 - J1 == pytest.approx(4.0 * final, rel=1e-9)
    fd = _fd_gradient(pol, lambda: expected_cost(pol, gp, m0, s0, T, heavy, (2,), gradient=False))
    assert np.linalg.norm(g5 - fd) / np.linalg.norm(fd) <= 1e-5
