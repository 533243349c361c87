"""PILCO (Algorithm 1): transition set, expected cost and its analytic gradient, CLI run."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from .cli_runner import train
from .oracles import fd_m
from .reference import next_state, random_rbf_policy

from pirem.spec import spec_data
from pirem.algorithms.dataset import transition_columns, transition_dataset
from pirem.algorithms.policy_search import expected_cost, predict_trajectory
from pirem.control.trig_cost import TrigSaturatingCost
from pirem.features import augment_moments
from pirem.gp import ExactGP
from pirem.systems import Rollout

ROOT = Path(__file__).resolve().parents[1]
ANG = (1,)


def small_problem(seed=0, N=15, nb=4, sf=0.6, noise=0.05):
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.normal(0, 1, N), rng.normal(0, 1, N)])
    U = rng.uniform(-2, 2, (N, 1))
    Xin = np.column_stack([X, np.sin(X[:, 1]), np.cos(X[:, 1]), U])
    Y = np.column_stack([0.3 * U[:, 0] - 0.2 * np.sin(X[:, 1]), 0.1 * X[:, 0]]) + 0.01 * rng.standard_normal((N, 2))
    lh = np.tile(np.r_[np.log([1.5, 2.0, 1.0, 1.0, 2.0]), np.log(sf), np.log(noise)], (2, 1))
    gp = ExactGP.from_log_hyp(Xin, Y, lh)
    pol = random_rbf_policy(nb, [0.0, 0.0], [1.0, 1.0], [2.0], rng)
    cost = TrigSaturatingCost([0.0, np.pi], [0.1, 1.0], 1.0, ANG)
    return gp, pol, cost


def test_transition_dataset_by_hand():
    x = np.array([[0.0, 0.5], [1.0, 0.7], [0.5, 1.2]])
    u = np.array([[2.0], [-1.0]])
    short = Rollout(x=np.array([[3.0, -1.0], [2.0, -0.5]]), u=np.array([[0.5]]), t=np.arange(2) * 0.1)
    X, Y = transition_dataset([Rollout(x=x, u=u, t=np.arange(3) * 0.1), short], ANG)
    expected_X = np.array([
        [0.0, 0.5, np.sin(0.5), np.cos(0.5), 2.0],
        [1.0, 0.7, np.sin(0.7), np.cos(0.7), -1.0],
        [3.0, -1.0, np.sin(-1.0), np.cos(-1.0), 0.5],
    ])
    expected_Y = np.array([[1.0, 0.2], [-0.5, 0.5], [-1.0, 0.5]])
    np.testing.assert_allclose(X, expected_X, atol=1e-15)
    np.testing.assert_allclose(Y, expected_Y, atol=1e-15)
    assert transition_columns(2, 1, ANG) == ["x0", "x1", "sin(x1)", "cos(x1)", "u0"]


def test_expected_cost_matches_belief_chain():
    """Oracle: pirem.belief.next_state chained step by step, cost on augment_moments."""
    gp, pol, cost = small_problem()
    m0, s0 = np.array([0.1, 0.2]), np.diag([0.02, 0.03])
    m, s, J = m0, s0, 0.0
    for _ in range(6):
        m, s = next_state(m, s, pol, gp, ANG)
        J += cost.sat.expected(*augment_moments(m, s, ANG)[:2])
    assert expected_cost(pol, gp, m0, s0, 6, cost, ANG, gradient=False) == pytest.approx(J, rel=1e-12)
    mean, cov, J2 = predict_trajectory(pol, gp, m0, s0, 6, cost, ANG)
    np.testing.assert_allclose(mean[-1], m, rtol=1e-12)
    np.testing.assert_allclose(cov[-1], s, rtol=1e-10, atol=1e-14)
    assert J2 == pytest.approx(J, rel=1e-12)


def test_expected_cost_with_sparse_gp_matches_belief_chain():
    from pirem.gp import SparseGP

    gp, pol, cost = small_problem(seed=7)
    sgp = SparseGP.from_log_hyp(np.asarray(gp.X), np.asarray(gp.Y), np.asarray(gp.log_hyp), np.asarray(gp.X)[:6] + 0.01)
    m0, s0 = np.array([0.1, 0.0]), np.diag([0.02, 0.01])
    m, s, J = m0, s0, 0.0
    for _ in range(4):
        m, s = next_state(m, s, pol, sgp, ANG)
        J += cost.sat.expected(*augment_moments(m, s, ANG)[:2])
    assert expected_cost(pol, sgp, m0, s0, 4, cost, ANG, gradient=False) == pytest.approx(J, rel=1e-12)


@pytest.mark.parametrize("inputs", ["state", "trig"])
def test_policy_gradient_matches_central_differences(inputs):
    """With the policy on the state and on [dtheta, sin theta, cos theta], through the whole
    belief rollout."""
    gp, pol, cost = small_problem(seed=3)
    if inputs == "trig":
        pol = _trig_input(pol, seed=4)
    m0, s0 = np.array([0.0, 0.1]), np.diag([0.05, 0.05])
    T = 5
    J, g = expected_cost(pol, gp, m0, s0, T, cost, ANG)
    th = pol.get_params()

    def J_at(theta):
        pol.set_params(theta)
        return expected_cost(pol, gp, m0, s0, T, cost, ANG, gradient=False)

    fd = fd_m(J_at, th)
    pol.set_params(th)
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) <= 1e-5


def _trig_input(pol, seed=6):
    """A policy on [dtheta, sin theta, cos theta] with as many centres as ``pol``."""
    from pirem.control.policies import TrigInputPolicy

    rng = np.random.default_rng(seed)
    inner = random_rbf_policy(pol.n_basis, [0.0, 0.3, 0.9], [1.0, 0.3, 0.3], [2.0], rng)
    inner.set_params(np.r_[inner.centres.ravel(), rng.normal(size=pol.n_basis), inner.log_ell.ravel()])
    return TrigInputPolicy(inner, 2, ANG)


@pytest.mark.parametrize("inputs", ["state", "trig"])
def test_expected_cost_against_monte_carlo(inputs):
    """Sample trajectories through the GP (predictive mean + latent variance + noise at
    each step); moment matching must agree within sampling error for a short horizon,
    with the policy on the state and on the angle's sin/cos: the expected cost, and the
    final state's mean and covariance within moment matching's approximation (4-5 % here;
    leaving out the policy's cross-covariance with the state is 7.5 % off)."""
    gp, pol, cost = small_problem(seed=5, sf=0.3, noise=0.03)
    if inputs == "trig":
        pol = _trig_input(pol)
    m0, s0 = np.array([0.0, 0.3]), np.diag([0.01, 0.01])
    T, S = 3, 100000
    rng = np.random.default_rng(0)
    x = rng.multivariate_normal(m0, s0, size=S)
    total = np.zeros(S)
    sn2 = np.exp(2 * np.asarray(gp.log_hyp)[:, -1])
    for _ in range(T):
        u = pol(x)
        inp = np.column_stack([x, np.sin(x[:, 1]), np.cos(x[:, 1]), u])
        mu, var = gp.predict(inp)
        x = x + mu + np.sqrt(var + sn2) * rng.standard_normal(mu.shape)
        total += cost(x)
    J = expected_cost(pol, gp, m0, s0, T, cost, ANG, gradient=False)
    se = total.std() / np.sqrt(S)
    assert abs(J - total.mean()) <= 4 * se + 2e-3 * abs(J)
    mean, cov, _ = predict_trajectory(pol, gp, m0, s0, T, cost, ANG)
    assert np.all(np.abs(mean[-1] - x.mean(0)) <= 0.1 * np.sqrt(np.diag(cov[-1])))
    assert np.linalg.norm(cov[-1] - np.cov(x.T)) <= 0.06 * np.linalg.norm(cov[-1])


def _write_spec(tmp_path, algorithm, **over):
    spec = spec_data(ROOT / "experiments" / "pendulum" / f"{algorithm}.yaml").data
    for k, v in over.items():
        if isinstance(v, dict):
            spec[k] = {**spec.get(k, {}), **v}
        else:
            spec[k] = v
    path = tmp_path / f"{algorithm}.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def assert_policy_search_ran(run, iterations):
    """Every iteration file is there; each learned iteration ran L-BFGS, stored its trace,
    and lowered the predicted cost below that of its initial policy.  Returns the plans."""
    from pirem.store import RunReader

    assert sorted(p.name for p in run.glob("iter_*.mcap")) == [f"iter_{k:03d}.mcap" for k in range(iterations)]
    reader = RunReader(run)
    plans = [s["plan"] for s in reader.summaries()]
    assert len(plans) == iterations
    for k, plan in enumerate(plans):
        if plan["kind"] == "random":
            continue
        trace = list(reader.messages("/policy_search/iteration", iteration=k))
        assert plan["iterations"] >= 1 and len(trace) >= 1, plan
        assert plan["predicted_cost"] < plan["initial_cost"], plan
    assert any(plan["kind"] != "random" for plan in plans)
    return plans


def test_pilco_train_smoke(tmp_path):
    spec = _write_spec(tmp_path, "pilco", horizon=10, policy={"n_basis": 4, "max_iter": 3},
                       gp={"restarts": 0, "max_iter": 20},
                       stop={"max_rollouts": 2, "success": {"last_steps": 5, "dims": [1], "tolerance": 1e-9}})
    proc = train(spec, tmp_path / "runs")
    assert proc.returncode == 0, proc.stderr[-2000:]
    (run,) = list((tmp_path / "runs").iterdir())
    plans = assert_policy_search_ran(run, 2)
    assert [p["kind"] for p in plans] == ["random", "pilco"]


def test_pilco_pendulum_learns(tmp_path):
    """The default suite's check that learning works: PILCO on the pendulum (about 10 s)
    starts from a random rollout and must swing up the real pendulum by learning."""
    from pirem.store import RunReader

    proc = train(ROOT / "experiments" / "pendulum" / "pilco.yaml", tmp_path / "runs")
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = next((tmp_path / "runs").iterdir())
    summaries = RunReader(run).summaries()
    assert summaries[-1]["success"] and len(summaries) >= 2          # the random rollout did not do it
    assert not summaries[0]["success"] and summaries[-1]["plan"]["kind"] == "pilco"
    assert_policy_search_ran(run, len(summaries))


def test_failed_gp_warm_start_is_recorded():
    from pirem.algorithms.loop import Plan, plan_warnings
    from pirem.algorithms.pilco import fit_dynamics_gp
    from pirem.spec import load_spec

    spec = load_spec(ROOT / "experiments" / "pendulum" / "pilco.yaml")
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 5))
    Y = np.column_stack([np.sin(X[:, 0]), 0.5 * X[:, 1]]) + 0.01 * rng.normal(size=(30, 2))
    gp = fit_dynamics_gp(spec, X, Y, rng, previous=np.full((2, 7), np.nan))    # a warm start that cannot work
    assert "NaN" in gp.fit_info["warm_start_failed"]
    assert np.all(np.isfinite(gp.log_hyp))
    (warning,) = plan_warnings(Plan(policy=None, gp_snapshot=gp.to_snapshot()))
    assert warning.startswith("GP warm start from the previous hyperparameters failed")
    ok = fit_dynamics_gp(spec, X, Y, rng, previous=np.asarray(gp.log_hyp))
    assert "warm_start_failed" not in ok.fit_info and plan_warnings(Plan(policy=None, gp_snapshot=ok.to_snapshot())) == []


