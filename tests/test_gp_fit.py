"""Exact and FITC GP: likelihoods, gradients, predictions and fitting.

Every check compares against an independent oracle written here with plain
numpy/scipy (dense matrices, np.linalg.solve, scipy.stats, finite differences).
"""
import json
import os

# Threaded BLAS is many times slower than one thread for these matrix sizes on a
# shared machine; this only takes effect if numpy is not loaded yet (a conftest.py
# or the environment is the place to set it for the whole suite).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.stats import multivariate_normal  # noqa: E402

from pirem.gp import ExactGP, GPError, SparseGP, fit_gp  # noqa: E402
from pirem.gp.exact import cholesky_jitter, exact_nlml, hyp_penalty  # noqa: E402
from pirem.gp.kernel import se_kernel  # noqa: E402
from pirem.gp.sparse import SparseFitOptions, _FITCObjective, fitc_nlml  # noqa: E402


# ----------------------------------------------------------------- oracles


def k_dense(A, B, log_hyp_e):
    """SE-ARD kernel of one output, written out pointwise (eq. 2.16)."""
    D = A.shape[1]
    ell, sf = np.exp(log_hyp_e[:D]), np.exp(log_hyp_e[D])
    diff = (A[:, None, :] - B[None, :, :]) / ell
    return sf**2 * np.exp(-0.5 * np.sum(diff**2, axis=-1))


def fitc_cov(X, U, log_hyp_e):
    """Dense FITC covariance K_NM K_M^{-1} K_MN + diag(K_NN - Q_NN) + sn^2 I (eq. 2.57)."""
    Kmm = k_dense(U, U, log_hyp_e)
    Knm = k_dense(X, U, log_hyp_e)
    Knn = k_dense(X, X, log_hyp_e)
    Q = Knm @ np.linalg.solve(Kmm, Knm.T)
    return Q + np.diag(np.diag(Knn - Q)) + np.exp(2 * log_hyp_e[-1]) * np.eye(len(X))


def central_fd(f, x, eps=1e-6):
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        g[i] = (f(xp) - f(xm)) / (2 * eps)
    return g


def assert_grad_close(g, fd, tol=1e-6):
    rel = np.linalg.norm(g - fd) / np.linalg.norm(fd)
    assert rel <= tol, rel
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=tol * np.max(np.abs(fd)))


@pytest.fixture
def problem():
    rng = np.random.default_rng(42)
    N, D, E, M = 40, 3, 2, 8
    X = rng.normal(size=(N, D))
    Y = np.column_stack([np.sin(X[:, 0]) + 0.1 * rng.normal(size=N),
                         X[:, 1] * X[:, 2] + 0.2 * rng.normal(size=N)])
    log_hyp = np.column_stack([rng.normal(0.2, 0.3, size=(E, D)),
                               [0.1, -0.2], [-1.5, -2.0]])
    U = rng.normal(size=(M, D))
    return X, Y, log_hyp, U


def sample_gp_data(rng, N, true_log_hyp, low=-3.0, high=3.0):
    E, D = true_log_hyp.shape[0], true_log_hyp.shape[1] - 2
    X = rng.uniform(low, high, size=(N, D))
    Y = np.empty((N, E))
    for e in range(E):
        K = k_dense(X, X, true_log_hyp[e])
        L = np.linalg.cholesky(K + 1e-8 * np.eye(N))
        Y[:, e] = L @ rng.standard_normal(N) + np.exp(true_log_hyp[e, -1]) * rng.standard_normal(N)
    return X, Y


# ----------------------------------------------------------------- kernel


