"""The store rebuilds the GP of an iteration: predictions equal what the run stored."""
from pathlib import Path

import numpy as np
import pytest

from pirem.algorithms import build_experiment, train
from pirem.algorithms.loop import policy_from_message
from pirem.algorithms.policy_search import predict_trajectory
from pirem.gp import ExactGP, SparseGP
from pirem.spec import parse_spec, spec_data
from pirem.store import RunReader, RunWriter, StoreError, gp_snapshot_of, load_gp

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path, algorithm, **over):
    data = spec_data(ROOT / "experiments" / "pendulum" / f"{algorithm}.yaml").data
    for k, v in over.items():
        data[k] = {**data.get(k, {}), **v} if isinstance(v, dict) else v
    spec = parse_spec(data)
    writer = RunWriter.create(tmp_path / "runs", spec.model_dump(mode="json"), spec.seed)
    exp = build_experiment(spec)
    train(exp, writer)
    return spec, writer.run_dir


def _check_probe(run, k):
    snap = gp_snapshot_of(run, k)
    gp = load_gp(run, k)
    mean, var = gp.predict(np.asarray(snap["probe"]["inputs"]))
    np.testing.assert_allclose(mean, snap["probe"]["mean"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(var, snap["probe"]["var"], rtol=1e-10, atol=1e-12)
    return snap, gp


@pytest.mark.parametrize("sparse", [False, True])
def test_pilco_gp_rebuilt_from_the_store_predicts_the_stored_trajectory(tmp_path, sparse):
    gp_over = {"restarts": 0, "max_iter": 15}
    if sparse:
        gp_over.update(sparse_above=12, n_inducing=6)
    spec, run = _run(tmp_path, "pilco", horizon=8, policy={"n_basis": 4, "max_iter": 4}, gp=gp_over,
                     stop={"max_rollouts": 3})
    reader = RunReader(run)
    for k in (1, 2):
        snap, gp = _check_probe(run, k)
        assert isinstance(gp, SparseGP if (sparse and snap["n_data"] > 12) else ExactGP)
        assert snap["data"]["rollouts"] == [{"iteration": i, "steps": 8} for i in range(k)]
        policy = policy_from_message([m.data for m in reader.messages("/policy", iteration=k)][-1])
        pred = [m.data for m in reader.messages("/prediction", iteration=k)]
        mean = np.array([p["mean"] for p in pred])
        cov = np.array([np.reshape(p["cov"], (2, 2)) for p in pred])
        exp = build_experiment(spec)
        std = np.asarray(spec.start.std_vector())
        m2, c2, _ = predict_trajectory(policy, gp, np.asarray(spec.start.mean), np.diag(std**2), spec.horizon,
                                       exp.algorithm.cost, exp.algorithm.angle_idx)
        np.testing.assert_allclose(m2, mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(c2, cov, rtol=1e-10, atol=1e-12)


def test_residual_gp_with_model_prior_rebuilt_from_the_store(tmp_path):
    spec, run = _run(tmp_path, "pirem-ilqr-closed", horizon=10, gp={"residual_prior": "model", "max_iter": 20},
                     ilqr={"belief_max_iter": 3}, stop={"max_rollouts": 2})
    snap, _ = _check_probe(run, 1)
    assert snap["data"]["kind"] == "residual" and snap["data"]["prior_mean"]["kind"] == "linear"
    with pytest.raises(StoreError, match="stored no GP"):
        load_gp(run, 0)
    with pytest.raises(StoreError, match="no finished iteration 7"):
        load_gp(run, 7)


def test_pirem_gp_on_the_real_state_rebuilt_from_the_store_predicts_the_stored_trajectory(tmp_path):
    """``gp.residual_inputs: state``: the snapshot names the inputs; the rebuilt GP and the
    stored nominal, prior and policy give the stored prediction."""
    spec, run = _run(tmp_path, "pirem", horizon=8, gp={"residual_prior": "model", "residual_inputs": "state",
                                                         "max_iter": 15, "restarts": 0},
                     policy={"n_basis": 4, "max_iter": 3, "approx_max_iter": 3}, stop={"max_rollouts": 2})
    snap, gp = _check_probe(run, 1)
    data = snap["data"]
    assert data["inputs"] == "state" and data["columns"] == ["x0", "x1", "u0"]
    assert data["prior_mean"]["kind"] == "linear"
    reader = RunReader(run)
    pred = [m.data for m in reader.messages("/prediction", iteration=1)]
    policy = policy_from_message([m.data for m in reader.messages("/policy", iteration=1)][-1])
    exp = build_experiment(spec)
    alg = exp.algorithm
    alg.plan(0, [], np.random.default_rng([spec.seed, 0]))       # the nominal trajectory and prior
    m0 = np.asarray(spec.start.mean) - alg.nominal.x_a[0]
    std = np.asarray(spec.start.std_vector())
    mean, cov, _ = predict_trajectory(policy.inner, gp, m0, np.diag(std**2), spec.horizon, alg.cost,
                                      residual=alg.nominal)
    np.testing.assert_allclose(mean, [p["mean"] for p in pred], rtol=1e-10, atol=1e-12)
