"""PILCO-iLQR (Algorithm 3): dataset, executed policy algebra, end-to-end through the CLI."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.cli_runner import train

from pirem.algorithms.dataset import transition_dataset
from pirem.algorithms.pilco_ilqr import PilcoIlqr
from pirem.control.policies import TimeVaryingAffinePolicy, policy_from_dict
from pirem.spec import load_spec, parse_spec, spec_data
from pirem.systems import Rollout

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "experiments" / "pendulum" / "pilco-ilqr.yaml"


def reduced_spec(path: Path, tmp: Path, **ilqr) -> Path:
    """A small, fast variant: short horizon, two rollouts, few iterations."""
    data = spec_data(path).data
    data.update(horizon=12, name=data["name"] + "-smoke")
    data["ilqr"] = {**data["ilqr"], "belief_max_iter": 3, **ilqr}
    data["gp"] = {"restarts": 0, "max_iter": 30}
    data["stop"]["max_rollouts"] = 2
    out = tmp / path.name
    out.write_text(yaml.safe_dump(data))
    return out


def test_transition_dataset_uses_trig_features():
    x = np.array([[0.0, 0.1], [0.5, 0.3], [1.0, 0.8]])
    u = np.array([[1.0], [-1.0]])
    X, Y = transition_dataset([Rollout(x=x, u=u, t=np.arange(3) * 0.1)], (1,))
    np.testing.assert_allclose(X[1], [0.5, 0.3, np.sin(0.3), np.cos(0.3), -1.0])
    np.testing.assert_allclose(Y, np.diff(x, axis=0))


def test_plan_executes_feedforward_plus_mean_feedback():
    spec = load_spec(SPEC)
    spec = parse_spec({**spec.model_dump(mode="json"), "horizon": 8,
                       "ilqr": {**spec.ilqr.model_dump(mode="json"), "belief_max_iter": 3}})
    alg = PilcoIlqr(spec, None, np.array([5.0]))
    rng = np.random.default_rng(0)
    p0 = alg.plan(0, [], rng)                         # random controls
    assert p0.policy_search_s == 0.0 and np.all(np.abs(p0.policy.u_ref) <= 5.0)
    xs = [np.zeros(2)]
    for t in range(8):
        xs.append(xs[-1] + np.array([0.3 * p0.policy.u_ref[t, 0] - 0.1 * xs[-1][1], 0.1 * xs[-1][0]]))
    hist = [Rollout(x=np.array(xs), u=p0.policy.u_ref.copy(), t=np.arange(9) * 0.1)]
    plan = alg.plan(1, hist, rng)
    pol = plan.policy
    assert isinstance(pol, TimeVaryingAffinePolicy)
    mean, cov = plan.prediction
    assert mean.shape == (9, 2) and cov.shape == (9, 2, 2)
    np.testing.assert_allclose(pol.x_ref, mean)
    np.testing.assert_allclose(pol.K, plan.trajectory["K"][:, :, :2])   # mean columns of K
    x = np.array([0.2, -0.1])
    t = 3
    expect = np.clip(plan.trajectory["u"][t] + pol.K[t] @ (x - mean[t]), -5, 5)
    np.testing.assert_allclose(pol(x, t), expect)
    np.testing.assert_allclose(policy_from_dict(pol.to_dict())(x, t), expect)
    assert plan.gp_snapshot["n_data"] == 8 and plan.ilqr_trace and plan.policy_search_s > 0


@pytest.mark.parametrize("hold_s, steps", [(None, 1), (0.5, 5)])
def test_random_rollout_is_per_step_unless_a_hold_is_set(hold_s, steps):
    """Algorithm 3's random controls are i.i.d. per step; ``stop.random_hold_s`` holds each
    level (0.5 s = 5 steps of 0.1 s), with the same uniform draws, one per level."""
    data = load_spec(SPEC).model_dump(mode="json")
    data["stop"]["random_hold_s"] = hold_s
    spec = parse_spec(data)
    u = PilcoIlqr(spec, None, np.array([5.0])).plan(0, [], np.random.default_rng(3)).policy.u_ref[:, 0]
    n_levels = -(-spec.horizon // steps)
    levels = np.random.default_rng(3).uniform(-1.0, 1.0, size=n_levels) * 5.0
    np.testing.assert_array_equal(u, np.repeat(levels, steps)[:spec.horizon])


def test_train_smoke(tmp_path):
    res = train(reduced_spec(SPEC, tmp_path), tmp_path / "runs")
    assert res.returncode == 0, res.stderr
    from pirem.store import RunReader

    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    reader = RunReader(run)
    assert len(reader.rollouts(kind="train")) == 2
    assert list(reader.messages("/ilqr/trajectory"))


@pytest.mark.slow
def test_train_swings_up_within_ten_rollouts(tmp_path):
    res = train(SPEC, tmp_path)
    assert res.returncode == 0, res.stderr
    from pirem.store import RunReader

    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    summaries = RunReader(run).summaries()
    assert summaries[-1]["success"] and len(summaries) <= 10