def test_kernel_matches_pointwise_formula(problem):
    X, _, log_hyp, U = problem
    D = X.shape[1]
    K = se_kernel(X, U, log_hyp[:, :D], log_hyp[:, D])
    assert K.shape == (2, len(X), len(U))
    for e in range(2):
        np.testing.assert_allclose(K[e], k_dense(X, U, log_hyp[e]), rtol=1e-12, atol=1e-14)
    # per-output inputs (E, P, D)
    A = np.stack([X, X + 1.0])
    K2 = se_kernel(A, U, log_hyp[:, :D], log_hyp[:, D])
    np.testing.assert_allclose(K2[1], k_dense(X + 1.0, U, log_hyp[1]), rtol=1e-12, atol=1e-14)


# ----------------------------------------------------------------- likelihoods


def test_exact_nlml_equals_gaussian_logpdf(problem):
    X, Y, log_hyp, _ = problem
    gp = ExactGP.from_log_hyp(X, Y, log_hyp)
    ref = -sum(
        multivariate_normal.logpdf(
            Y[:, e], np.zeros(len(X)),
            k_dense(X, X, log_hyp[e]) + np.exp(2 * log_hyp[e, -1]) * np.eye(len(X)))
        for e in range(2)
    )
    assert gp.neg_log_marginal_likelihood() == pytest.approx(ref, rel=1e-10)
    assert np.all(gp.jitter == 0)


@pytest.mark.parametrize("shared", [True, False])
def test_fitc_nlml_equals_dense_logpdf(problem, shared):
    X, Y, log_hyp, U = problem
    Ue = U if shared else np.stack([U, U[::-1] + 0.3])
    sgp = SparseGP.from_log_hyp(X, Y, log_hyp, Ue)
    ref = -sum(
        multivariate_normal.logpdf(Y[:, e], np.zeros(len(X)),
                                   fitc_cov(X, U if shared else Ue[e], log_hyp[e]))
        for e in range(2)
    )
    assert sgp.neg_log_marginal_likelihood() == pytest.approx(ref, rel=1e-9)


def test_exact_gradient_matches_finite_differences(problem):
    X, Y, log_hyp, _ = problem
    _, g, _ = exact_nlml(X, Y, log_hyp)
    fd = central_fd(lambda h: np.sum(exact_nlml(X, Y, h)[0]), log_hyp)
    assert_grad_close(g, fd)


@pytest.mark.parametrize("shared", [True, False])
def test_fitc_gradients_match_finite_differences(problem, shared):
    X, Y, log_hyp, U = problem
    Ue = U if shared else np.stack([U, U[::-1] + 0.3])
    _, gh, gU, _ = fitc_nlml(X, Y, log_hyp, Ue)
    fd_h = central_fd(lambda h: np.sum(fitc_nlml(X, Y, h, Ue)[0]), log_hyp)
    assert_grad_close(gh, fd_h)
    fd_U = central_fd(lambda u: np.sum(fitc_nlml(X, Y, log_hyp, u)[0]), Ue)
    assert_grad_close(np.sum(gU, axis=0) if shared else gU, fd_U)


def test_penalty_gradient_matches_finite_differences(problem):
    X, _, log_hyp, _ = problem
    h = log_hyp.copy()
    h[0, 0] = 6.0  # far above the input scale: penalty active
    h[1, -2], h[1, -1] = 2.0, -6.0  # signal-to-noise ratio e^8 > 500
    log_sx = np.log(np.std(X, axis=0))
    pen, g = hyp_penalty(h, log_sx)
    assert pen[0] > 1.0 and pen[1] > 1.0
    fd = central_fd(lambda x: np.sum(hyp_penalty(x, log_sx)[0]), h, eps=1e-7)
    assert_grad_close(g, fd)