def test_gp_warm_start_off_fits_as_without_previous_hyperparameters():
    """``gp.warm_start: false``: the fit ignores the previous hyperparameters, so it equals the
    fit without any (same generator state), and it differs from the warm-started fit."""
    from pirem.algorithms.pilco import fit_dynamics_gp
    from pirem.spec import load_spec

    spec = load_spec(ROOT / "experiments" / "pendulum" / "pilco.yaml")
    cold = spec.model_copy(update={"gp": spec.gp.model_copy(update={"warm_start": False, "max_iter": 5})})
    warm = cold.model_copy(update={"gp": cold.gp.model_copy(update={"warm_start": True})})
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 5))
    Y = np.column_stack([np.sin(X[:, 0]), 0.5 * X[:, 1]]) + 0.01 * rng.normal(size=(40, 2))
    previous = np.tile([1.0, 1.0, 1.0, 1.0, 1.0, 0.5, -1.0], (2, 1))
    fresh = fit_dynamics_gp(cold, X, Y, np.random.default_rng(1), None)
    ignored = fit_dynamics_gp(cold, X, Y, np.random.default_rng(1), previous)
    started = fit_dynamics_gp(warm, X, Y, np.random.default_rng(1), previous)
    np.testing.assert_array_equal(ignored.log_hyp, fresh.log_hyp)
    assert not np.allclose(started.log_hyp, fresh.log_hyp)


