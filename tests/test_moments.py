"""Moment matching (pirem.gp.moments) against Monte Carlo and finite differences.

Oracles only: Monte Carlo sampling (law of total variance for S), central finite
differences for every analytic derivative, and a direct, non-factorised, loop-based
implementation of the PILCO formulas (valid for singular s) for the
deterministic-dimension factorisation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pirem.gaussian import Derivatives
from pirem.gp.moments import propagate, se_function_of, se_moments

from .reference import ParamDerivatives, mean_moments

# ----------------------------------------------------------------------------- fixtures


@dataclass
class FakeGP:
    support: np.ndarray  # (E, P, D)
    beta: np.ndarray  # (E, P)
    W: np.ndarray  # (E, P, P)
    log_hyp: np.ndarray  # (E, D+2)


def kern(A, B, log_ell, log_sf):
    """SE kernel k(A_i, B_j) for one output, (n, P), without (n, P, D) temporaries."""
    il = np.exp(-log_ell)
    As, Bs = A * il, B * il
    d2 = (As * As).sum(1)[:, None] + (Bs * Bs).sum(1)[None, :] - 2.0 * As @ Bs.T
    return np.exp(2.0 * log_sf - 0.5 * np.maximum(d2, 0.0))


def _chol_inv(K):
    L = np.linalg.cholesky(K)
    Li = np.linalg.solve(L, np.eye(K.shape[0]))
    return Li.T @ Li


def random_log_hyp(rng, D, E):
    return np.column_stack(
        [rng.normal(0.0, 0.25, (E, D)) + 0.2, rng.normal(0.0, 0.2, E), np.full(E, -1.5)]
    )


def make_exact(rng, D, E, N):
    X = rng.normal(size=(N, D))
    Y = np.sin(X @ rng.normal(size=(D, E))) + 0.1 * rng.normal(size=(N, E))
    lh = random_log_hyp(rng, D, E)
    beta, W = [], []
    for e in range(E):
        K = kern(X, X, lh[e, :D], lh[e, D]) + np.exp(2 * lh[e, D + 1]) * np.eye(N)
        Wi = _chol_inv(K)
        W.append(Wi)
        beta.append(Wi @ Y[:, e])
    return FakeGP(np.broadcast_to(X, (E, N, D)).copy(), np.array(beta), np.array(W), lh)


def make_fitc(rng, D, E, N, Mi):
    """FITC-like GP, different pseudo-inputs per output; W = K_M^-1 - Q_M^-1."""
    X = rng.normal(size=(N, D))
    Y = np.sin(X @ rng.normal(size=(D, E))) + 0.1 * rng.normal(size=(N, E))
    lh = random_log_hyp(rng, D, E)
    U = rng.normal(size=(E, Mi, D))
    beta, W = [], []
    for e in range(E):
        ll, lsf, sn2 = lh[e, :D], lh[e, D], np.exp(2 * lh[e, D + 1])
        Km = kern(U[e], U[e], ll, lsf) + 1e-8 * np.eye(Mi)
        Kmn = kern(U[e], X, ll, lsf)
        iKm = _chol_inv(Km)
        lam = np.exp(2 * lsf) - np.einsum("mn,mk,kn->n", Kmn, iKm, Kmn) + sn2
        Qm = Km + (Kmn / lam) @ Kmn.T
        iQm = _chol_inv(Qm)
        beta.append(iQm @ (Kmn / lam) @ Y[:, e])
        W.append(iKm - iQm)
    return FakeGP(U, np.array(beta), np.array(W), lh)


def make_gp(kind, rng, D, E, P):
    return make_exact(rng, D, E, P) if kind == "exact" else make_fitc(rng, D, E, 3 * P, P)


def random_input(rng, D, n_det):
    """m (D,), s (D,D) with the dimensions ``det`` exactly deterministic."""
    m = 0.4 * rng.normal(size=D)
    A = rng.normal(size=(D, D)) * 0.45
    s = A @ A.T + 0.05 * np.eye(D)
    det = np.sort(rng.choice(D, size=n_det, replace=False)) if n_det else np.array([], int)
    s[det, :] = 0.0
    s[:, det] = 0.0
    return m, s, det


def latent(gp, x):
    """Latent mean and variance at sample points x (n, D) -> (n, E), (n, E)."""
    E, _, D = gp.support.shape
    mu = np.empty((x.shape[0], E))
    var = np.empty((x.shape[0], E))
    for e in range(E):
        k = kern(x, gp.support[e], gp.log_hyp[e, :D], gp.log_hyp[e, D])
        mu[:, e] = k @ gp.beta[e]
        var[:, e] = np.exp(2 * gp.log_hyp[e, D]) - ((k @ gp.W[e]) * k).sum(1)
    return mu, var


def rel_err(a, b, floor=1e-10):
    a, b = np.asarray(a), np.asarray(b)
    return np.linalg.norm(a - b) / (np.linalg.norm(b) + floor)


# ----------------------------------------------------------------------------- Monte Carlo

MC_CASES = [
    (D, E, kind, nd)
    for D in (1, 3, 8)
    for E in (1, 2, 6)
    for kind in ("exact", "fitc")
    for nd in ((0,) if D == 1 else (0, D // 2))
]


@pytest.mark.parametrize("D,E,kind,n_det", MC_CASES)
def test_monte_carlo(D, E, kind, n_det):
    rng = np.random.default_rng(1000 * D + 10 * E + n_det + (kind == "fitc"))
    P = 30 if D < 8 else 40
    gp = make_gp(kind, rng, D, E, P)
    m, s, det = random_input(rng, D, n_det)
    M, S, C = propagate(gp, m, s)
    assert M.shape == (E,) and S.shape == (E, E) and C.shape == (D, E)
    assert np.allclose(S, S.T)

    n = 100_000
    rnd = np.setdiff1d(np.arange(D), det)
    L = np.linalg.cholesky(s[np.ix_(rnd, rnd)])
    x = np.tile(m, (n, 1))
    x[:, rnd] += rng.standard_normal((n, rnd.size)) @ L.T
    mu, var = latent(gp, x)

    def check(y, val, what):
        est = y.mean(0)
        se = y.std(0) / np.sqrt(n)
        z = np.abs(val - est) / (se + 1e-12)
        assert np.all(np.abs(val - est) <= 5 * se + 1e-12), f"{what}: max z = {z.max():.2f}"

    check(mu, M, "M")
    dm = mu - mu.mean(0)
    yS = dm[:, :, None] * dm[:, None, :] + np.eye(E)[None] * var[:, :, None]
    check(yS, S, "S")
    yC = (x - m)[:, :, None] * dm[:, None, :]
    check(yC, C, "C")


def test_all_deterministic_equals_pointwise():
    rng = np.random.default_rng(7)
    gp = make_fitc(rng, 4, 3, 40, 15)
    m = rng.normal(size=4)
    M, S, C = propagate(gp, m, np.zeros((4, 4)))
    mu, var = latent(gp, m[None])
    assert np.allclose(M, mu[0], rtol=1e-12, atol=1e-13)
    assert np.allclose(S, np.diag(var[0]), rtol=1e-10, atol=1e-12)
    assert np.all(C == 0.0)


# ----------------------------------------------------------------------------- reference path


def reference_propagate(gp, m, s):
    """Direct, loop-based PILCO formulas with the full D x D s (no factorisation)."""
    E, P, D = gp.support.shape
    lam = np.exp(2 * gp.log_hyp[:, :D])  # Lambda diagonal
    sf2 = np.exp(2 * gp.log_hyp[:, D])
    M = np.zeros(E)
    C = np.zeros((D, E))
    kmu = np.zeros((E, P))
    for e in range(E):
        nu = gp.support[e] - m
        B = s + np.diag(lam[e])
        q = np.empty(P)
        for p in range(P):
            q[p] = sf2[e] / np.sqrt(np.linalg.det(s / lam[e] + np.eye(D))) * np.exp(
                -0.5 * nu[p] @ np.linalg.solve(B, nu[p])
            )
            kmu[e, p] = sf2[e] * np.exp(-0.5 * np.sum(nu[p] ** 2 / lam[e]))
        M[e] = gp.beta[e] @ q
        for p in range(P):
            C[:, e] += gp.beta[e, p] * q[p] * (s @ np.linalg.solve(B, nu[p]))
    S = np.zeros((E, E))
    for a in range(E):
        for b in range(E):
            iA = 1 / lam[a] + 1 / lam[b]
            R = s * iA[None, :] + np.eye(D)
            RS = np.linalg.solve(R, s)
            Q = np.empty((P, P))
            for i in range(P):
                for j in range(P):
                    z = (gp.support[a, i] - m) / lam[a] + (gp.support[b, j] - m) / lam[b]
                    Q[i, j] = kmu[a, i] * kmu[b, j] * np.exp(0.5 * z @ RS @ z)
            Q /= np.sqrt(np.linalg.det(R))
            S[a, b] = gp.beta[a] @ Q @ gp.beta[b] - M[a] * M[b]
            if a == b:
                S[a, a] += sf2[a] - np.sum(gp.W[a] * Q)
    return M, S, C


@pytest.mark.parametrize("kind", ["exact", "fitc"])
def test_deterministic_dims_match_general_path(kind):
    rng = np.random.default_rng(11)
    D, E = 6, 3
    gp = make_gp(kind, rng, D, E, 12)
    m, s, det = random_input(rng, D, 3)
    fast = propagate(gp, m, s, derivatives=True)
    gen = propagate(gp, m, s, derivatives=True, factorise=False)
    ref = reference_propagate(gp, m, s)
    for x, y, z in zip(fast[:3], gen[:3], ref):
        assert rel_err(x, z) < 1e-10
        assert rel_err(y, z) < 1e-10
    for name in ("dMdm", "dMds", "dSdm", "dSds", "dCdm", "dCds"):
        assert rel_err(getattr(fast[3], name), getattr(gen[3], name)) < 1e-9, name
    # the vanishing-variance limit of the general formula
    s_eps = s.copy()
    s_eps[det, det] = 1e-11
    lim = propagate(gp, m, s_eps)
    for x, y in zip(fast[:3], lim):
        assert rel_err(x, y) < 1e-8


# ----------------------------------------------------------------------------- finite differences

H = 1e-5
TOL = 1e-6


def fd_check_ms(fun, m, s, d, tol=TOL):
    """Central differences of fun(m, s) -> (M, S, C) w.r.t. m and symmetric s entries.

    Error measure: ||analytic - fd|| / (||fd|| + 1e-4) (absolute floor 1e-10 for
    derivatives that vanish identically, e.g. dS/dm of a mean function at s = 0)."""
    D = m.size
    base = fun(m, s)
    fd_m = [np.zeros(x.shape + (D,)) for x in base]
    for j in range(D):
        dm = np.zeros(D)
        dm[j] = H
        plus, minus = fun(m + dm, s), fun(m - dm, s)
        for k in range(3):
            fd_m[k][..., j] = (plus[k] - minus[k]) / (2 * H)
    an_m = [d.dMdm, d.dSdm, d.dCdm]
    fd_s = [np.zeros(x.shape + (D, D)) for x in base]
    an_s = [np.zeros(x.shape + (D, D)) for x in base]
    for i in range(D):
        for j in range(i, D):
            ds = np.zeros((D, D))
            ds[i, j] = ds[j, i] = H
            plus, minus = fun(m, s + ds), fun(m, s - ds)
            for k, dX in enumerate([d.dMds, d.dSds, d.dCds]):
                fd_s[k][..., i, j] = (plus[k] - minus[k]) / (2 * H)
                an_s[k][..., i, j] = dX[..., i, j] + (dX[..., j, i] if i != j else 0.0)
    for k, name in enumerate("MSC"):
        e_m = rel_err(an_m[k], fd_m[k], floor=1e-4)
        e_s = rel_err(an_s[k], fd_s[k], floor=1e-4)
        assert e_m < tol, f"d{name}dm rel err {e_m:.2e}"
        assert e_s < tol, f"d{name}ds rel err {e_s:.2e}"
    # symmetrisation convention
    for dX in (d.dMds, d.dSds, d.dCds):
        assert np.allclose(dX, np.swapaxes(dX, -1, -2), rtol=0, atol=1e-14 * np.abs(dX).max())


FD_CASES = [
    ("exact", 1, 1, 0),
    ("exact", 3, 2, 0),
    ("fitc", 4, 3, 0),
    ("exact", 5, 2, 2),
    ("fitc", 6, 3, 3),
    ("fitc", 3, 1, 1),
]


@pytest.mark.parametrize("kind,D,E,n_det", FD_CASES)
def test_propagate_derivatives_fd(kind, D, E, n_det):
    rng = np.random.default_rng(100 + D * 10 + E + n_det)
    gp = make_gp(kind, rng, D, E, 10)
    m, s, _ = random_input(rng, D, n_det)
    M, S, C, d = propagate(gp, m, s, derivatives=True)
    assert isinstance(d, Derivatives)
    assert d.dMdm.shape == (E, D) and d.dMds.shape == (E, D, D)
    assert d.dSdm.shape == (E, E, D) and d.dSds.shape == (E, E, D, D)
    assert d.dCdm.shape == (D, E, D) and d.dCds.shape == (D, E, D, D)
    fd_check_ms(lambda mm, ss: propagate(gp, mm, ss), m, s, d)


def _rbf(rng, D, E, P):
    support = rng.normal(size=(E, P, D))
    beta = rng.normal(size=(E, P))
    log_ell = rng.normal(0.0, 0.3, (E, D))
    log_sf = rng.normal(0.0, 0.3, E)
    return support, beta, log_ell, log_sf


@pytest.mark.parametrize("D,E,n_det", [(1, 1, 0), (3, 2, 0), (4, 3, 2)])
def test_mean_moments_derivatives_fd(D, E, n_det):
    rng = np.random.default_rng(200 + D + E + n_det)
    sup, beta, le, lsf = _rbf(rng, D, E, 6)
    m, s, _ = random_input(rng, D, n_det)
    M, S, C, d, p = mean_moments(sup, beta, le, lsf, m, s, derivatives=True,
                                 param_derivatives=True)
    fd_check_ms(lambda mm, ss: mean_moments(sup, beta, le, lsf, mm, ss), m, s, d)
    assert isinstance(p, ParamDerivatives)

    params = {"support": sup, "beta": beta, "log_ell": le, "log_sf": lsf}

    def f(**kw):
        args = dict(params, **kw)
        return mean_moments(args["support"], args["beta"], args["log_ell"], args["log_sf"], m, s)

    for name, val in params.items():
        fd = [np.zeros(x.shape + val.shape) for x in (M, S, C)]
        for idx in np.ndindex(val.shape):
            dv = np.zeros(val.shape)
            dv[idx] = H
            plus, minus = f(**{name: val + dv}), f(**{name: val - dv})
            for k in range(3):
                fd[k][(Ellipsis,) + idx] = (plus[k] - minus[k]) / (2 * H)
        for k, out in enumerate("MSC"):
            an = getattr(p, f"d{out}d{name}")
            assert an.shape == fd[k].shape, (out, name, an.shape)
            e = rel_err(an, fd[k], floor=1e-4)
            assert e < TOL, f"d{out}d{name} rel err {e:.2e}"


def test_pair_chunking_gives_same_result(monkeypatch):
    import pirem.gp.moments as mod

    rng = np.random.default_rng(3)
    gp = make_exact(rng, 4, 3, 12)
    m, s, _ = random_input(rng, 4, 1)
    one = propagate(gp, m, s, derivatives=True)
    sup, beta, le, lsf = _rbf(rng, 4, 3, 5)
    one_p = mean_moments(sup, beta, le, lsf, m, s, True, True)
    monkeypatch.setattr(mod, "_CHUNK_ELEMS", 1)  # one output pair per chunk
    many = propagate(gp, m, s, derivatives=True)
    many_p = mean_moments(sup, beta, le, lsf, m, s, True, True)
    for x, y in zip(one[:3], many[:3]):
        assert np.allclose(x, y, rtol=1e-13, atol=1e-15)
    for name in ("dSdm", "dSds"):
        assert np.allclose(getattr(one[3], name), getattr(many[3], name), rtol=1e-13, atol=1e-15)
    for name in ("dSdsupport", "dSdbeta", "dSdlog_ell", "dSdlog_sf"):
        assert np.allclose(getattr(one_p[4], name), getattr(many_p[4], name),
                           rtol=1e-13, atol=1e-15)


@pytest.mark.fast
@pytest.mark.parametrize("n_det", [0, 2])
def test_batched_derivatives_equal_one_input_at_a_time(n_det):
    """A batch of inputs with derivatives and a subset of C's rows (the belief-iLQR Jacobians
    of a trajectory in one pass) against one :func:`propagate` per input."""
    rng = np.random.default_rng(11)
    gp = make_exact(rng, 5, 2, 15)
    inputs = [random_input(rng, 5, n_det) for _ in range(3)]
    det = inputs[0][2]
    for _, s, _ in inputs:                           # the same deterministic dimensions in every row
        s[det, :] = 0.0
        s[:, det] = 0.0
    m, s = np.stack([x[0] for x in inputs]), np.stack([x[1] for x in inputs])
    rows = np.array([0, 3, 4])
    r = se_moments(se_function_of(gp), m, s, derivatives=True, rows=rows)
    for i in range(3):
        M, S, C, d = propagate(gp, m[i], s[i], derivatives=True)
        np.testing.assert_allclose(r.C[i], C[rows], rtol=1e-12, atol=1e-15)
        for name in ("dMdm", "dMds", "dSdm", "dSds"):
            np.testing.assert_allclose(getattr(r.d, name)[i], getattr(d, name), rtol=1e-12, atol=1e-15)
        for name in ("dCdm", "dCds"):
            np.testing.assert_allclose(getattr(r.d, name)[i], getattr(d, name)[rows], rtol=1e-12, atol=1e-15)


def test_mean_moments_equals_propagate_without_variance():
    rng = np.random.default_rng(5)
    gp = make_fitc(rng, 4, 3, 30, 10)
    m, s, _ = random_input(rng, 4, 1)
    D = 4
    M, S, C, d = propagate(gp, m, s, derivatives=True)
    Mm, Sm, Cm, dm = mean_moments(gp.support, gp.beta, gp.log_hyp[:, :D], gp.log_hyp[:, D],
                                  m, s, derivatives=True)
    assert np.allclose(M, Mm, rtol=1e-13, atol=0) and np.allclose(C, Cm, rtol=1e-13, atol=0)
    # propagate = mean moments + E[var] on the diagonal
    Evar = np.diag(S - Sm)
    assert np.allclose(S - Sm, np.diag(Evar), atol=1e-13)
    assert np.all(Evar > 0)
    assert np.allclose(d.dSdm[[0, 0], [1, 2]], dm.dSdm[[0, 0], [1, 2]], rtol=1e-12, atol=1e-14)


def test_shared_support_2d_and_zero_s_derivatives():
    """(P, D) support is shared; derivatives at s = 0 are finite and correct."""
    rng = np.random.default_rng(9)
    sup, beta, le, lsf = _rbf(rng, 3, 2, 5)
    shared = sup[0]
    m = rng.normal(size=3)
    s = np.zeros((3, 3))
    out = mean_moments(shared, beta, le, lsf, m, s, derivatives=True)
    ref = mean_moments(np.broadcast_to(shared, (2, 5, 3)), beta, le, lsf, m, s)
    assert np.allclose(out[0], ref[0]) and np.allclose(out[1], ref[1])
    fd_check_ms(lambda mm, ss: mean_moments(shared, beta, le, lsf, mm, ss), m, s, out[3])


# ----------------------------------------------------------------------------- real GP classes

from pirem.gp.exact import ExactGP  # noqa: E402
from pirem.gp.sparse import SparseGP  # noqa: E402


def test_exact_gp_class_monte_carlo_and_fd():
    rng = np.random.default_rng(21)
    D, E, N = 5, 2, 40
    X = rng.normal(size=(N, D))
    Y = np.sin(X @ rng.normal(size=(D, E)))
    lh = random_log_hyp(rng, D, E)
    gp = ExactGP.from_log_hyp(X, Y, lh)
    Kinv = []
    for e in range(E):
        K = kern(X, X, lh[e, :D], lh[e, D]) + np.exp(2 * lh[e, D + 1]) * np.eye(N)
        Kinv.append(_chol_inv(K))
    fake = FakeGP(np.broadcast_to(X, (E, N, D)).copy(),
                  np.array([Kinv[e] @ Y[:, e] for e in range(E)]), np.array(Kinv), lh)
    m, s, _ = random_input(rng, D, 2)
    a = propagate(gp, m, s, derivatives=True)
    b = propagate(fake, m, s, derivatives=True)
    for x, y in zip(a[:3], b[:3]):
        assert rel_err(x, y) < 1e-7
    fd_check_ms(lambda mm, ss: propagate(gp, mm, ss), m, s, a[3])
    # against the class' own predictions by Monte Carlo (mean only, cheap)
    n = 100_000
    rnd = np.flatnonzero(np.diag(s) > 0)
    x = np.tile(m, (n, 1))
    x[:, rnd] += rng.standard_normal((n, rnd.size)) @ np.linalg.cholesky(s[np.ix_(rnd, rnd)]).T
    mu, var = gp.predict(x)
    se = mu.std(0) / np.sqrt(n)
    assert np.all(np.abs(mu.mean(0) - a[0]) < 5 * se)
    dm = mu - mu.mean(0)
    yS = dm[:, :, None] * dm[:, None, :] + np.eye(E)[None] * var[:, :, None]
    assert np.all(np.abs(yS.mean(0) - a[1]) < 5 * yS.std(0) / np.sqrt(n) + 1e-12)


def test_sparse_gp_class_monte_carlo_and_fd():
    rng = np.random.default_rng(22)
    D, E, N, Mi = 4, 3, 80, 15
    X = rng.normal(size=(N, D))
    Y = np.sin(X @ rng.normal(size=(D, E)))
    lh = random_log_hyp(rng, D, E)
    U = rng.normal(size=(Mi, D))
    gp = SparseGP.from_log_hyp(X, Y, lh, U)
    m, s, _ = random_input(rng, D, 1)
    a = propagate(gp, m, s, derivatives=True)
    fd_check_ms(lambda mm, ss: propagate(gp, mm, ss), m, s, a[3])
    n = 100_000
    rnd = np.flatnonzero(np.diag(s) > 0)
    x = np.tile(m, (n, 1))
    x[:, rnd] += rng.standard_normal((n, rnd.size)) @ np.linalg.cholesky(s[np.ix_(rnd, rnd)]).T
    mu, var = gp.predict(x)
    dm = mu - mu.mean(0)
    for y, val in [
        (mu, a[0]),
        (dm[:, :, None] * dm[:, None, :] + np.eye(E)[None] * var[:, :, None], a[1]),
        ((x - m)[:, :, None] * dm[:, None, :], a[2]),
    ]:
        assert np.all(np.abs(y.mean(0) - val) <= 5 * y.std(0) / np.sqrt(n) + 1e-12)


def test_public_import():
    import pirem.gp

    assert pirem.gp.propagate is propagate
