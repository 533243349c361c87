"""Oracle tests of the projected-Newton box QP (thesis eqs. 2.81-2.89)."""

import itertools

import numpy as np
import pytest

from pirem.control.boxqp import BoxQPOptions, box_qp

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier


def random_spd(rng, n):
    M = rng.standard_normal((n, n))
    return M @ M.T + 0.1 * np.eye(n)


def brute_force(H, g, lower, upper):
    """Enumerate all 3^n active sets (free / at lower / at upper), solve the
    equality-constrained QP, keep feasible KKT points and return the best one."""
    n = len(g)
    best, best_val = None, np.inf
    for pattern in itertools.product((0, 1, 2), repeat=n):
        pattern = np.array(pattern)
        if np.any((pattern == 1) & ~np.isfinite(lower)) or np.any((pattern == 2) & ~np.isfinite(upper)):
            continue
        x = np.zeros(n)
        x[pattern == 1] = lower[pattern == 1]
        x[pattern == 2] = upper[pattern == 2]
        f = pattern == 0
        c = ~f
        if f.any():
            rhs = -(g[f] + H[np.ix_(f, c)] @ x[c])
            x[f] = np.linalg.solve(H[np.ix_(f, f)], rhs)
        if np.any(x < lower - 1e-10) or np.any(x > upper + 1e-10):
            continue
        grad = g + H @ x
        if np.any(grad[pattern == 1] < -1e-9) or np.any(grad[pattern == 2] > 1e-9):
            continue
        val = 0.5 * x @ H @ x + g @ x
        if val < best_val:
            best, best_val = x, val
    return best, best_val


def check_kkt(H, g, lower, upper, x, tol=1e-7):
    grad = g + H @ x
    assert np.all(x >= lower) and np.all(x <= upper)
    at_lo = np.isclose(x, lower, rtol=0, atol=1e-12)
    at_up = np.isclose(x, upper, rtol=0, atol=1e-12)
    interior = ~at_lo & ~at_up
    scale = 1.0 + np.abs(g).max()
    assert np.all(np.abs(grad[interior]) < tol * scale)
    assert np.all(grad[at_lo & ~at_up] > -tol * scale)
    assert np.all(grad[at_up & ~at_lo] < tol * scale)


def random_problem(rng, n, kind):
    H = random_spd(rng, n)
    g = 3.0 * rng.standard_normal(n)
    if kind == "unconstrained":
        lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    else:
        lower = -rng.uniform(0.05, 1.0, n)
        upper = rng.uniform(0.05, 1.0, n)
        if kind == "mixed":
            lower[rng.random(n) < 0.3] = -np.inf
            upper[rng.random(n) < 0.3] = np.inf
    return H, g, lower, upper


@pytest.mark.parametrize("n", range(1, 7))
@pytest.mark.parametrize("kind", ["box", "mixed", "unconstrained"])
def test_matches_brute_force(n, kind):
    rng = np.random.default_rng(1000 * n + len(kind))
    n_clamped_seen = 0
    for _ in range(15):
        H, g, lower, upper = random_problem(rng, n, kind)
        res = box_qp(H, g, lower, upper)
        assert res.status >= 3, res.message
        x_ref, v_ref = brute_force(H, g, lower, upper)
        np.testing.assert_allclose(res.x, x_ref, atol=1e-7)
        assert res.value <= v_ref + 1e-9 * (1 + abs(v_ref))
        check_kkt(H, g, lower, upper, res.x)
        # the returned factor is the upper Cholesky factor of H_ff for the returned mask
        f = res.free
        if f.any():
            R = res.chol
            np.testing.assert_allclose(R, np.triu(R))
            np.testing.assert_allclose(R.T @ R, H[np.ix_(f, f)], atol=1e-10)
        else:
            assert res.chol.shape == (0, 0)
        n_clamped_seen += int((~f).sum())
    if kind == "box":
        assert n_clamped_seen > 0  # the random problems do exercise clamping


def test_unconstrained_newton_point():
    rng = np.random.default_rng(3)
    H = random_spd(rng, 5)
    g = rng.standard_normal(5)
    res = box_qp(H, g, -np.inf, np.inf)
    assert res.status in (3, 4)
    assert res.free.all()
    np.testing.assert_allclose(res.x, np.linalg.solve(H, -g), atol=1e-10)
    assert res.factorizations == 1


