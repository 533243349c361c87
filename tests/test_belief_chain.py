"""The blocks of pirem.belief: tangents against central finite differences, moments against
Monte Carlo, and the chained iLQR step's batched Jacobians against one step at a time."""
import numpy as np
import pytest

from pirem.algorithms.belief_ilqr import GPBeliefDynamics, ResidualBeliefDynamics
from pirem.belief import (Belief, Moments, affine_control, constants_first, expected_cost, gp_moments, joint,
                          linear_prior, next_state, policy_moments, policy_step_input, residual_input,
                          superposed_belief, trig_features)
from pirem.control.policies import RBFPolicy, TrigInputPolicy
from pirem.control.squash import squash
from pirem.control.trig_cost import TrigSaturatingCost
from pirem.features import augment
from pirem.gaussian import pack
from pirem.gp import ExactGP
from pirem.gp.moments import se_function_of

from .oracles import mc_check, random_cov, rel_err

pytestmark = pytest.mark.fast

N_SAMPLES = 100_000


def _gp(rng, D, E, N=25):
    X = rng.normal(size=(N, D))
    Y = 0.5 * np.column_stack([np.sin(X @ rng.normal(size=D)) for _ in range(E)])
    lh = np.column_stack([np.log(rng.uniform(0.8, 2.0, size=(E, D))), np.full(E, np.log(0.6)),
                          np.full(E, np.log(0.05))])
    return ExactGP.from_log_hyp(X, Y, lh)


def _gp_mean(g, x):
    """Posterior means ``(S, E)`` of the SE function ``g`` at samples ``x (S, D)`` (oracle)."""
    d = x[:, None, None, :] - g.support[None]                          # (S,E,P,D)
    k = g.sf2[None, :, None] * np.exp(-0.5 * np.einsum("sepd,ed->sep", d * d, g.lam))
    return np.einsum("sep,ep->se", k, g.beta), k


def _gp_sample(g, x, rng):
    """One draw of the GP's latent function value at each sample (mean plus latent noise)."""
    mean, k = _gp_mean(g, x)
    var = g.sf2[None] - np.einsum("sep,epq,seq->se", k, g.W, k)
    return mean + np.sqrt(np.maximum(var, 0.0)) * rng.standard_normal(mean.shape)


class _Family:
    """Gaussians ``N(m0 + A p, s0 + sum_k p_k H_k)`` of ``n`` variables over ``K`` parameters
    ``p``, at ``p = 0`` with their exact tangents (the input of a block under test)."""

    def __init__(self, rng, n, K=3, scale=0.3):
        self.m0 = rng.normal(size=n) * 0.5
        self.s0 = random_cov(rng, n, scale)
        self.A = rng.normal(size=(n, K))
        H = rng.normal(size=(K, n, n)) * 0.05
        self.H = H + H.swapaxes(1, 2)
        self.K = K

    def at(self, p, tangents=False) -> Belief:
        m = self.m0 + self.A @ p
        s = self.s0 + np.tensordot(p, self.H, 1)
        if not tangents:
            return Belief(m[None], s[None])
        return Belief(m[None], s[None], self.A[None].copy(), np.moveaxis(self.H, 0, -1)[None].copy())


def _outputs(out):
    """The arrays of a block's result and the names of their tangents."""
    if isinstance(out, Belief):
        return {"m": (out.m, out.dm), "s": (out.s, out.ds)}
    if isinstance(out, Moments):
        return {"M": (out.M, out.dM), "S": (out.S, out.dS), "C": (out.C, out.dC)}
    return {"c": out}   # (value, tangent) of the expected cost


