"""Belief-space iLQR pieces: batched moments, belief Jacobians, superposition, cost, ilqr(time_varying)."""
import numpy as np
import pytest

from pirem.algorithms.belief_ilqr import BeliefCost, GPBeliefDynamics, ResidualBeliefDynamics, superposed_input
from pirem.control.ilqr import ilqr
from pirem.control.trig_cost import TrigSaturatingCost
from pirem.features import augment_moments
from pirem.gaussian import pack, unpack
from pirem.gp import ExactGP, propagate
from pirem.gp.moments import propagate_batch

from .reference import belief_step


def _gp(rng, N, D, E, scale=0.5):
    X = rng.normal(size=(N, D))
    Y = scale * np.column_stack([np.sin(X @ rng.normal(size=D)) for _ in range(E)])
    lh = np.column_stack([np.log(rng.uniform(0.8, 2.0, size=(E, D))), np.full(E, np.log(0.6)),
                          np.full(E, np.log(0.05))])
    return ExactGP.from_log_hyp(X, Y, lh)


def _spd(rng, n, scale=0.1):
    A = rng.normal(size=(n, n)) * np.sqrt(scale)
    return A @ A.T + 0.01 * np.eye(n)


def _central_fd(f, z, h=1e-6):
    cols = []
    for j in range(z.size):
        e = np.zeros_like(z)
        e[j] = h
        cols.append((f(z + e) - f(z - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def _rel(A, B):
    return np.abs(A - B).max() / max(np.abs(B).max(), 1e-12)


# ------------------------------------------------------------------ batched moments
def test_batch_propagate_matches_propagate_including_singular_inputs():
    rng = np.random.default_rng(0)
    gp = _gp(rng, 25, 5, 2)
    m = rng.normal(size=(4, 5))
    s = np.stack([_spd(rng, 5) for _ in range(4)])
    s[1, 4, :] = s[1, :, 4] = 0.0          # a deterministic input dimension
    s[2] = 0.0                             # a fully deterministic input
    M, S, C = propagate_batch(gp, m, s)
    for i in range(4):
        M1, S1, C1 = propagate(gp, m[i], s[i])
        np.testing.assert_allclose(M[i], M1, atol=1e-12)
        np.testing.assert_allclose(S[i], S1, atol=1e-12)
        np.testing.assert_allclose(C[i], C1, atol=1e-12)


def test_batch_augment_moments_matches_closed_forms():
    """Every row of a batch against the scalar closed forms E[sin x] = e^{-v/2} sin m,
    E[cos x] = e^{-v/2} cos m, var[sin x] = (1 - e^{-2v} cos 2m)/2 - E[sin x]^2,
    cov[sin x, cos x] = e^{-2v} sin(2m)/2 - E[sin x] E[cos x], cov[x_j, sin x_i] = s_ji E[cos x_i]."""
    rng = np.random.default_rng(1)
    m = rng.normal(size=(3, 3))
    s = np.stack([_spd(rng, 3, 0.5) for _ in range(3)])
    M, S, _ = augment_moments(m, s, (0, 2))
    for b in range(3):
        for j, i in enumerate((0, 2)):
            mi, v = m[b, i], s[b, i, i]
            es, ec = np.exp(-v / 2) * np.sin(mi), np.exp(-v / 2) * np.cos(mi)
            ks, kc = 3 + 2 * j, 4 + 2 * j
            np.testing.assert_allclose(M[b, [ks, kc]], [es, ec], atol=1e-13)
            np.testing.assert_allclose(S[b, ks, ks], 0.5 * (1 - np.exp(-2 * v) * np.cos(2 * mi)) - es**2, atol=1e-13)
            np.testing.assert_allclose(S[b, kc, kc], 0.5 * (1 + np.exp(-2 * v) * np.cos(2 * mi)) - ec**2, atol=1e-13)
            np.testing.assert_allclose(S[b, ks, kc], 0.5 * np.exp(-2 * v) * np.sin(2 * mi) - es * ec, atol=1e-13)
            np.testing.assert_allclose(S[b, :3, ks], s[b, :, i] * ec, atol=1e-13)
        np.testing.assert_allclose(S[b, :3, :3], s[b], atol=0)


def test_pack_unpack_batch_roundtrip():
    rng = np.random.default_rng(2)
    m = rng.normal(size=(2, 3))
    s = np.stack([_spd(rng, 3) for _ in range(2)])
    b = pack(m, s)
    np.testing.assert_allclose(b[1], pack(m[1], s[1]))
    m2, s2 = unpack(b)
    np.testing.assert_allclose(m2, m)
    np.testing.assert_allclose(s2, s)


# --------------------------------------------------------------- PILCO belief dynamics
@pytest.mark.parametrize("angles", [(), (1,)])
def test_gp_belief_dynamics_batch_and_jacobians(angles):
    rng = np.random.default_rng(3)
    n, k = 2, 1
    gp = _gp(rng, 30, n + 2 * len(angles) + k, n)
    dyn = GPBeliefDynamics(gp, n, angles)
    b = pack(rng.normal(size=n) * 0.5, _spd(rng, n, 0.05))
    u = np.array([0.3])
    b1, Fb, Fu = dyn.step_packed(b, u)
    np.testing.assert_allclose(b1, belief_step(b, u, gp, angles), atol=1e-12)
    np.testing.assert_allclose(dyn(b[None], u[None])[0], b1, atol=1e-12)
    assert _rel(Fb, _central_fd(lambda z: dyn.step_packed(z, u)[0], b)) <= 1e-6
    assert _rel(Fu, _central_fd(lambda z: dyn.step_packed(b, z)[0], u)) <= 1e-6
    fx, fu = dyn.derivatives(np.stack([b, b]), np.stack([u, u]))
    np.testing.assert_allclose(fx[1], Fb)
    np.testing.assert_allclose(fu[0], Fu)


def test_gp_belief_step_matches_monte_carlo():
    """Moment matching is exact in mean and covariance for Gaussian inputs (no trig features)."""
    rng = np.random.default_rng(4)
    n = 2
    gp = _gp(rng, 20, n + 1, n, scale=0.8)
    m, s, u = np.array([0.2, -0.3]), np.array([[0.20, 0.05], [0.05, 0.10]]), np.array([0.4])
    m1, s1 = unpack(GPBeliefDynamics(gp, n)(pack(m, s)[None], u[None])[0])
    S = 400_000
    x = rng.multivariate_normal(m, s, size=S)
    mean, var = gp.predict(np.column_stack([x, np.full(S, u[0])]))
    sn2 = np.exp(2 * np.asarray(gp.log_hyp)[:, -1])
    x1 = x + mean + rng.standard_normal((S, n)) * np.sqrt(var + sn2)
    np.testing.assert_allclose(x1.mean(0), m1, atol=4e-3)
    np.testing.assert_allclose(np.cov(x1.T), s1, atol=4e-3)


# ------------------------------------------------------------ superposition (closed loop)
def test_superposed_input_formula_and_closed_form():
    rng = np.random.default_rng(5)
    n, k = 2, 1
    x_a, u_a = rng.normal(size=n), rng.normal(size=k)
    Ka, Kc = rng.normal(size=(k, n)), rng.normal(size=(k, n))
    mu, Sig, v = rng.normal(size=n), _spd(rng, n, 0.2), rng.normal(size=k)
    mean, cov = superposed_input(x_a[None], u_a[None], Ka[None], mu[None], Sig[None], v[None])
    mean, cov = mean[0], cov[0]
    np.testing.assert_allclose(mean, np.r_[x_a, u_a, mu, Ka @ mu + v])
    expect = np.zeros((6, 6))
    expect[3:5, 3:5] = Sig
    expect[3:5, 5:] = Sig @ Ka.T
    expect[5:, 3:5] = Ka @ Sig
    expect[5:, 5:] = Ka @ Sig @ Ka.T
    np.testing.assert_allclose(cov, expect, atol=1e-14)
    # Delta u = K_a Delta x + v + K_c (Delta x - mu) is linear in Delta x ~ N(mu, Sig):
    # [Delta x; Delta u] = L Delta x + c with L = [I; K_a + K_c], c = [0; v - K_c mu], so
    # its mean is L mu + c and its covariance L Sig L^T exactly
    mean2, cov2 = superposed_input(x_a[None], u_a[None], Ka[None], mu[None], Sig[None], v[None], Kc[None])
    L = np.vstack([np.eye(n), Ka + Kc])
    c = np.r_[np.zeros(n), v - Kc @ mu]
    np.testing.assert_allclose(mean2[0, :3], np.r_[x_a, u_a], rtol=0, atol=1e-14)
    np.testing.assert_allclose(mean2[0, 3:], L @ mu + c, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cov2[0, 3:, 3:], L @ Sig @ L.T, rtol=1e-12, atol=1e-14)
    assert np.all(cov2[0, :3] == 0) and np.all(cov2[0, :, :3] == 0)     # x^a, u^a are deterministic
    # open loop: Delta u deterministic
    mean3, cov3 = superposed_input(x_a[None], u_a[None], None, mu[None], Sig[None], v[None])
    np.testing.assert_allclose(mean3[0, 5:], v)
    assert np.all(cov3[0, 5:] == 0) and np.all(cov3[0, :3] == 0)


@pytest.mark.parametrize("mode", ["open", "closed", "closed+Kc"])
def test_residual_belief_jacobians_time_varying(mode):
    rng = np.random.default_rng(6)
    n, k, T = 2, 1, 4
    gp = _gp(rng, 30, 2 * n + 2 * k, n, scale=0.3)
    x_a, u_a = rng.normal(size=(T + 1, n)), rng.normal(size=(T, k))
    Ka = rng.normal(size=(T, k, n)) if mode != "open" else None
    Kc = rng.normal(size=(T, k, n)) if mode == "closed+Kc" else None
    dyn = ResidualBeliefDynamics(gp, x_a, u_a, Ka, Kc)
    b, w, t = pack(rng.normal(size=n) * 0.3, _spd(rng, n, 0.05)), rng.normal(size=k), 2
    b1, Fb, Fw = dyn.step_packed(b, w, t)
    np.testing.assert_allclose(dyn(b[None], w[None], np.array([t]))[0], b1, atol=1e-12)
    assert _rel(Fb, _central_fd(lambda z: dyn.step_packed(z, w, t)[0], b)) <= 1e-6
    assert _rel(Fw, _central_fd(lambda z: dyn.step_packed(b, z, t)[0], w)) <= 1e-6
    # a different time index gives different dynamics (time-varying through x^a, u^a)
    assert np.abs(dyn.step_packed(b, w, 0)[0] - b1).max() > 1e-6


# -------------------------------------------------------------------------------- cost
def test_trig_saturating_cost_gradient_and_batch():
    rng = np.random.default_rng(7)
    c = TrigSaturatingCost([0.0, np.pi], [0.1, 1.0], 0.8, (1,))
    m, s = np.array([0.3, 2.6]), _spd(rng, 2, 0.05)
    v, dm, ds = c.expected(m, s, derivatives=True)
    assert v == pytest.approx(c.expected(m[None], s[None])[0], abs=1e-14)
    np.testing.assert_allclose(dm, _central_fd(lambda z: np.array(c.expected(z, s)), m), rtol=1e-6)
    # symmetric perturbation of one off-diagonal entry changes E by 2 ds_01 h
    h = 1e-6
    E = np.zeros((2, 2))
    E[0, 1] = E[1, 0] = h
    fd = (c.expected(m, s + E) - c.expected(m, s - E)) / (2 * h)
    assert fd == pytest.approx(2 * ds[0, 1], rel=1e-6)
    # upright from either side, and the deterministic cost at the target is zero
    assert c(np.array([[0.0, np.pi], [0.0, -np.pi]])) == pytest.approx([0.0, 0.0], abs=1e-12)


def test_belief_cost_derivatives():
    rng = np.random.default_rng(8)
    sat = TrigSaturatingCost([0.0, np.pi], [0.1, 1.0], 1.0, (1,))
    offset = rng.normal(size=(4, 2))
    cost = BeliefCost(sat, 2, variance_weight=0.3, variance_weights=[0.5, 2.0], control_weight=0.1,
                      offset=offset, psd_hessian=False)
    b = np.stack([pack(rng.normal(size=2), _spd(rng, 2, 0.05)) for _ in range(3)])
    u = rng.normal(size=(3, 1))
    t = np.array([0, 1, 2])
    lx, lu, lxx, luu, lux = cost.running_derivatives(b, u, t)
    for i in range(3):
        g = _central_fd(lambda z: cost.running(z[None], u[i][None], t[i:i + 1]), b[i])[0]
        np.testing.assert_allclose(lx[i], g, rtol=1e-6, atol=1e-9)
        H = _central_fd(lambda z: cost._grad(z, t[i]), b[i], h=1e-5)
        np.testing.assert_allclose(lxx[i], 0.5 * (H + H.T), atol=1e-5)
    np.testing.assert_allclose(lu, 0.1 * u)
    np.testing.assert_allclose(luu, 0.1 * np.ones((3, 1, 1)))
    gx, gxx = cost.final_derivatives(b[0])
    gfd = _central_fd(lambda z: cost.final(z[None]), b[0])[0]
    np.testing.assert_allclose(gx, gfd, rtol=1e-6, atol=1e-9)
    psd = BeliefCost(sat, 2, offset=offset)._psd(lxx)
    assert np.linalg.eigvalsh(psd).min() >= -1e-12


def test_belief_cost_final_window_weighs_the_last_states():
    """``final_steps = k``: running steps t > T - k weigh ``final_weight`` (value against the plain
    cost, gradient against central differences); earlier steps are unchanged."""
    rng = np.random.default_rng(9)
    sat = TrigSaturatingCost([0.0, np.pi], [0.1, 1.0], 1.0, (1,))
    T = 6
    offset = rng.normal(size=(T + 1, 2))
    plain = BeliefCost(sat, 2, control_weight=0.1, offset=offset, final_weight=7.0)
    window = BeliefCost(sat, 2, control_weight=0.1, offset=offset, final_weight=7.0, final_steps=3, horizon=T,
                        psd_hessian=False)
    b = np.stack([pack(rng.normal(size=2), _spd(rng, 2, 0.05)) for _ in range(T)])
    u = rng.normal(size=(T, 1))
    t = np.arange(T)
    state = plain.running(b, u, t) - 0.05 * np.sum(u * u, axis=1)          # the state terms alone
    w = np.where(t > T - 3, 7.0, 1.0)                                      # t = 4, 5 and the final x_T
    np.testing.assert_allclose(window.running(b, u, t), w * state + 0.05 * np.sum(u * u, axis=1), rtol=1e-12)
    lx, *_ = window.running_derivatives(b, u, t)
    for i in range(T):
        g = _central_fd(lambda z: window.running(z[None], u[i][None], t[i:i + 1]), b[i])[0]
        np.testing.assert_allclose(lx[i], g, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(window.final(b[:1]), plain.final(b[:1]), rtol=1e-12)


# ------------------------------------------------------------------ ilqr(time_varying)
def test_ilqr_time_varying_matches_lqr_solution():
    """x_{t+1} = x_t + b_t u_t with cost r/2 sum u^2 + q/2 (x_T - 1)^2: closed-form optimum."""
    T, r, q = 6, 0.1, 50.0
    bt = np.linspace(0.5, 1.5, T)

    def dyn(x, u, t):
        return x + bt[np.asarray(t)][:, None] * u

    def dyn_d(x, u, t):
        return np.ones((T, 1, 1)), bt[np.asarray(t)][:, None, None]

    def run(x, u, t):
        return 0.5 * r * np.sum(u**2, axis=1)

    def fin(x):
        return 0.5 * q * (x[:, 0] - 1.0) ** 2

    # optimum: u_t = b_t * lam, lam = q (1 - x_T) / r -> x_T = sum b_t^2 lam
    lam = q / (r + q * np.sum(bt**2))
    u_opt = bt * lam
    for derivs in (dyn_d, None):
        res = ilqr(dyn, run, fin, np.zeros(1), np.zeros((T, 1)), max_iter=50, tol=1e-12,
                   dynamics_derivatives=derivs, time_varying=True)
        np.testing.assert_allclose(res.u[:, 0], u_opt, rtol=1e-6)


def test_gp_belief_dynamics_with_feedback_covariance():
    """belief_feedback: u + K_c (x - mu); K_c = 0 equals the deterministic control."""
    rng = np.random.default_rng(9)
    n, T = 2, 3
    gp = _gp(rng, 30, n + 2 + 1, n)
    b, u, t = pack(np.array([0.1, 0.2]), _spd(rng, n, 0.05)), np.array([0.4]), 1
    same = GPBeliefDynamics(gp, n, (1,), np.zeros((T, 1, n))).step_packed(b, u, t)
    ref = GPBeliefDynamics(gp, n, (1,)).step_packed(b, u)
    for a, r in zip(same, ref):
        np.testing.assert_allclose(a, r, atol=1e-13)
    dyn = GPBeliefDynamics(gp, n, (1,), rng.normal(size=(T, 1, n)))
    b1, Fb, Fu = dyn.step_packed(b, u, t)
    np.testing.assert_allclose(dyn(b[None], u[None], np.array([t]))[0], b1, atol=1e-12)
    assert _rel(Fb, _central_fd(lambda z: dyn.step_packed(z, u, t)[0], b)) <= 1e-6
    assert _rel(Fu, _central_fd(lambda z: dyn.step_packed(b, z, t)[0], u)) <= 1e-6


@pytest.mark.parametrize("state_inputs", [False, True])
def test_residual_linear_prior_mean_jacobians_and_monte_carlo(state_inputs):
    """The residual GP with the linear prior ``G_t [dx; du]``, read at ``[x_a, u_a, dx, du]`` or
    (``state_inputs``) at the real ``[x_a + dx, u_a + du]``: Jacobians against central differences,
    the next belief against Monte Carlo."""
    rng = np.random.default_rng(10)
    n, k, T = 2, 1, 3
    gp = _gp(rng, 25, n + k if state_inputs else 2 * n + 2 * k, n, scale=0.3)
    x_a, u_a = rng.normal(size=(T + 1, n)), rng.normal(size=(T, k))
    Ka, G = rng.normal(size=(T, k, n)), 0.5 * rng.normal(size=(T, n, n + k))
    dyn = ResidualBeliefDynamics(gp, x_a, u_a, Ka, prior=G, state_inputs=state_inputs)
    mu, Sig, w, t = np.array([0.2, -0.1]), np.array([[0.05, 0.01], [0.01, 0.03]]), np.array([0.3]), 1
    b = pack(mu, Sig)
    b1, Fb, Fw = dyn.step_packed(b, w, t)
    np.testing.assert_allclose(dyn(b[None], w[None], np.array([t]))[0], b1, atol=1e-12)
    assert _rel(Fb, _central_fd(lambda z: dyn.step_packed(z, w, t)[0], b)) <= 1e-6
    assert _rel(Fw, _central_fd(lambda z: dyn.step_packed(b, z, t)[0], w)) <= 1e-6
    S = 300_000
    dx = rng.multivariate_normal(mu, Sig, size=S)
    du = dx @ Ka[t].T + (w - u_a[t])
    xi = (np.column_stack([x_a[t] + dx, u_a[t] + du]) if state_inputs else
          np.column_stack([np.tile(x_a[t], (S, 1)), np.tile(u_a[t], (S, 1)), dx, du]))
    mean, var = gp.predict(xi)
    sn2 = np.exp(2 * np.asarray(gp.log_hyp)[:, -1])
    x1 = dx + mean + np.sqrt(var + sn2) * rng.standard_normal((S, n)) + np.column_stack([dx, du]) @ G[t].T
    m1, s1 = unpack(b1)
    np.testing.assert_allclose(x1.mean(0), m1, atol=4e-3)
    np.testing.assert_allclose(np.cov(x1.T), s1, atol=4e-3)


def test_trust_region_term_and_its_derivatives():
    """``proximal_weight``: + w |u - u_ref_t|^2 / 2 per step; its control derivatives
    against central differences of the running cost."""
    rng = np.random.default_rng(3)
    n, m, T = 2, 2, 4
    sat = TrigSaturatingCost([0.0, 0.0], [1.0, 1.0], 0.5, ())
    u_ref = rng.normal(size=(T, m))
    plain = BeliefCost(sat, n, control_weight=0.3)
    trust = BeliefCost(sat, n, control_weight=0.3, u_ref=u_ref, proximal_weight=7.0)
    b = np.stack([pack(rng.normal(size=n) * 0.2, np.diag([0.01, 0.02])) for _ in range(T)])
    u = rng.normal(size=(T, m))
    t = np.arange(T)
    np.testing.assert_allclose(trust.running(b, u, t) - plain.running(b, u, t),
                               3.5 * np.sum((u - u_ref) ** 2, axis=1), rtol=1e-12)
    _, lu, _, luu, _ = trust.running_derivatives(b, u, t)
    h = 1e-6
    for j in range(m):
        e = np.zeros(m)
        e[j] = h
        fd = (trust.running(b, u + e, t) - trust.running(b, u - e, t)) / (2 * h)
        np.testing.assert_allclose(lu[:, j], fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(luu, np.broadcast_to(7.3 * np.eye(m), (T, m, m)))