@pytest.mark.fast
@pytest.mark.parametrize("shared", [True, False])
def test_packed_fitc_objective_gradient_matches_finite_differences(problem, shared):
    """The optimiser's vector (hyperparameters, standardised pseudo-inputs): its gradient
    chains the FITC and penalty gradients through the standardisation and, for shared
    pseudo-inputs, the sum over outputs."""
    X, Y, log_hyp, U = problem
    h = log_hyp.copy()
    h[0, 0] = 5.0                       # the length-scale penalty active
    Ue = U if shared else np.stack([U, U[::-1] + 0.3])
    active = np.array([[True, True, False], [True, True, True]])
    sx, mx = np.std(X, axis=0), np.mean(X, axis=0)
    obj = _FITCObjective(X, Y, Ue.shape, sx, mx, SparseFitOptions(shared_inducing=shared), active)
    x = obj.pack(h, Ue)
    h_back, U_back = obj.unpack(x)
    np.testing.assert_allclose(h_back, h, rtol=0, atol=0)
    np.testing.assert_allclose(U_back, Ue, rtol=1e-14, atol=1e-14)
    value, grad = obj(x)
    pen = hyp_penalty(h, np.log(sx), active=active)[0]
    assert value == pytest.approx(np.sum(fitc_nlml(X, Y, h, Ue)[0]) + np.sum(pen), rel=1e-12)
    assert_grad_close(grad, central_fd(lambda z: obj(z)[0], x))


# ----------------------------------------------------------------- predictions


def test_exact_predict_matches_closed_form(problem):
    X, Y, log_hyp, _ = problem
    gp = ExactGP.from_log_hyp(X, Y, log_hyp)
    Xs = np.random.default_rng(1).normal(size=(7, 3))
    mean, var = gp.predict(Xs)
    assert mean.shape == var.shape == (7, 2)
    for e in range(2):
        Ky = k_dense(X, X, log_hyp[e]) + np.exp(2 * log_hyp[e, -1]) * np.eye(len(X))
        ks = k_dense(X, Xs, log_hyp[e])
        np.testing.assert_allclose(mean[:, e], ks.T @ np.linalg.solve(Ky, Y[:, e]), rtol=1e-9, atol=1e-12)
        v = np.exp(2 * log_hyp[e, -2]) - np.sum(ks * np.linalg.solve(Ky, ks), axis=0)
        np.testing.assert_allclose(var[:, e], v, rtol=1e-8, atol=1e-12)


