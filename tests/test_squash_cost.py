"""Tests for pirem.control.squash and pirem.control.cost (Monte Carlo + finite differences)."""

from pathlib import Path

import numpy as np
import pytest

from pirem.algorithms.costs import saturating_cost
from pirem.control.cost import QuadraticCost, SaturatingCost
from pirem.control.squash import squash, squash_moments
from pirem.control.trig_cost import TrigSaturatingCost
from pirem.spec import SpecError, parse_spec, spec_data

from .oracles import N_MC, fd_m, fd_s, mc_check, random_cov, rel_err  # noqa: F401

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- squash (eq. 2.40)


def test_squash_deterministic_range():
    x = np.linspace(-10, 10, 1001)
    u = squash(x, 2.0)
    assert np.all(np.abs(u) <= 2.0 + 1e-12)
    assert np.isclose(u.max(), 2.0, atol=1e-4)


@pytest.mark.parametrize("D", [1, 3])
def test_squash_moments_monte_carlo(D):
    rng = np.random.default_rng(D)
    m = rng.normal(size=D)
    s = random_cov(rng, D, 0.7)
    scale = rng.uniform(0.5, 3.0, size=D)
    M, S, C = squash_moments(m, s, scale)
    x = rng.multivariate_normal(m, s, size=N_MC)
    mc_check(x, squash(x, scale), M, S, C)


def test_squash_moments_derivatives():
    rng = np.random.default_rng(7)
    D = 3
    m = rng.normal(size=D)
    s = random_cov(rng, D, 0.6)
    scale = np.array([1.0, 2.5, 0.7])
    _, _, _, d = squash_moments(m, s, scale, derivatives=True)
    for i, name in enumerate("MSC"):
        num_m = fd_m(lambda mm: squash_moments(mm, s, scale)[i], m)
        num_s = fd_s(lambda ss: squash_moments(m, ss, scale)[i], s)
        assert rel_err(getattr(d, f"d{name}dm"), num_m) < 1e-6, name
        assert rel_err(getattr(d, f"d{name}ds"), num_s) < 1e-6, name
    # symmetrised convention
    np.testing.assert_allclose(d.dSds, np.swapaxes(d.dSds, -1, -2))


# ---------------------------------------------------------------- saturating cost (eq. 2.50)


def _sat(rng, n, singular=False):
    z = rng.normal(size=n)
    A = rng.normal(size=(n, n))
    W = A @ A.T / n + 0.3 * np.eye(n)
    if singular:
        W = np.diag(np.r_[np.ones(n - 1) * 2.0, 0.0])
    return SaturatingCost(z, W)


@pytest.mark.parametrize("singular", [False, True])
def test_saturating_expected_monte_carlo(singular):
    rng = np.random.default_rng(11 + singular)
    n = 3
    cost = _sat(rng, n, singular)
    m = cost.target + rng.normal(size=n) * 0.7
    s = random_cov(rng, n, 0.6)
    x = rng.multivariate_normal(m, s, size=N_MC)
    c = cost(x)
    assert c.shape == (N_MC,)
    se = c.std() / np.sqrt(N_MC)
    assert abs(c.mean() - cost.expected(m, s)) < 5 * se
    c2 = (c - c.mean()) ** 2
    assert abs(c2.mean() - cost.variance(m, s)) < 5 * c2.std() / np.sqrt(N_MC)


@pytest.mark.parametrize("singular", [False, True])
def test_saturating_derivatives(singular):
    rng = np.random.default_rng(3)
    n = 3
    cost = _sat(rng, n, singular)
    m = cost.target + rng.normal(size=n) * 0.5
    s = random_cov(rng, n, 0.5)
    for fun in (cost.expected, cost.variance):
        v, dm, ds = fun(m, s, derivatives=True)
        assert np.isclose(v, fun(m, s))
        assert rel_err(dm, fd_m(lambda mm: fun(mm, s), m)) < 1e-6
        assert rel_err(ds, fd_s(lambda ss: fun(m, ss), s)) < 1e-6
        np.testing.assert_allclose(ds, ds.T)


def test_saturating_deterministic_limit():
    rng = np.random.default_rng(5)
    cost = _sat(rng, 2)
    x = rng.normal(size=2)
    assert np.isclose(cost.expected(x, np.zeros((2, 2))), cost(x))


def _mixture(widths=(0.1, 0.5, 2.0)):
    """The plate's trig-free cost with a scale mixture of widths, and a belief near it."""
    return TrigSaturatingCost([0.0, 0.0, 0.0], [1.0, 1.0, 10.0], list(widths))


def test_width_mixture_expected_monte_carlo():
    """E[c] of the mean of three saturating costs (widths 0.1, 0.5, 2) against samples of c(x)."""
    rng = np.random.default_rng(21)
    cost = _mixture()
    m = np.array([0.15, -0.05, 0.01])
    s = random_cov(rng, 3, 0.01)
    x = rng.multivariate_normal(m, s, size=N_MC)
    c = cost(x)
    expected = (sum(1.0 - np.exp(-0.5 * np.sum(x * x * np.array([1.0, 1.0, 10.0]), axis=1) / w**2)
                    for w in (0.1, 0.5, 2.0)) / 3)
    np.testing.assert_allclose(c, expected)                 # the deterministic cost is the mean
    assert abs(c.mean() - cost.expected(m, s)) < 5 * c.std() / np.sqrt(N_MC)