def _check_tangents(block, fam: _Family, h=1e-6, tol=1e-6):
    """Every output tangent of ``block(fam.at(0))`` against central differences in ``p``."""
    got = _outputs(block(fam.at(np.zeros(fam.K), tangents=True)))
    for name, (value, tangent) in got.items():
        cols = []
        for j in range(fam.K):
            e = np.zeros(fam.K)
            e[j] = h
            hi, lo = (_outputs(block(fam.at(sign * e)))[name][0] for sign in (1.0, -1.0))
            cols.append((hi - lo) / (2 * h))
        fd = np.stack(cols, axis=-1)
        assert tangent.shape == fd.shape, name
        assert rel_err(tangent, fd) < tol, (name, rel_err(tangent, fd))
        np.testing.assert_allclose(value, _outputs(block(fam.at(np.zeros(fam.K))))[name][0], rtol=1e-10, atol=1e-14)


def _policy(rng, n, k=1, N=8):
    return RBFPolicy(rng.normal(size=(N, n)), 0.5 * rng.normal(size=(N, k)), np.log(rng.uniform(0.7, 1.5, (k, n))), 2.0)


def _without_params(policy):
    """The policy's blocks with zero raw-parameter tangents: the input tangents alone count."""
    return lambda x: policy_moments(policy, _padded(x, policy.n_raw)) if x.tangents else policy_moments(policy, x)


def _padded(x: Belief, n_raw: int) -> Belief:
    """Tangents of ``x`` behind ``n_raw`` zero columns (the policy's raw parameters come first)."""
    B, n, K = x.dm.shape
    dm = np.concatenate([np.zeros((B, n, n_raw)), x.dm], axis=2)
    ds = np.concatenate([np.zeros((B, n, n, n_raw)), x.ds], axis=3)
    return Belief(x.m, x.s, dm, ds)


def _strip(out, n_raw):
    """Drop the raw-parameter columns of a block result's tangents."""
    if isinstance(out, Moments):
        return Moments(out.M, out.S, out.C, *(None if d is None else d[..., n_raw:] for d in (out.dM, out.dS, out.dC)))
    return Belief(out.m, out.s, None if out.dm is None else out.dm[..., n_raw:],
                  None if out.ds is None else out.ds[..., n_raw:])


# ------------------------------------------------------------------ local Jacobians (finite differences)
def test_trig_and_joint_tangents():
    rng = np.random.default_rng(1)
    fam = _Family(rng, 3)
    _check_tangents(lambda x: trig_features(x, (0, 2)), fam)
    other = Moments(np.array([[0.3]]), np.array([[[0.2]]]), np.array([[[0.01], [0.02], [0.03]]]),
                    np.ones((1, 1, 3)), np.ones((1, 1, 1, 3)), np.ones((1, 3, 1, 3)))
    got = joint(fam.at(np.zeros(3), tangents=True), other)
    np.testing.assert_array_equal(got.ds[0, 3, :3], other.dC[0, :, 0])
    np.testing.assert_array_equal(got.s[0, :3, 3], other.C[0, :, 0])


def _batch(fams, tangents=True) -> Belief:
    """The Gaussians of several families at ``p = 0`` as one batch."""
    parts = [f.at(np.zeros(f.K), tangents=tangents) for f in fams]
    return Belief(*(np.concatenate(a) for a in zip(*((p.m, p.s, p.dm, p.ds) for p in parts))))


