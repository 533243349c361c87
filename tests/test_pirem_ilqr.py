"""PIREM-iLQR (Algorithm 4): residual dataset, superposed policy algebra, end-to-end."""
import numpy as np
import pytest

from pirem.algorithms.dataset import residual_dataset
from pirem.algorithms.pirem_ilqr import PiremIlqr, superposed_policy
from pirem.control.policies import SuperposedPolicy, policy_from_dict
from pirem.spec import load_spec, spec_data
from pirem.systems import Rollout, make_system
from tests.cli_runner import train
from tests.test_pilco_ilqr import ROOT, reduced_spec

SPECS = {mode: ROOT / "experiments" / "pendulum" / f"pirem-ilqr-{mode}.yaml" for mode in ("open", "closed")}


def test_residual_dataset():
    rng = np.random.default_rng(0)
    x_a, u_a = rng.normal(size=(4, 2)), rng.normal(size=(3, 1))
    x_r, u_r = rng.normal(size=(4, 2)), rng.normal(size=(3, 1))
    X, Y = residual_dataset([Rollout(x=x_r, u=u_r, t=np.arange(4))], x_a, u_a)
    dx = x_r - x_a
    np.testing.assert_allclose(X[1], np.r_[x_a[1], u_a[1], dx[1], u_r[1] - u_a[1]])
    np.testing.assert_allclose(Y, dx[1:] - dx[:-1])


@pytest.mark.parametrize("closed", [True, False])
def test_superposed_policy_algebra(closed):
    rng = np.random.default_rng(1)
    T, m, n = 5, 1, 2
    x_a, u_a = rng.normal(size=(T + 1, n)), rng.normal(size=(T, m))
    K_a = rng.normal(size=(T, m, n)) if closed else None
    dmu, du_bar, K_r = rng.normal(size=(T + 1, n)), rng.normal(size=(T, m)), rng.normal(size=(T, m, n))
    pol = superposed_policy(x_a, u_a, K_a, dmu, du_bar, K_r, np.array([100.0]))
    assert isinstance(pol, SuperposedPolicy)
    x, t = rng.normal(size=n), 2
    dx = x - x_a[t]
    expect = u_a[t] + du_bar[t] + K_r[t] @ (dx - dmu[t]) + (K_a[t] @ dx if closed else 0.0)
    np.testing.assert_allclose(pol(x, t), expect)
    np.testing.assert_allclose(policy_from_dict(pol.to_dict())(x, t), expect)
    tight = superposed_policy(x_a, u_a, K_a, dmu, du_bar + 50.0, K_r, np.array([1.0]))
    assert tight(x, t) == pytest.approx(1.0)          # the sum is clipped, not the parts


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_first_rollout_is_the_model_plan(mode):
    spec = load_spec(SPECS[mode])
    spec = spec.model_copy(update={"ilqr": spec.ilqr.model_copy(update={"max_iter": 15})})
    _, model = make_system(spec)
    alg = PiremIlqr(spec, model, np.array([5.0]), closed_loop=mode == "closed")
    plan = alg.plan(0, [], np.random.default_rng(0))
    res = alg.nominal()[0]
    x = res.x[4] + np.array([0.3, -0.2])
    K = res.K[4] if mode == "closed" else 0 * res.K[4]
    np.testing.assert_allclose(plan.policy(x, 4), np.clip(res.u[4] + K @ (x - res.x[4]), -5, 5))
    assert plan.policy_search_s > 0


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_train_smoke(tmp_path, mode):
    """Two rollouts always (an unreachable success tolerance): the residual path runs."""
    import yaml

    spec = reduced_spec(SPECS[mode], tmp_path, max_iter=15)
    data = spec_data(spec).data
    data["stop"]["success"]["tolerance"] = 1e-9
    spec.write_text(yaml.safe_dump(data))
    res = train(spec, tmp_path / "runs")
    assert res.returncode == 0, res.stderr
    from pirem.store import RunReader

    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    reader = RunReader(run)
    assert len(reader.rollouts(kind="train")) == 2
    first, second = reader.summaries()
    assert first["plan"]["kind"] == "model-ilqr" and second["plan"]["kind"] == "belief-ilqr"
    assert second["plan"]["iterations"] >= 1 and second["policy_search_s"] > 0 and second["plan"]["gp_fit_s"] > 0
    (gp,) = [m.data for m in reader.messages("/gp", iteration=1)]
    assert gp["n_data"] == 12                       # the residual GP learned from the first rollout's 12 steps
    (plan,) = [m.data for m in reader.messages("/ilqr/trajectory", iteration=1)]
    assert plan["name"] == "residual-belief-plan"
    assert [m.data["kind"] for m in reader.messages("/policy")][-1] == "superposed"


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["open", "closed"])
def test_train_swings_up_within_ten_rollouts(tmp_path, mode):
    res = train(SPECS[mode], tmp_path)
    assert res.returncode == 0, res.stderr
    from pirem.store import RunReader

    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    summaries = RunReader(run).summaries()
    assert summaries[-1]["success"] and len(summaries) <= 10