def test_width_mixture_derivatives():
    rng = np.random.default_rng(22)
    cost = _mixture()
    m = np.array([0.2, 0.1, -0.02])
    s = random_cov(rng, 3, 0.02)
    v, dm, ds = cost.expected(m, s, derivatives=True)
    assert np.isclose(v, cost.expected(m, s))
    assert rel_err(dm, fd_m(lambda mm: cost.expected(mm, s), m)) < 1e-6
    assert rel_err(ds, fd_s(lambda ss: cost.expected(m, ss), s)) < 1e-6
    x = rng.normal(size=(4, 3)) * 0.3
    c, g = cost.gradient(x)
    np.testing.assert_allclose(c, cost(x))
    num = np.stack([fd_m(lambda xx: cost(xx[None])[0], xi) for xi in x])
    assert rel_err(g, num) < 1e-6


def test_width_list_in_a_spec():
    data = spec_data(ROOT / "experiments" / "ball_plate_1d_rigid" / "pilco.yaml").data
    data["cost"]["width"] = [0.1, 0.5]
    spec = parse_spec(data)
    sat = saturating_cost(spec)
    x = np.array([[0.3, -0.1, 0.02]])
    single = [saturating_cost(parse_spec({**data, "cost": {**data["cost"], "width": w}}))(x) for w in (0.1, 0.5)]
    np.testing.assert_allclose(sat(x), np.mean(single, axis=0))
    for bad in ([], [0.5, -0.1], 0.0):
        data["cost"]["width"] = bad
        with pytest.raises(SpecError, match="width"):
            parse_spec(data)


# ---------------------------------------------------------------- quadratic cost


def test_quadratic_cost_derivatives():
    rng = np.random.default_rng(9)
    n, m, T = 3, 2, 4
    A = rng.normal(size=(n, n))
    Q = A @ A.T
    R = np.diag([0.3, 0.5])
    Qf = 2 * Q
    xt = rng.normal(size=(T + 1, n))
    ut = rng.normal(size=m)
    cost = QuadraticCost(Q, R, Qf, xt, ut)
    X = rng.normal(size=(T + 1, n))
    U = rng.normal(size=(T, m))
    lx, lu, lxx, luu, lux = cost.running_derivatives(X, U)
    assert lx.shape == (T, n) and lux.shape == (T, m, n)
    for t in range(T):
        fx = lambda xx: cost.running(xx[None], U[t][None], t)[0]
        fu = lambda uu: cost.running(X[t][None], uu[None], t)[0]
        assert rel_err(lx[t], fd_m(fx, X[t])) < 1e-6
        assert rel_err(lu[t], fd_m(fu, U[t])) < 1e-6
        assert rel_err(lxx[t], fd_m(lambda xx: fd_m(fx, xx, 1e-4), X[t], 1e-4)) < 1e-6
        assert rel_err(luu[t], fd_m(lambda uu: fd_m(fu, uu, 1e-4), U[t], 1e-4)) < 1e-6
        gux = fd_m(lambda xx: fd_m(lambda uu: cost.running(xx[None], uu[None], t)[0], U[t], 1e-4), X[t], 1e-4)
        assert np.allclose(lux[t], gux, atol=1e-6)
    fx = lambda xx: cost.final(xx[None])[0]
    gx, gxx = cost.final_derivatives(X[-1])
    assert rel_err(gx, fd_m(fx, X[-1])) < 1e-6
    assert rel_err(gxx, fd_m(lambda xx: fd_m(fx, xx, 1e-4), X[-1], 1e-4)) < 1e-6
    # batched evaluation and value
    Xb = rng.normal(size=(6, n))
    Ub = rng.normal(size=(6, m))
    v = cost.running(Xb, Ub, 1)
    ref = [0.5 * (x - xt[1]) @ Q @ (x - xt[1]) + 0.5 * (u - ut) @ R @ (u - ut) for x, u in zip(Xb, Ub)]
    np.testing.assert_allclose(v, ref)


def test_squash_with_gain_scale_shapes():
    """One control: a scalar scale and a ``(1,)`` scale give the same moments bit for bit
    (the scalar path), equal to the general path's formula at ``D = 2`` with an inactive
    second control; a scale that does not broadcast to the controls is an error."""
    from pirem.control.squash import squash_with_gain

    m, s = np.array([0.4]), np.array([[0.3]])
    a = squash_with_gain(m, s, 2.0, derivatives=True)
    b = squash_with_gain(m, s, np.array([2.0]), derivatives=True)
    for x, y in zip(a[:3] + a[4:], b[:3] + b[4:]):
        np.testing.assert_array_equal(x, y)
    two = squash_with_gain(np.array([0.4, -1.0]), np.diag([0.3, 0.2]), np.array([2.0, 1.0]))
    np.testing.assert_allclose(a[0], two[0][:1], rtol=1e-12)
    np.testing.assert_allclose(a[1], two[1][:1, :1], rtol=1e-12)
    np.testing.assert_allclose(a[2], two[2][:1], rtol=1e-12)
    with pytest.raises(ValueError):
        squash_with_gain(m, s, np.array([[2.0]]))