def test_partly_clamped():
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    g = np.array([-10.0, 0.1])
    res = box_qp(H, g, [-1.0, -1.0], [1.0, 1.0])
    assert res.status >= 3
    assert res.x[0] == 1.0
    assert list(res.free) == [False, True]
    # free dim solves H_11 x_1 = -(g_1 + H_10 x_0)
    np.testing.assert_allclose(res.x[1], -(0.1 + 0.5) / 1.0, atol=1e-12)


def test_fully_clamped_status_5():
    H = np.eye(3)
    g = np.array([5.0, 5.0, -5.0])
    lower, upper = -np.ones(3), np.ones(3)
    res = box_qp(H, g, lower, upper)
    assert res.status == 5
    assert not res.free.any()
    np.testing.assert_array_equal(res.x, [-1.0, -1.0, 1.0])
    # starting there: detected in the first iteration
    res2 = box_qp(H, g, lower, upper, x0=[-1.0, -1.0, 1.0])
    assert res2.status == 5 and res2.iterations == 1


def test_warm_start_from_optimum():
    rng = np.random.default_rng(11)
    for _ in range(20):
        n = int(rng.integers(1, 7))
        H, g, lower, upper = random_problem(rng, n, "box")
        cold = box_qp(H, g, lower, upper)
        warm = box_qp(H, g, lower, upper, x0=cold.x)
        assert warm.iterations <= cold.iterations
        np.testing.assert_allclose(warm.x, cold.x, atol=1e-9)


def test_warm_start_is_clamped_into_box():
    res = box_qp(np.eye(2), np.zeros(2), [-1, -1], [1, 1], x0=[10.0, -10.0], max_iter=1)
    assert np.all(np.abs(res.x) <= 1.0)


def test_not_positive_definite_status_minus_1():
    H = np.diag([1.0, -1.0])
    res = box_qp(H, np.ones(2), -np.inf, np.inf)
    assert res.status == -1
    assert "positive definite" in res.message


def test_max_iterations_status_1():
    rng = np.random.default_rng(5)
    H = random_spd(rng, 6)
    g = 10.0 * rng.standard_normal(6)
    res = box_qp(H, g, -0.1 * np.ones(6), 0.1 * np.ones(6), max_iter=1)
    assert res.status == 1 and res.iterations == 1


def test_bad_bounds():
    with pytest.raises(ValueError):
        box_qp(np.eye(1), np.zeros(1), [1.0], [0.0])


def test_line_search_backtracks_to_the_armijo_step_of_the_newton_direction():
    """Unconstrained, the Newton step d = -H^{-1} g from 0 gives f(0) - f(a d) = a L (1 - a/2)
    with L = -g^T d, so the Armijo ratio is 1 - a/2: with armijo 0.6 the full step fails and
    a = step_dec = 0.6 (ratio 0.7) is taken; with min_step 0.7 the line search fails."""
    rng = np.random.default_rng(8)
    H = random_spd(rng, 4)
    g = rng.standard_normal(4)
    newton = -np.linalg.solve(H, g)
    res = box_qp(H, g, -np.inf, np.inf, x0=np.zeros(4), max_iter=1, armijo=0.6, step_dec=0.6)
    assert res.status == 1
    np.testing.assert_allclose(res.x, 0.6 * newton, rtol=1e-10, atol=1e-12)
    failed = box_qp(H, g, -np.inf, np.inf, x0=np.zeros(4), options=BoxQPOptions(armijo=0.6, min_step=0.7))
    assert failed.status == 2 and not failed.converged
    np.testing.assert_array_equal(failed.x, np.zeros(4))


def test_options_and_their_keyword_overrides_agree():
    rng = np.random.default_rng(9)
    H = random_spd(rng, 5)
    g = 5.0 * rng.standard_normal(5)
    a = box_qp(H, g, -0.3, 0.3, options=BoxQPOptions(max_iter=2, step_dec=0.5))
    b = box_qp(H, g, -0.3, 0.3, options=BoxQPOptions(max_iter=7), max_iter=2, step_dec=0.5)
    assert a.iterations == b.iterations == 2
    np.testing.assert_array_equal(a.x, b.x)
    with pytest.raises(TypeError):
        box_qp(H, g, -0.3, 0.3, max_iters=2)