def deviation_spec(horizon: int = 10, mode: str = "deviation"):
    spec = load_spec(SPECS["closed"])
    return spec.model_copy(update={"horizon": horizon, "ilqr": spec.ilqr.model_copy(
        update={"belief_max_iter": 4, "max_iter": 15, "model_feedback": mode, "belief_feedback": True})})


def trained_plans(spec, iterations: int):
    """The experiment of ``spec``, the plans of its first ``iterations`` iterations and their
    rollouts, each plan executed once (rng ``[0, k]``, as ``train`` draws them)."""
    from pirem.algorithms.build import build_experiment
    from pirem.algorithms.loop import execute

    exp = build_experiment(spec)
    hist, plans = [], []
    for k in range(iterations):
        rng = np.random.default_rng([0, k])
        plans.append(exp.algorithm.plan(k, hist, rng))
        hist.append(execute(exp, plans[-1].policy, rng))
    return exp, plans, hist


def policy_gain(policy, x, t, h: float = 1e-6) -> np.ndarray:
    """``d policy(x, t) / dx`` of a 2-state policy by central differences."""
    return np.stack([(policy(x + h * e, t) - policy(x - h * e, t)) / (2 * h) for e in np.eye(2)], axis=1)


def assert_plan_executes(plan, u_max, horizon: int, gain) -> int:
    """At the predicted mean the executed control is the plan's control; where it is inside the
    box the executed gain is ``gain(t)``.  Returns how many steps were inside the box."""
    c, x_mean = plan.trajectory["u"], plan.prediction[0]
    checked = 0
    for t in range(horizon):
        np.testing.assert_allclose(plan.policy(x_mean[t], t), np.clip(c[t], -u_max, u_max), atol=1e-12)
        if np.all(np.abs(c[t]) < 0.9 * u_max):
            np.testing.assert_allclose(policy_gain(plan.policy, x_mean[t], t), gain(t), rtol=1e-5, atol=1e-8)
            checked += 1
    return checked


def test_model_feedback_on_the_deviation_keeps_the_planned_mean_control_in_the_box():
    """``ilqr.model_feedback: deviation``: at the predicted mean the executed control is the
    plan's control (inside the box), and around it the gain is ``K^a + K^r`` (central differences)."""
    spec = deviation_spec()
    exp, (_, plan), _ = trained_plans(spec, 2)
    res_a = exp.algorithm.nominal()[0]
    assert np.all(np.abs(plan.trajectory["u"]) <= exp.u_max + 1e-12)
    assert_plan_executes(plan, exp.u_max, spec.horizon, lambda t: res_a.K[t] + plan.trajectory["K"][t][:, :2])


def test_learned_feedback_executes_the_belief_gains_alone():
    """``ilqr.model_feedback: learned``: the model plan runs with ``K^a``; a residual plan's executed
    control is the plan's control at the predicted mean and its gain is ``K^r`` alone (central
    differences)."""
    spec = deviation_spec(mode="learned")
    exp, (model_plan, plan), _ = trained_plans(spec, 2)
    res_a = exp.algorithm.nominal()[0]
    np.testing.assert_allclose(policy_gain(model_plan.policy, res_a.x[3], 3), res_a.K[3], rtol=1e-5, atol=1e-8)
    assert assert_plan_executes(plan, exp.u_max, spec.horizon, lambda t: plan.trajectory["K"][t][:, :2]) > 0
    assert not np.allclose(plan.trajectory["K"][:, :, :2], res_a.K)   # not the model's gains


@pytest.mark.parametrize("alg", ["pilco-ilqr", "pirem-ilqr-open", "pirem-ilqr-closed", "deviation", "learned"])
def test_restore_gives_the_uninterrupted_plan(alg):
    """``restore(policy, gp_snapshot)`` (used by ``--resume``) reproduces the warm starts."""
    import json

    from pirem.algorithms.build import build_experiment
    from pirem.algorithms.loop import policy_from_message, policy_message

    if alg in ("deviation", "learned"):
        spec = deviation_spec(mode=alg)
    else:
        spec = load_spec(ROOT / "experiments" / "pendulum" / f"{alg}.yaml")
        spec = spec.model_copy(update={"horizon": 10, "ilqr": spec.ilqr.model_copy(
            update={"belief_max_iter": 4, "max_iter": 15})})
    exp, plans, hist = trained_plans(spec, 3)
    fresh = build_experiment(spec).algorithm
    msg = json.loads(json.dumps(policy_message(plans[1].policy)))      # as stored
    fresh.restore(policy_from_message(msg), json.loads(json.dumps(plans[1].gp_snapshot)))
    again = fresh.plan(2, hist[:2], np.random.default_rng([0, 2]))
    x = np.array([0.3, 1.0])
    for t in (0, 5, 9):
        np.testing.assert_allclose(again.policy(x, t), plans[2].policy(x, t), atol=1e-9)
