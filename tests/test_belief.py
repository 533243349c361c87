"""Tests for pirem.features and pirem.belief (Monte Carlo + finite differences)."""

import numpy as np
import pytest

from pirem.features import augment, augment_jacobian, augment_moments

from .oracles import N_MC, fd_m, fd_s, mc_check, random_cov, rel_err  # noqa: F401


# ---------------------------------------------------------------- features (gTrig)


def test_augment_layout():
    x = np.array([[0.1, 0.2, 0.3]])
    y = augment(x, [2, 0])
    np.testing.assert_allclose(
        y, [[0.1, 0.2, 0.3, np.sin(0.3), np.cos(0.3), np.sin(0.1), np.cos(0.1)]]
    )
    J = augment_jacobian(x[0], [2, 0])
    assert rel_err(J, fd_m(lambda z: augment(z, [2, 0]), x[0])) < 1e-6


def test_augment_moments_monte_carlo():
    rng = np.random.default_rng(21)
    n = 3
    m = rng.normal(size=n)
    s = random_cov(rng, n, 0.6)
    idx = [1, 2]
    M, S, C = augment_moments(m, s, idx)
    x = rng.multivariate_normal(m, s, size=N_MC)
    mc_check(x, augment(x, idx), M, S, C)


def test_augment_moments_derivatives():
    rng = np.random.default_rng(22)
    n = 3
    m = rng.normal(size=n)
    s = random_cov(rng, n, 0.6)
    idx = [0, 2]
    _, _, _, d = augment_moments(m, s, idx, derivatives=True)
    for i, name in enumerate("MSC"):
        assert rel_err(getattr(d, f"d{name}dm"), fd_m(lambda mm: augment_moments(mm, s, idx)[i], m)) < 1e-6
        assert rel_err(getattr(d, f"d{name}ds"), fd_s(lambda ss: augment_moments(m, ss, idx)[i], s)) < 1e-6


def test_augment_no_angles():
    m = np.array([0.3, -0.2])
    s = np.array([[0.2, 0.05], [0.05, 0.1]])
    M, S, C = augment_moments(m, s, [])
    np.testing.assert_allclose(M, m)
    np.testing.assert_allclose(S, s)
    np.testing.assert_allclose(C, s)


# ---------------------------------------------------------------- belief dynamics

from pirem.gaussian import belief_dim, pack, unpack, unpack_jacobian  # noqa: E402
from pirem.gp import propagate  # noqa: E402

from .reference import belief_step, gp_input_moments, joint_state_control, next_state, pack_jacobian  # noqa: E402
from pirem.control.policies import RBFPolicy  # noqa: E402

from .reference import LinearPolicy, random_rbf_policy  # noqa: E402
from pirem.gp import ExactGP  # noqa: E402

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier


def _gp(rng, D, E=2, N=30):
    X = rng.normal(size=(N, D))
    Y = np.stack([0.3 * np.sin(X[:, 0] + X[:, -1]), 0.2 * np.cos(X[:, 1]) * X[:, -1]], 1)[:, :E]
    Y = Y + 0.01 * rng.normal(size=Y.shape)
    log_hyp = np.tile(np.r_[np.zeros(D), np.log(0.3), np.log(0.05)], (E, 1))
    log_hyp[:, :D] += 0.2 * rng.normal(size=(E, D))
    return ExactGP.from_log_hyp(X, Y, log_hyp)


def _sample_next(gp, xt, x, rng):
    mean, var = gp.predict(xt)
    sn2 = np.exp(2 * gp.log_hyp[:, -1])
    return x + mean + np.sqrt(var + sn2) * rng.standard_normal(mean.shape)


def _cov_x_next(gp, mt, st, n):
    """Analytic ``cov[x_t, x_{t+1}] = cov[x, x] + cov[x, Delta]`` (the GP's ``C``, eq. 2.22)."""
    return st[:n, :n] + propagate(gp, mt, st)[2][:n]


def test_next_state_monte_carlo_fixed_control():
    """Deterministic control, no angles: the GP input is exactly Gaussian -> exact check."""
    rng = np.random.default_rng(40)
    n, k = 2, 1
    gp = _gp(rng, n + k)
    m = np.array([0.2, -0.3])
    s = random_cov(rng, n, 0.5)
    u = np.array([0.4])
    m1, s1 = next_state(m, s, u, gp)
    x = rng.multivariate_normal(m, s, size=N_MC)
    xt = np.concatenate([x, np.broadcast_to(u, (N_MC, k))], 1)
    x1 = _sample_next(gp, xt, x, rng)
    st = np.zeros((n + k, n + k))
    st[:n, :n] = s
    mc_check(x, x1, m1, s1, _cov_x_next(gp, np.r_[m, u], st, n))


