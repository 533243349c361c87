"""RBF policy with per-control state subsets (``policy.input_groups``): each control is the
policy on its own states, its moments are that policy's, and policy search leaves the
ignored length-scales alone."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from .oracles import random_cov

from pirem.algorithms.pilco import init_policy, optimise_policy, policy_input_mask
from pirem.control.policies import RBFPolicy, policy_from_dict
from pirem.gp.exact import IGNORED_SCALE, pin_inactive
from pirem.spec import SpecError, load_spec, spec_data

ROOT = Path(__file__).resolve().parents[1]
AXES = ([0, 2, 4], [1, 3, 5])  # the 2D plate: [x, vx, theta_x] and [y, vy, theta_y]


def masked_policy(seed=0, N=6):
    rng = np.random.default_rng(seed)
    active = np.zeros((2, 6), dtype=bool)
    for a, idx in enumerate(AXES):
        active[a, idx] = True
    scale = rng.uniform(0.3, 2.0, 6)
    log_ell = pin_inactive(np.log(rng.uniform(0.5, 1.5, (2, 6))), active, scale)
    return RBFPolicy(rng.normal(size=(N, 6)), 0.5 * rng.normal(size=(N, 2)), log_ell, [0.3, 0.2], active=active), rng


def axis_policy(pol, a):
    """Control ``a`` as a policy on its own states only (the oracle)."""
    idx = AXES[a]
    return RBFPolicy(pol.centres[:, idx], pol.targets[:, [a]], pol.log_ell[[a]][:, idx], pol.u_max[[a]])


def test_each_control_is_the_policy_on_its_own_states():
    pol, rng = masked_policy()
    X = 1.5 * rng.normal(size=(20, 6))
    U = pol(X)
    for a, idx in enumerate(AXES):
        np.testing.assert_allclose(U[:, a], axis_policy(pol, a)(X[:, idx])[:, 0], rtol=1e-9, atol=1e-12)
    X2 = X.copy()
    X2[:, AXES[1]] += rng.normal(size=(20, 3))  # the y axis moves: u_x does not
    np.testing.assert_allclose(pol(X2)[:, 0], U[:, 0], rtol=1e-12, atol=1e-14)


def test_moments_are_the_axis_policies_moments():
    """Per control, ``(M, S, cov[x_A, u])`` equal the axis policy's on the marginal of its
    states ``A``; the other states' covariance with ``u`` is the Gaussian regression
    ``s_BA s_AA^{-1} cov[x_A, u]`` (``u`` depends on ``x_A`` alone)."""
    pol, rng = masked_policy(1)
    m = 0.5 * rng.normal(size=6)
    s = random_cov(rng, 6, 0.4)
    M, S, C = pol.moments(m, s)
    for a, idx in enumerate(AXES):
        Ma, Sa, Ca = axis_policy(pol, a).moments(m[idx], s[np.ix_(idx, idx)])
        np.testing.assert_allclose(M[a], Ma[0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(S[a, a], Sa[0, 0], rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(C[idx, a], Ca[:, 0], rtol=1e-8, atol=1e-13)
        other = AXES[1 - a]
        regress = s[np.ix_(other, idx)] @ np.linalg.solve(s[np.ix_(idx, idx)], Ca[:, 0])
        np.testing.assert_allclose(C[other, a], regress, rtol=1e-7, atol=1e-12)


def test_policy_search_holds_the_ignored_length_scales():
    """L-BFGS-B on a separable quadratic: the free parameters reach their minimiser, the
    fixed ones (``fixed_params``) do not move."""
    pol, rng = masked_policy(2)
    theta0 = pol.get_params()
    fixed = pol.fixed_params()
    assert fixed.sum() == 6 and fixed[-12:].tolist() == (~pol.active).ravel().tolist()
    goal = theta0 + 0.3 * rng.normal(size=theta0.size)

    def objective(p):
        d = p.get_params() - goal
        return 0.5 * float(d @ d), d

    optimise_policy(pol, objective, 50)
    theta = pol.get_params()
    np.testing.assert_array_equal(theta[fixed], theta0[fixed])
    np.testing.assert_allclose(theta[~fixed], goal[~fixed], atol=1e-6)


def plate_spec(tmp_path, name="pilco", **policy):
    """``experiments/ball_plate_2d_rigid/<name>.yaml`` with ``policy`` keys set."""
    data = spec_data(ROOT / f"experiments/ball_plate_2d_rigid/{name}.yaml").data
    data["policy"] = {**data.get("policy", {}), **policy}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_mask_serialises_and_the_spec_builds_it(tmp_path):
    pol, _ = masked_policy(3)
    back = policy_from_dict(pol.to_dict())
    np.testing.assert_array_equal(back.active, pol.active)
    np.testing.assert_array_equal(back.fixed_params(), pol.fixed_params())
    groups = [{"controls": [a], "states": idx} for a, idx in enumerate(AXES)]
    spec = load_spec(plate_spec(tmp_path, input_groups=groups))
    u_max = np.array([0.0026, 0.0026])
    mask = policy_input_mask(spec, u_max)
    np.testing.assert_array_equal(mask, [[True, False, True, False, True, False],
                                         [False, True, False, True, False, True]])
    states = np.random.default_rng(0).normal(size=(50, 6)) * [0.3, 0.4, 0.1, 0.2, 0.02, 0.03]
    pol = init_policy(spec, states, u_max, np.random.default_rng(1))
    np.testing.assert_allclose(pol.log_ell[~mask], np.log(IGNORED_SCALE * np.tile(states.std(0), (2, 1))[~mask]))
    X = states[:10]
    moved = X.copy()
    moved[:, AXES[1]] += np.random.default_rng(2).normal(size=(10, 3)) * states.std(0)[AXES[1]]
    np.testing.assert_allclose(pol(moved)[:, 0], pol(X)[:, 0], rtol=1e-12, atol=1e-15)  # u_x ignores the y axis


@pytest.mark.parametrize("groups, expected", [
    ([{"controls": [2], "states": [0]}], "distinct control indices in [0, 2)"),
    ([{"controls": [0], "states": [0]}, {"controls": [0], "states": [1]}], "distinct control indices"),
    ([{"controls": [0], "states": [6]}], "state indices in [0, 6)"),
    ([{"controls": [0], "state": [0]}], "state"),
])
def test_bad_groups_are_named(tmp_path, groups, expected):
    with pytest.raises(SpecError, match="input_groups") as err:
        load_spec(plate_spec(tmp_path, input_groups=groups))
    assert expected in str(err.value)


def test_groups_belong_to_the_rbf_learners(tmp_path):
    with pytest.raises(SpecError, match="input_groups shapes the RBF policy of pilco and pirem"):
        load_spec(plate_spec(tmp_path, "pilco-ilqr", input_groups=[{"controls": [0], "states": [0]}]))


def test_parameter_derivatives_of_a_masked_policy_match_finite_differences():
    pol, rng = masked_policy(4)
    m = 0.5 * rng.normal(size=6)
    s = random_cov(rng, 6, 0.4)
    _, _, _, d = pol.moments(m, s, param_derivatives=True)
    theta = pol.get_params()
    free = np.flatnonzero(~pol.fixed_params())
    h = 1e-6
    for k in rng.choice(free, size=12, replace=False):
        out = []
        for sign in (1, -1):
            th = theta.copy()
            th[k] += sign * h
            pol.set_params(th)
            out.append(pol.moments(m, s))
        pol.set_params(theta)
        for i, ana in enumerate((d.dMdp, d.dSdp, d.dCdp)):
            fd = (out[0][i] - out[1][i]) / (2 * h)
            np.testing.assert_allclose(ana[..., k], fd, rtol=1e-5, atol=1e-9)