def test_sparse_predict_matches_closed_form(problem):
    X, Y, log_hyp, U = problem
    sgp = SparseGP.from_log_hyp(X, Y, log_hyp, U)
    Xs = np.random.default_rng(2).normal(size=(6, 3))
    mean, var = sgp.predict(Xs)
    for e in range(2):
        Kmm, Kmn = k_dense(U, U, log_hyp[e]), k_dense(U, X, log_hyp[e])
        lam = np.exp(2 * log_hyp[e, -2]) - np.sum(Kmn * np.linalg.solve(Kmm, Kmn), axis=0)
        G = lam + np.exp(2 * log_hyp[e, -1])
        Qm = Kmm + (Kmn / G) @ Kmn.T
        ks = k_dense(U, Xs, log_hyp[e])
        np.testing.assert_allclose(mean[:, e], ks.T @ np.linalg.solve(Qm, Kmn @ (Y[:, e] / G)),
                                   rtol=1e-8, atol=1e-10)
        W = np.linalg.inv(Kmm) - np.linalg.inv(Qm)  # the test is the oracle
        v = np.exp(2 * log_hyp[e, -2]) - np.einsum("mb,mk,kb->b", ks, W, ks)
        np.testing.assert_allclose(var[:, e], v, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("kind", ["exact", "sparse_shared", "sparse_per_output"])
def test_contract_support_beta_W_reproduce_predict(problem, kind):
    X, Y, log_hyp, U = problem
    if kind == "exact":
        gp, P = ExactGP.from_log_hyp(X, Y, log_hyp), len(X)
    elif kind == "sparse_shared":
        gp, P = SparseGP.from_log_hyp(X, Y, log_hyp, U), len(U)
    else:
        gp, P = SparseGP.from_log_hyp(X, Y, log_hyp, np.stack([U, U + 0.5])), len(U)
    assert gp.support.shape == (2, P, 3)
    assert gp.beta.shape == (2, P) and gp.W.shape == (2, P, P)
    assert (gp.input_dim, gp.output_dim, gp.n_data) == (3, 2, len(X))
    np.testing.assert_array_equal(gp.log_hyp, log_hyp)
    np.testing.assert_allclose(gp.W, np.swapaxes(gp.W, 1, 2), atol=0)
    with pytest.raises(ValueError):
        gp.W[0, 0, 0] = 1.0  # read-only
    Xs = np.random.default_rng(3).normal(size=(5, 3))
    mean, var = gp.predict(Xs)
    for e in range(2):
        ks = k_dense(gp.support[e], Xs, log_hyp[e])
        np.testing.assert_allclose(mean[:, e], gp.beta[e] @ ks, rtol=1e-9, atol=1e-12)
        v = np.exp(2 * log_hyp[e, -2]) - np.einsum("pb,pq,qb->b", ks, gp.W[e], ks)
        np.testing.assert_allclose(var[:, e], v, rtol=1e-7, atol=1e-10)
    if kind == "exact":
        Ky = k_dense(X, X, log_hyp[0]) + np.exp(2 * log_hyp[0, -1]) * np.eye(len(X))
        np.testing.assert_allclose(gp.W[0], np.linalg.inv(Ky), rtol=1e-8, atol=1e-10)


def test_sparse_with_training_inputs_as_pseudo_inputs_equals_exact(problem):
    X, Y, log_hyp, _ = problem
    gp = ExactGP.from_log_hyp(X, Y, log_hyp)
    sgp = SparseGP.from_log_hyp(X, Y, log_hyp, X.copy())
    assert np.all(sgp.jitter == 0)
    Xs = np.random.default_rng(4).normal(size=(9, 3))
    m1, v1 = gp.predict(Xs)
    m2, v2 = sgp.predict(Xs)
    np.testing.assert_allclose(m2, m1, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(v2, v1, rtol=1e-6, atol=1e-9)
    assert sgp.neg_log_marginal_likelihood() == pytest.approx(gp.neg_log_marginal_likelihood(), rel=1e-8)


# ----------------------------------------------------------------- fitting


def test_exact_fit_recovers_known_hyperparameters():
    true = np.log(np.array([[1.0, 2.0, 1.0, 0.1],
                            [0.6, 1.5, 0.8, 0.05]]))
    # inputs span ~10 length-scales so that the length-scales are identifiable
    X, Y = sample_gp_data(np.random.default_rng(0), 300, true, -5.0, 5.0)
    gp = ExactGP.fit(X, Y, rng=np.random.default_rng(1), restarts=1)
    ratio = np.exp(gp.log_hyp - true)
    np.testing.assert_allclose(ratio[:, :2], 1.0, atol=0.2)  # length-scales
    np.testing.assert_allclose(ratio[:, -1], 1.0, atol=0.2)  # noise std
    # the fitted optimum is at least as good as the true hyperparameters
    assert gp.neg_log_marginal_likelihood() <= ExactGP.from_log_hyp(X, Y, true).neg_log_marginal_likelihood()


def test_exact_fit_is_deterministic_under_fixed_rng():
    X, Y = sample_gp_data(np.random.default_rng(5), 60, np.log([[1.0, 1.0, 1.0, 0.1]]))
    a = ExactGP.fit(X, Y, rng=np.random.default_rng(7), restarts=2, max_iter=100)
    b = ExactGP.fit(X, Y, rng=np.random.default_rng(7), restarts=2, max_iter=100)
    np.testing.assert_array_equal(a.log_hyp, b.log_hyp)


def test_sparse_fit_learns_pseudo_inputs_and_is_deterministic():
    true = np.log(np.array([[1.0, 1.5, 1.0, 0.1], [0.8, 2.0, 0.5, 0.05]]))
    X, Y = sample_gp_data(np.random.default_rng(3), 200, true)
    kw = dict(n_inducing=15, restarts=0, max_iter=80, init_log_hyp=true + 0.3)
    a = SparseGP.fit(X, Y, rng=np.random.default_rng(9), **kw)
    b = SparseGP.fit(X, Y, rng=np.random.default_rng(9), **kw)
    np.testing.assert_array_equal(a.inducing, b.inducing)
    assert a.inducing.shape == (15, 2)
    # optimisation improved on the random-subset start with the initial hyperparameters
    U0 = X[np.random.default_rng(9).choice(200, size=15, replace=False)]
    start = SparseGP.from_log_hyp(X, Y, true + 0.3, U0).neg_log_marginal_likelihood()
    assert a.neg_log_marginal_likelihood() < start
    # and predicts close to the exact GP with the true hyperparameters
    Xs = np.random.default_rng(4).uniform(-2.5, 2.5, size=(50, 2))
    m_ex, _ = ExactGP.from_log_hyp(X, Y, true).predict(Xs)
    m_sp, v_sp = a.predict(Xs)
    assert np.sqrt(np.mean((m_sp - m_ex) ** 2, axis=0)).max() < 0.15
    assert np.all(v_sp >= 0)
    per = SparseGP.fit(X, Y, rng=np.random.default_rng(9), shared_inducing=False,
                       n_inducing=10, restarts=0, max_iter=20, init_log_hyp=true)
    assert per.inducing.shape == (2, 10, 2) and per.support.shape == (2, 10, 2)


def test_sparse_fit_on_a_subset_conditions_on_all_the_data():
    """``fit_points``: the optimisation sees a random subset (its optimum is the subset's
    FITC optimum), the returned predictor is the FITC posterior of all the data."""
    true = np.log(np.array([[1.0, 1.5, 1.0, 0.1]]))
    X, Y = sample_gp_data(np.random.default_rng(3), 400, true)
    kw = dict(n_inducing=15, restarts=0, max_iter=60, init_log_hyp=true + 0.3)
    gp = SparseGP.fit(X, Y, rng=np.random.default_rng(9), fit_points=120, **kw)
    assert gp.fit_info["fit_points"] == 120 and gp.n_data == 400
    # the predictor: all 400 points with the learned hyperparameters and pseudo-inputs
    Xs = np.random.default_rng(4).uniform(-2.5, 2.5, size=(30, 2))
    m, v = gp.predict(Xs)
    m_all, v_all = SparseGP.from_log_hyp(X, Y, gp.log_hyp, gp.inducing).predict(Xs)
    np.testing.assert_allclose(m, m_all, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v, v_all, rtol=1e-12, atol=1e-12)
    # the optimisation: the same as fitting the subset the rng draws first
    keep = np.sort(np.random.default_rng(9).choice(400, size=120, replace=False))
    sub = SparseGP.fit(X[keep], Y[keep], rng=_after_choice(9, 400, 120), **kw)
    np.testing.assert_array_equal(gp.log_hyp, sub.log_hyp)
    np.testing.assert_array_equal(gp.inducing, sub.inducing)
    # at least as many points as the data: the plain fit
    plain = SparseGP.fit(X[:100], Y[:100], rng=np.random.default_rng(9), **kw)
    capped = SparseGP.fit(X[:100], Y[:100], rng=np.random.default_rng(9), fit_points=100, **kw)
    np.testing.assert_array_equal(plain.log_hyp, capped.log_hyp)


def _after_choice(seed: int, n: int, k: int) -> np.random.Generator:
    """An rng in the state ``default_rng(seed)`` is in after drawing a subset of ``k`` of ``n``."""
    rng = np.random.default_rng(seed)
    rng.choice(n, size=k, replace=False)
    return rng


def test_fit_gp_dispatches_on_data_size():
    X, Y = sample_gp_data(np.random.default_rng(6), 80, np.log([[1.0, 1.0, 1.0, 0.1]]))
    rng = np.random.default_rng(0)
    assert isinstance(fit_gp(X[:40], Y[:40], rng, sparse_above=50, restarts=0, max_iter=30), ExactGP)
    sgp = fit_gp(X, Y, rng, sparse_above=50, n_inducing=10, restarts=0, max_iter=30)
    assert isinstance(sgp, SparseGP) and sgp.n_inducing == 10


def test_snapshots_are_json(problem):
    X, Y, log_hyp, U = problem
    for gp in (ExactGP.from_log_hyp(X, Y, log_hyp), SparseGP.from_log_hyp(X, Y, log_hyp, U)):
        snap = json.loads(json.dumps(gp.to_snapshot()))
        assert snap["kind"] == gp.kind and snap["n_data"] == len(X)
        assert np.allclose(snap["log_hyp"], log_hyp)
        assert snap["nlml"] == pytest.approx(gp.neg_log_marginal_likelihood())
        assert len(snap["jitter"]) == 2
    assert np.allclose(snap["inducing"], U)


# ----------------------------------------------------------------- errors and jitter


def test_nan_and_shape_errors_name_the_problem(problem):
    X, Y, log_hyp, U = problem
    Xb = X.copy()
    Xb[3, 1] = np.nan
    with pytest.raises(GPError, match=r"X contains NaN.*rows 3"):
        ExactGP.from_log_hyp(Xb, Y, log_hyp)
    Yb = Y.copy()
    Yb[5, 0] = np.inf
    with pytest.raises(GPError, match=r"Y contains NaN or inf"):
        ExactGP.fit(X, Yb, rng=np.random.default_rng(0))
    with pytest.raises(GPError, match=r"Y contains NaN"):
        SparseGP.fit(X, Yb, n_inducing=5, rng=np.random.default_rng(0))
    with pytest.raises(GPError, match=r"different numbers of rows"):
        ExactGP.from_log_hyp(X, Y[:-1], log_hyp)
    with pytest.raises(GPError, match=r"log_hyp must have shape"):
        ExactGP.from_log_hyp(X, Y, log_hyp[:, 1:])
    with pytest.raises(GPError, match=r"inducing inputs must have shape"):
        SparseGP.from_log_hyp(X, Y, log_hyp, U[:, :2])
    gp = ExactGP.from_log_hyp(X, Y, log_hyp)
    with pytest.raises(GPError, match=r"query inputs"):
        gp.predict(np.full((2, 3), np.nan))


def test_unfactorisable_kernel_raises_gperror(problem):
    X, Y, log_hyp, _ = problem
    h = log_hyp.copy()
    h[1, -2] = 400.0  # sf^2 overflows to inf
    with pytest.raises(GPError, match=r"output dimension 1"):
        ExactGP.from_log_hyp(X, Y, h)
    bad = np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0])])  # indefinite: no jitter helps
    with pytest.raises(GPError, match=r"output dimension 1.*not positive definite even with jitter"):
        cholesky_jitter(bad)


def test_jitter_only_when_needed_and_recorded(problem):
    X, Y, log_hyp, U = problem
    Udup = np.vstack([U, U[:2]])  # coinciding pseudo-inputs: K_M singular
    sgp = SparseGP.from_log_hyp(X, Y, log_hyp, Udup)
    assert np.all(sgp.jitter > 0)
    assert np.all(sgp.jitter < 1e-6 * np.exp(2 * log_hyp[:, -2]))
    assert np.isfinite(sgp.neg_log_marginal_likelihood())
    assert sgp.to_snapshot()["jitter"] == sgp.jitter.tolist()
    ref = SparseGP.from_log_hyp(X, Y, log_hyp, U)  # duplicates add no information
    np.testing.assert_allclose(sgp.predict(X[:5])[0], ref.predict(X[:5])[0], rtol=1e-4, atol=1e-6)