def test_next_state_monte_carlo_policy_and_angles():
    """GP input moments vs MC of [x, sin, cos, u(x)] (exact entries), then the GP step on
    the moment-matched Gaussian GP input (PILCO's approximation) vs MC."""
    rng = np.random.default_rng(41)
    n, k, idx = 2, 1, [1]
    pol = LinearPolicy(rng.normal(size=(k, n)), [0.1], [1.5])
    gp = _gp(rng, n + 2 + k)
    m = np.array([0.3, 2.5])
    s = random_cov(rng, n, 0.4)
    mt, st = gp_input_moments(m, s, pol, idx)
    x = rng.multivariate_normal(m, s, size=N_MC)
    xt = np.c_[augment(x, idx), pol(x)]
    assert np.all(np.abs(xt.mean(0) - mt) < 5 * xt.std(0) / np.sqrt(N_MC))
    xc = xt - xt.mean(0)
    prod = xc[:, :, None] * xc[:, None, :]
    ok = np.ones(st.shape, bool)
    ok[2:4, 4] = ok[4, 2:4] = False  # cov[features, u]: Gaussian approximation of [x; u]
    err = np.abs(prod.mean(0) - st)
    assert np.all(err[ok] < 5 * prod.std(0)[ok] / np.sqrt(N_MC) + 1e-12)
    assert np.all(err[~ok] < 0.05 * np.sqrt(np.outer(np.diag(st), np.diag(st)))[~ok])
    m1, s1 = next_state(m, s, pol, gp, idx)
    z = rng.multivariate_normal(mt, st, size=N_MC)
    x1 = _sample_next(gp, z, z[:, :n], rng)
    mc_check(z[:, :n], x1, m1, s1, _cov_x_next(gp, mt, st, n))


@pytest.mark.parametrize("kind", ["linear", "rbf"])
def test_next_state_derivatives(kind):
    rng = np.random.default_rng(42)
    n, k, idx = 2, 1, [1]
    if kind == "linear":
        pol = LinearPolicy(rng.normal(size=(k, n)), [0.1], [1.5])
        make = lambda: LinearPolicy.from_dict(pol.to_dict())  # noqa: E731
    else:
        pol = random_rbf_policy(4, np.array([0.0, 2.5]), np.array([1.0, 0.5]), [1.5], rng)
        pol.set_params(np.r_[pol.centres.ravel(), rng.normal(size=4), pol.log_ell.ravel()])
        make = lambda: RBFPolicy.from_dict(pol.to_dict())  # noqa: E731
    gp = _gp(rng, n + 2 + k)
    m = np.array([0.3, 2.5])
    s = random_cov(rng, n, 0.4)
    m1, s1, d = next_state(m, s, pol, gp, idx, derivatives=True, param_derivatives=True)
    th = pol.get_params()

    def fp(t, i):
        p = make()
        p.set_params(t)
        return next_state(m, s, p, gp, idx)[i]

    for i, nm in enumerate("MS"):
        assert rel_err(getattr(d, f"d{nm}dm"), fd_m(lambda mm: next_state(mm, s, pol, gp, idx)[i], m)) < 1e-6
        assert rel_err(getattr(d, f"d{nm}ds"), fd_s(lambda ss: next_state(m, ss, pol, gp, idx)[i], s)) < 1e-6
        assert rel_err(getattr(d, f"d{nm}dp"), fd_m(lambda t: fp(t, i), th)) < 1e-6
    # joint moments derivatives (sanity of the first stage)
    mj, sj, dj = joint_state_control(m, s, pol, derivatives=True)
    assert rel_err(dj.dSds, fd_s(lambda ss: joint_state_control(m, ss, pol)[1], s)) < 1e-6


def test_pack_unpack_and_jacobians():
    rng = np.random.default_rng(43)
    n = 3
    m = rng.normal(size=n)
    s = random_cov(rng, n)
    b = pack(m, s)
    assert b.size == belief_dim(n) == 9
    m2, s2 = unpack(b)
    np.testing.assert_array_equal(m2, m)
    np.testing.assert_allclose(s2, s, rtol=0, atol=1e-15)
    dbdm, dbds = pack_jacobian(n)
    assert rel_err(dbdm, fd_m(lambda mm: pack(mm, s), m)) < 1e-6
    assert rel_err(dbds, fd_s(lambda ss: pack(m, ss), s)) < 1e-6
    dmdb, dsdb = unpack_jacobian(n)
    assert rel_err(dmdb, fd_m(lambda bb: unpack(bb)[0], b)) < 1e-6
    assert rel_err(dsdb, fd_m(lambda bb: unpack(bb)[1], b)) < 1e-6
    # pack o unpack = identity through the Jacobians
    eye = dbdm @ dmdb + np.tensordot(dbds, dsdb, axes=([1, 2], [0, 1]))
    np.testing.assert_allclose(eye, np.eye(b.size), atol=1e-14)


def test_belief_step_derivatives():
    rng = np.random.default_rng(44)
    n, k = 2, 1
    gp = _gp(rng, n + k)
    b = pack(np.array([0.1, 0.2]), random_cov(rng, n, 0.4))
    u = np.array([0.3])
    b1, B, Bu = belief_step(b, u, gp, derivatives=True)
    np.testing.assert_allclose(b1, belief_step(b, u, gp))
    assert rel_err(B, fd_m(lambda bb: belief_step(bb, u, gp), b)) < 1e-6
    assert rel_err(Bu, fd_m(lambda uu: belief_step(b, uu, gp), u)) < 1e-6