def test_trig_features_without_angles_and_batched_tangents():
    """The trig block pushes only the features' Jacobians: without angles it is the state
    (its tangents against central differences), and a batch's tangents are each Gaussian's
    alone; the expected cost's batched tangents likewise."""
    rng = np.random.default_rng(11)
    fam = _Family(rng, 3)
    _check_tangents(lambda x: trig_features(x, ()), fam)
    x = fam.at(np.zeros(3), tangents=True)
    y = trig_features(x, ())
    np.testing.assert_allclose(y.ds, x.ds, rtol=1e-15, atol=0)
    fams = [_Family(rng, 3) for _ in range(3)]
    batch = _batch(fams)
    sat = TrigSaturatingCost([0.0, np.pi, 0.0], [1.0, 0.5, 0.2], 0.7, (0, 2)).sat
    yb = trig_features(batch, (0, 2))
    cb = expected_cost(sat, yb)
    for i, f in enumerate(fams):
        one = f.at(np.zeros(3), tangents=True)
        alone = trig_features(one, (0, 2))
        for got, want in ((yb.m, alone.m), (yb.s, alone.s), (yb.dm, alone.dm), (yb.ds, alone.ds)):
            np.testing.assert_allclose(got[i], want[0], rtol=1e-13, atol=1e-15)
        c, dc = expected_cost(sat, alone)
        np.testing.assert_allclose(cb[0][i], c[0], rtol=1e-13)
        np.testing.assert_allclose(cb[1][i], dc[0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("k", [1, 2])
def test_policy_tangents_on_state_and_on_features(k):
    rng = np.random.default_rng(2 + k)
    pol = _policy(rng, 2, k)
    fam = _Family(rng, 2)
    _check_tangents(lambda x: _strip(_without_params(pol)(x), pol.n_raw), fam)
    tpol = TrigInputPolicy(_policy(rng, 3, k), 2, (1,))

    def on_features(x):
        y = trig_features(x if not x.tangents else _padded(x, tpol.n_raw), (1,))
        return _strip(policy_moments(tpol, y, on_features=True), tpol.n_raw) if x.tangents else \
            policy_moments(tpol, y, on_features=True)

    _check_tangents(on_features, fam)


def test_affine_control_and_constants_tangents():
    rng = np.random.default_rng(5)
    fam = _Family(rng, 2)
    Km, Kd = rng.normal(size=(1, 1, 2)), rng.normal(size=(1, 1, 2))
    v = np.array([[0.4]])
    _check_tangents(lambda x: affine_control(x, v, np.zeros((1, 1, 3)) if x.tangents else None, Km, Km + Kd), fam)
    _check_tangents(lambda x: constants_first(np.array([[1.0, -2.0]]), x), fam)


def test_gp_prior_and_next_state_tangents():
    rng = np.random.default_rng(6)
    g = se_function_of(_gp(rng, 4, 2))
    fam = _Family(rng, 4, scale=0.2)
    _check_tangents(lambda z: gp_moments(g, z), fam)
    _check_tangents(lambda z: gp_moments(g, z, np.arange(2)), fam)
    G = rng.normal(size=(1, 2, 3)) * 0.3
    _check_tangents(lambda z: linear_prior(gp_moments(g, z), z, G, slice(1, 4), slice(1, 3)), fam)
    x_rows = np.arange(2)
    _check_tangents(lambda z: next_state(z.take(x_rows), gp_moments(g, z, x_rows), g.sn2), fam)


def test_expected_cost_tangent():
    rng = np.random.default_rng(7)
    fam = _Family(rng, 4)
    sat = TrigSaturatingCost([0.0, np.pi], [1.0, 0.5], 0.7, (1,)).sat
    _check_tangents(lambda y: expected_cost(sat, y), fam)


def test_chained_steps_tangents():
    """The combinators: policy search's transition input and PIREM's residual input."""
    rng = np.random.default_rng(8)
    pol = _policy(rng, 2)
    fam = _Family(rng, 2)
    for block in (lambda x: policy_step_input(pol, x, (1,))[0], lambda x: policy_step_input(pol, x, (1,))[1],
                  lambda x: residual_input(pol, x, np.array([0.2, 0.1]), np.array([0.3]), np.array([0.1]))[0]):
        _check_tangents(lambda x: _strip(block(_padded(x, pol.n_raw)), pol.n_raw) if x.tangents else block(x), fam)


# ------------------------------------------------------------------ moments (Monte Carlo)
def _samples(rng, x: Belief, n=N_SAMPLES):
    return rng.multivariate_normal(x.m[0], x.s[0], size=n)


def test_trig_and_affine_moments_monte_carlo():
    rng = np.random.default_rng(10)
    x = _Family(rng, 3, scale=0.5).at(np.zeros(3))
    xs = _samples(rng, x)
    y = trig_features(x, (0, 2))
    mc_check(xs, augment(xs, (0, 2)), y.m[0], y.s[0], y.s[0, :3])
    Km, Kd, v = rng.normal(size=(1, 2, 3)), rng.normal(size=(1, 2, 3)), np.array([[0.1, -0.3]])
    j = affine_control(x, v, None, Km, Km + Kd)
    us = xs @ Km[0].T + v + (xs - x.m) @ Kd[0].T
    mc_check(xs, us, j.m[0, 3:], j.s[0, 3:, 3:], j.s[0, :3, 3:])


def test_policy_moments_monte_carlo():
    """The RBF network's moments are exact; the squashing acts on the Gaussian of
    ``[x; pi~(x)]`` with those moments (moment matching, eq. 2.40): both by Monte Carlo."""
    rng = np.random.default_rng(11)
    pol = _policy(rng, 2, 2)
    x = _Family(rng, 2, scale=0.4).at(np.zeros(3))
    xs = _samples(rng, x)
    offset = np.array([0.2, -0.1])
    Mp, Sp, Cp, _, _ = pol._prelim(x.m[0], x.s[0], False)
    mc_check(xs, pol._prelim_eval(xs), Mp, Sp, Cp)
    u = policy_moments(pol, x, offset=offset)
    xp = rng.multivariate_normal(np.r_[x.m[0], Mp + offset], np.block([[x.s[0], Cp], [Cp.T, Sp]]), size=N_SAMPLES)
    mc_check(xp[:, :2], squash(xp[:, 2:], pol.u_max), u.M[0], u.S[0], u.C[0])


def test_gp_prior_and_next_state_moments_monte_carlo():
    """GP moments (latent function drawn at each sample), its linear prior and the next belief."""
    rng = np.random.default_rng(12)
    g = se_function_of(_gp(rng, 4, 2))
    z = _Family(rng, 4, scale=0.4).at(np.zeros(3))
    zs = _samples(rng, z, 50_000)
    f = gp_moments(g, z)
    fs = _gp_sample(g, zs, rng)
    mc_check(zs, fs, f.M[0], f.S[0], f.C[0])
    G = rng.normal(size=(1, 2, 3)) * 0.5
    p = linear_prior(f, z, G, slice(1, 4), slice(1, 3))
    mc_check(zs[:, 1:3], fs + zs[:, 1:] @ G[0].T, p.M[0], p.S[0], p.C[0])
    x_rows = np.arange(2)
    nxt = next_state(z.take(x_rows), gp_moments(g, z, x_rows), np.zeros(2))
    xs1 = zs[:, :2] + fs
    mc_check(xs1, xs1, nxt.m[0], nxt.s[0], nxt.s[0])


def test_expected_cost_monte_carlo():
    """``E[c(y)]`` of the saturating cost for ``y`` Gaussian with the trig features' moments."""
    rng = np.random.default_rng(13)
    cost = TrigSaturatingCost([0.0, np.pi], [1.0, 0.5], 0.7, (1,))
    x = _Family(rng, 2, scale=0.4).at(np.zeros(3))
    y = trig_features(x, (1,))
    c, _ = expected_cost(cost.sat, y)
    vals = cost.sat(_samples(rng, y))   # on the Gaussian of the features (eq. 2.50, moment matching)
    assert abs(vals.mean() - c[0]) < 5 * vals.std() / np.sqrt(vals.size)


# ------------------------------------------------------------------ the iLQR step: a trajectory at once
def _beliefs(rng, n, T):
    return np.stack([pack(0.1 * rng.normal(size=n), random_cov(rng, n, 0.1)) for _ in range(T)])


def test_belief_dynamics_derivatives_batched_equal_single_steps():
    """Jacobians of a whole trajectory in one batched pass equal, bit for bit, those of each
    step alone (which tests/test_belief_ilqr.py checks against finite differences), also where
    a step's feedback is zero and its control deterministic while the others' are not."""
    rng = np.random.default_rng(14)
    n, k, T = 2, 1, 4
    K_c = 0.3 * rng.normal(size=(T, k, n))
    K_c[1] = 0.0
    dyn = GPBeliefDynamics(_gp(rng, n + 2 + k, n), n, (1,), K_c=K_c)
    b, u = _beliefs(rng, n, T), rng.normal(size=(T, k)) * 0.3
    xa, ua = 0.1 * rng.normal(size=(T + 1, n)), 0.2 * rng.normal(size=(T, k))
    res = ResidualBeliefDynamics(_gp(rng, 2 * n + 2 * k, n), xa, ua, K_a=rng.normal(size=(T, k, n)),
                                 prior=0.2 * rng.normal(size=(T, n, n + k)))
    real = ResidualBeliefDynamics(_gp(rng, n + k, n), xa, ua, K_a=rng.normal(size=(T, k, n)),
                                  prior=0.2 * rng.normal(size=(T, n, n + k)), state_inputs=True)
    for d in (dyn, res, real):
        fx, fu = d.derivatives(b, u, np.arange(T))
        assert fx.flags["C_CONTIGUOUS"] and fu.flags["C_CONTIGUOUS"]
        for t in range(T):
            b1, Fb, Fu = d.step_packed(b[t], u[t], t)
            np.testing.assert_array_equal(fx[t], Fb)
            np.testing.assert_array_equal(fu[t], Fu)
            np.testing.assert_allclose(d(b[t:t + 1], u[t:t + 1], [t])[0], b1, rtol=1e-11, atol=1e-15)


def test_gp_moments_with_tangents_match_each_input_as_alone():
    """A batch whose inputs differ in their deterministic dimensions: with tangents every
    input's moments and tangents are those it has alone, bit for bit."""
    rng = np.random.default_rng(16)
    g = se_function_of(_gp(rng, 4, 2))
    fam = _Family(rng, 4, scale=0.3)
    one = [fam.at(rng.normal(size=3) * 0.01, tangents=True) for _ in range(3)]
    one[1].s[0, 3, :] = one[1].s[0, :, 3] = 0.0          # its last input deterministic
    one[1].ds[0, 3, :] = one[1].ds[0, :, 3] = 0.0
    batch = Belief(*(np.concatenate([getattr(x, f) for x in one]) for f in ("m", "s", "dm", "ds")))
    f = gp_moments(g, batch)
    for i, x in enumerate(one):
        fi = gp_moments(g, x)
        for name in ("M", "S", "C", "dM", "dS", "dC"):
            np.testing.assert_array_equal(getattr(f, name)[i], getattr(fi, name)[0])


def test_superposed_belief_is_the_residual_input_moments():
    """Monte Carlo of ``[x^a, u^a, dx, K_a dx + v + K_c (dx - mu)]``."""
    rng = np.random.default_rng(15)
    x = _Family(rng, 2, scale=0.4).at(np.zeros(3))
    xs = _samples(rng, x)
    Ka, Kc, v = rng.normal(size=(1, 1, 2)), rng.normal(size=(1, 1, 2)), np.array([[0.2]])
    z = superposed_belief(np.array([[1.0, 2.0]]), np.array([[0.5]]), x, v, None, Ka, Kc)
    dus = xs @ Ka[0].T + v + (xs - x.m) @ Kc[0].T
    ys = np.concatenate([xs, dus], axis=1)
    mc_check(xs, ys, z.m[0, 3:], z.s[0, 3:, 3:], z.s[0, 3:5, 3:])
    np.testing.assert_array_equal(z.m[0, :3], [1.0, 2.0, 0.5])
    assert not z.s[0, :3].any() and not z.s[0, :, :3].any()
