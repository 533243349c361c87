"""Tests for pirem.control.policies."""

import json

import numpy as np
import pytest

from pirem.control.policies import (
    SuperposedPolicy,
    TimeVaryingAffinePolicy,
    policy_from_dict,
)


def _affine(rng, T=5, n=3, m=2, lim=True):
    x_ref = rng.normal(size=(T + 1, n))
    u_ref = rng.normal(size=(T, m))
    K = rng.normal(size=(T, m, n))
    if lim:
        return TimeVaryingAffinePolicy(x_ref, u_ref, K, u_min=-np.ones(m), u_max=[0.5, 2.0])
    return TimeVaryingAffinePolicy(x_ref, u_ref, K)


def test_affine_formula_and_clipping():
    rng = np.random.default_rng(0)
    p = _affine(rng, lim=False)
    pl = _affine(np.random.default_rng(0))
    for t in range(5):
        x = rng.normal(size=3) * 3
        u = p.u_ref[t] + p.K[t] @ (x - p.x_ref[t])
        np.testing.assert_allclose(p(x, t), u, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(pl(x, t), np.clip(u, [-1, -1], [0.5, 2.0]), atol=1e-14)
    # batch
    X = rng.normal(size=(7, 3))
    np.testing.assert_allclose(pl(X, 2), np.stack([pl(x, 2) for x in X]))
    with pytest.raises(IndexError):
        p(np.zeros(3), 5)


def test_affine_clipping_hits_limits():
    p = TimeVaryingAffinePolicy(np.zeros((2, 1)), [[0.0]], [[[10.0]]], u_min=-1.0, u_max=1.0)
    assert p(np.array([1.0]), 0)[0] == 1.0
    assert p(np.array([-1.0]), 0)[0] == -1.0
    assert p(np.array([0.05]), 0)[0] == pytest.approx(0.5)


def test_superposed_and_roundtrip():
    rng = np.random.default_rng(1)
    base = _affine(rng, lim=False)
    res = _affine(rng, lim=False)
    sp = SuperposedPolicy(base, res, u_min=[-0.3, -0.3], u_max=[0.3, 0.4])
    for t in range(5):
        x = rng.normal(size=3)
        np.testing.assert_allclose(
            sp(x, t), np.clip(base(x, t) + res(x, t), [-0.3, -0.3], [0.3, 0.4]), atol=1e-14
        )
    d = json.loads(json.dumps(sp.to_dict()))
    assert d["kind"] == "superposed" and d["base"]["kind"] == "affine"
    sp2 = policy_from_dict(d)
    x = rng.normal(size=3)
    for t in range(5):
        np.testing.assert_array_equal(sp2(x, t), sp(x, t))
    p2 = TimeVaryingAffinePolicy.from_dict(json.loads(json.dumps(base.to_dict())))
    np.testing.assert_array_equal(p2(x, 1), base(x, 1))
    with pytest.raises(ValueError):
        policy_from_dict({"kind": "nope"})


# ---------------------------------------------------------------- PILCO policies

from pirem.control.policies import RBFPolicy  # noqa: E402

from .reference import LinearPolicy, random_rbf_policy  # noqa: E402
from pirem.control.squash import squash  # noqa: E402
from tests.test_squash_cost import fd_m, fd_s, mc_check, random_cov, rel_err  # noqa: E402

N_MC = 200_000


def _check_derivs(pol, m, s, make):
    _, _, _, d = pol.moments(m, s, derivatives=True, param_derivatives=True)
    th = pol.get_params()

    def with_params(t, i):
        p = make()
        p.set_params(t)
        return p.moments(m, s)[i]

    for i, nm in enumerate("MSC"):
        assert rel_err(getattr(d, f"d{nm}dm"), fd_m(lambda mm: pol.moments(mm, s)[i], m)) < 1e-6, nm
        assert rel_err(getattr(d, f"d{nm}ds"), fd_s(lambda ss: pol.moments(m, ss)[i], s)) < 1e-6, nm
        assert rel_err(getattr(d, f"d{nm}dp"), fd_m(lambda t: with_params(t, i), th)) < 1e-6, nm


def test_linear_policy_moments_and_derivatives():
    rng = np.random.default_rng(30)
    n, k = 3, 2
    pol = LinearPolicy(rng.normal(size=(k, n)), rng.normal(size=k), [2.0, 0.7])
    m = rng.normal(size=n)
    s = random_cov(rng, n, 0.6)
    M, S, C = pol.moments(m, s)
    x = rng.multivariate_normal(m, s, size=N_MC)
    u = pol(x)
    np.testing.assert_allclose(u, squash(x @ pol.A.T + pol.b, pol.u_max))
    mc_check(x, u, M, S, C)  # the preliminary output is exactly Gaussian here
    _check_derivs(pol, m, s, lambda: LinearPolicy.from_dict(pol.to_dict()))


def _rbf(rng, n=3, k=2, N=6):
    pol = random_rbf_policy(N, np.zeros(n), np.ones(n), [2.0, 1.0][:k], rng)
    pol.set_params(np.r_[pol.centres.ravel(), rng.normal(size=N * k), pol.log_ell.ravel()])
    return pol


def test_rbf_policy_deterministic_formula():
    rng = np.random.default_rng(31)
    pol = _rbf(rng)
    x = rng.normal(size=3)
    A = np.stack([pol.targets[:, a] for a in range(2)])
    pre = []
    for a in range(2):
        L = np.diag(np.exp(2 * pol.log_ell[a]))
        d = pol.centres[:, None, :] - pol.centres[None, :, :]
        K = np.exp(-0.5 * np.einsum("ijk,kl,ijl->ij", d, np.linalg.inv(L), d))
        alpha = np.linalg.solve(K + 0.01 * np.eye(6), A[a])  # eq. 2.41
        kx = np.exp(-0.5 * np.einsum("ik,kl,il->i", pol.centres - x, np.linalg.inv(L), pol.centres - x))
        pre.append(kx @ alpha)
    np.testing.assert_allclose(pol(x, 0), squash(np.array(pre), pol.u_max), rtol=1e-10)
    X = rng.normal(size=(4, 3))
    np.testing.assert_allclose(pol(X), np.stack([pol(xx) for xx in X]))


def test_rbf_policy_moments_monte_carlo():
    """Preliminary moments exact (MC over x); squashing applied to the moment-matched
    Gaussian of [x, pi~(x)] as PILCO does (MC over that joint Gaussian)."""
    rng = np.random.default_rng(32)
    pol = _rbf(rng)
    n = 3
    m = rng.normal(size=n) * 0.5
    s = random_cov(rng, n, 0.5)
    Mp, Sp, Cp, _, _ = pol._prelim(m, s, False)
    x = rng.multivariate_normal(m, s, size=N_MC)
    mc_check(x, pol._prelim_eval(x), Mp, Sp, Cp)
    J = np.block([[s, Cp], [Cp.T, Sp]])
    z = rng.multivariate_normal(np.r_[m, Mp], J, size=N_MC)
    M, S, C = pol.moments(m, s)
    mc_check(z[:, :n], squash(z[:, n:], pol.u_max), M, S, C)


def test_rbf_policy_derivatives_and_roundtrip():
    rng = np.random.default_rng(33)
    pol = _rbf(rng)
    m = rng.normal(size=3) * 0.5
    s = random_cov(rng, 3, 0.5)
    _check_derivs(pol, m, s, lambda: RBFPolicy.from_dict(pol.to_dict()))
    p2 = policy_from_dict(json.loads(json.dumps(pol.to_dict())))
    x = rng.normal(size=3)
    np.testing.assert_allclose(p2(x, 3), pol(x, 3), rtol=1e-13)
    assert pol.get_params().size == 6 * 3 + 6 * 2 + 2 * 3
    # deterministic input: limit of the moments is the deterministic control
    M, S, C = pol.moments(x, np.zeros((3, 3)))
    np.testing.assert_allclose(M, pol(x), atol=1e-12)
    np.testing.assert_allclose(S, 0, atol=1e-12)


# ---------------------------------------------------------------- RBF policy on sin/cos of the angles

from pirem.control.policies import TrigInputPolicy  # noqa: E402

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier


def _trig_policy(rng, N=6):
    """A pendulum-like state [dtheta, theta] read as [dtheta, sin theta, cos theta]."""
    inner = random_rbf_policy(N, np.zeros(3), np.ones(3), [2.0], rng)
    inner.set_params(np.r_[inner.centres.ravel(), rng.normal(size=N), inner.log_ell.ravel()])
    return TrigInputPolicy(inner, 2, (1,))


def test_trig_policy_reads_sin_cos_and_is_periodic():
    rng = np.random.default_rng(34)
    pol = _trig_policy(rng)
    X = rng.normal(size=(5, 2)) * 2
    z = np.column_stack([X[:, 0], np.sin(X[:, 1]), np.cos(X[:, 1])])
    np.testing.assert_allclose(pol(X), pol.inner(z), rtol=1e-14)
    np.testing.assert_allclose(pol(X + [0.0, 2 * np.pi]), pol(X), rtol=1e-12)
    np.testing.assert_allclose(pol(X[0], 3), pol.inner(z[0]), rtol=1e-14)
    p2 = policy_from_dict(json.loads(json.dumps(pol.to_dict())))
    np.testing.assert_array_equal(p2(X), pol(X))
    np.testing.assert_array_equal(p2.get_params(), pol.get_params())
    with pytest.raises(ValueError, match="inputs"):
        TrigInputPolicy(pol.inner, 3, (1,))


def test_trig_policy_moments_monte_carlo():
    """Oracle: Monte Carlo of the control u = pi(z(x)) for x ~ N(m, s).  Moment matching
    treats z and the squashing's input as Gaussian (PILCO's approximation, exact as the
    spread vanishes: S/var is 0.77 at an angle std of 0.17 rad, 0.995 at 0.03 rad), so the
    check is at a small spread, where a wrong cross-covariance chain would still be off by
    its full size."""
    rng = np.random.default_rng(35)
    pol = _trig_policy(rng)
    m = np.array([0.3, 2.5])
    s = 0.03 * np.array([[0.04, 0.01], [0.01, 0.03]])
    M, S, C = pol.moments(m, s)
    x = rng.multivariate_normal(m, s, size=N_MC)
    u = pol(x)[:, 0]
    sd = np.sqrt(np.var(u))
    assert abs(M[0] - u.mean()) < 0.01 * sd
    assert S[0, 0] == pytest.approx(np.var(u), rel=0.02)
    Cmc = ((x - x.mean(0)) * (u - u.mean())[:, None]).mean(0)
    np.testing.assert_allclose(C[:, 0], Cmc, atol=0.03 * np.abs(Cmc).max())


def test_trig_policy_derivatives():
    """Oracle: central differences of the moments w.r.t. m, s and the parameters."""
    rng = np.random.default_rng(36)
    pol = _trig_policy(rng)
    m = np.array([0.3, 2.5])
    s = np.array([[0.04, 0.01], [0.01, 0.03]])
    _check_derivs(pol, m, s, lambda: TrigInputPolicy.from_dict(pol.to_dict()))


def test_trig_policy_cholesky_solves():
    """The policy's ``cov[z]^{-1}`` solves by LAPACK directly: oracle the residual of
    ``a x = b``, and scipy's ``cho_factor``/``cho_solve`` (the same routines) to the last bit;
    a matrix that is not positive definite raises ``LinAlgError`` (the failure policy search
    counts), also from ``propagate_features`` on a deterministic feature Gaussian."""
    from scipy.linalg import cho_factor, cho_solve

    from pirem.control.policies import _cholesky_lower, _cholesky_solve

    rng = np.random.default_rng(37)
    G = rng.normal(size=(3, 3))
    a = G @ G.T + 0.1 * np.eye(3)
    b = rng.normal(size=(3, 83))
    x = _cholesky_solve(_cholesky_lower(a), b)
    np.testing.assert_allclose(a @ x, b, atol=1e-12 * np.abs(b).max() * np.linalg.cond(a))
    np.testing.assert_array_equal(x, cho_solve(cho_factor(a, lower=True, check_finite=False), b, check_finite=False))
    with pytest.raises(np.linalg.LinAlgError):
        _cholesky_lower(np.diag([1.0, -1.0, 1.0]))
    pol = _trig_policy(rng)
    My = np.array([0.3, 2.5, np.sin(2.5), np.cos(2.5)])
    K = pol.n_raw
    with pytest.raises(np.linalg.LinAlgError):
        pol.propagate_features(My, np.zeros((4, 4)), np.zeros((4, K)), np.zeros((4, 4, K)))