def test_flat_warm_start_is_redrawn():
    """A previous policy whose basis functions all lie far from the predicted beliefs is flat:
    L-BFGS-B cannot move from it (zero iterations), so the fresh random policy is searched
    instead; an ordinary previous policy is taken as the warm start.  Oracle: the same search
    run by hand from the previous or the fresh parameters."""
    from pirem.algorithms.pilco import optimise_policy, search_from_previous

    gp, pol, cost = small_problem(seed=3)
    m0, s0 = np.array([0.0, 0.1]), np.diag([0.05, 0.05])

    def objective(p):
        return expected_cost(p, gp, m0, s0, 5, cost, ANG)

    def by_hand(theta):
        pol.set_params(theta)
        return optimise_policy(pol, objective, 10).theta

    fresh = pol.get_params().copy()
    previous = fresh + 0.01
    flat = fresh.copy()
    flat[: pol.centres.size] += 1e3                      # every centre 1000 length units away
    warm, fresh_search = by_hand(previous), by_hand(fresh)
    pol.set_params(flat)
    assert optimise_policy(pol, objective, 10).iterations == 0
    pol.set_params(fresh)
    res, was_flat = search_from_previous(pol, previous, objective, 10)
    assert not was_flat
    np.testing.assert_array_equal(res.theta, warm)
    pol.set_params(fresh)
    res, was_flat = search_from_previous(pol, flat, objective, 10)
    assert was_flat
    np.testing.assert_array_equal(res.theta, fresh_search)
    np.testing.assert_array_equal(pol.get_params(), fresh_search)
