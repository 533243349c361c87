"""Evaluation episodes (thesis fig. 3.8): after each iteration the policy runs
``stop.evaluation_episodes`` more times; those rollouts are stored as kind ``eval``, never
enter the training data, and can carry the success test on their mean."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from pirem.algorithms.loop import evaluation_summary, is_success
from pirem.spec import SpecError, load_spec, parse_spec, spec_data
from pirem.store import RunReader
from pirem.systems import Rollout
from tests.stored_runs import trained

ROOT = Path(__file__).resolve().parents[1]
PENDULUM = ROOT / "experiments" / "pendulum" / "pirem-ilqr-open.yaml"
PLATE_1D = ROOT / "experiments" / "ball_plate_1d_rigid" / "pirem-ilqr-closed.yaml"
DT = 0.025


def pendulum_spec(episodes: int):
    """Two never-successful iterations of open-loop PIREM-iLQR on the pendulum, judged on the
    training rollout (the rule that works with any number of evaluation episodes); 20 steps and
    10 belief iLQR iterations: what is stored where does not depend on a converged plan."""
    spec = load_spec(PENDULUM)
    success = spec.stop.success.model_copy(update={"tolerance": 1e-12, "judged_by": "rollout"})
    return spec.model_copy(update={"horizon": 20, "ilqr": spec.ilqr.model_copy(update={"belief_max_iter": 10}),
                                   "stop": spec.stop.model_copy(update={
                                       "max_rollouts": 2, "evaluation_episodes": episodes, "success": success})})


def test_evaluation_episodes_are_stored_as_eval_and_never_become_training_data(tmp_path):
    with_eval = RunReader(trained(tmp_path, pendulum_spec(3), "eval"))
    without = RunReader(trained(tmp_path, pendulum_spec(0), "plain"))

    evals = with_eval.rollouts(kind="eval")
    assert [(r["iteration"], r["episode"], r["policy_iteration"]) for r in evals] == [
        (k, e, k) for k in (0, 1) for e in (1, 2, 3)]
    # their start states are fresh draws (start std 0.1), not the training rollout's
    starts = np.array([r["x"][0] for r in with_eval.rollouts(iteration=0)])
    assert len(np.unique(starts[:, 0])) == 4

    # the training rollouts, the GP's data and the plans are those of the run without evaluation
    train_a, train_b = with_eval.rollouts(kind="train"), without.rollouts(kind="train")
    for a, b in zip(train_a, train_b, strict=True):
        np.testing.assert_array_equal(a["x"], b["x"])
    (gp,) = [m.data for m in with_eval.messages("/gp", iteration=1)]
    assert gp["n_data"] == pendulum_spec(0).horizon            # one training rollout's transitions, no eval
    assert gp["n_data"] == [m.data for m in without.messages("/gp", iteration=1)][0]["n_data"]

    # the summary's final distance is the eval episodes' |theta_T - pi| (success dims [1]; true state)
    for summary in with_eval.summaries():
        ours = [r for r in evals if r["iteration"] == summary["iteration"]]
        d = np.abs(np.angle(np.exp(1j * (np.array([r["extras"]["true_state"][-1][1] for r in ours]) - np.pi))))
        ev = summary["evaluation"]
        assert ev["episodes"] == 3 and ev["successes"] == 0 and ev["failed"] == 0
        assert ev["final_distance_mean"] == pytest.approx(d.mean(), rel=1e-12)
        assert ev["final_distance_std"] == pytest.approx(d.std(), rel=1e-12)
    assert all(s.get("evaluation") is None for s in without.summaries())


def plate_rollout(final_x: float, steps: int, status: str = "ok") -> Rollout:
    """A 1D plate rollout whose true ball comes to rest at ``final_x``."""
    true = np.zeros((steps + 1, 3))
    true[:, 0] = final_x
    return Rollout(x=true.copy(), u=np.zeros((steps, 1)), t=np.arange(steps + 1) * DT,
                   extras={"true_state": true[1:]}, status=status)


def mean_is_success(rollouts, spec) -> bool:
    return evaluation_summary(rollouts, spec)["mean_success"]


def test_mean_success_judges_the_mean_distance_over_the_episodes():
    spec = load_spec(PLATE_1D)
    T = spec.horizon
    # two episodes 8 cm either side of the centre: each fails, and so does their mean distance
    # (8 cm: a ball stuck on one side and one past the centre do not cancel)
    pair = [plate_rollout(0.08, T), plate_rollout(-0.08, T)]
    assert not any(is_success(r, spec) for r in pair) and not mean_is_success(pair, spec)
    # 3 cm on one side and 6 cm on the other: the second fails alone, the mean distance 4.5 cm passes
    assert mean_is_success([plate_rollout(0.03, T), plate_rollout(-0.06, T)], spec)
    # six at the centre and one stuck 0.42 m off: mean 6 cm, fails; 0.28 m off: mean 4 cm, succeeds
    assert not mean_is_success([plate_rollout(0.0, T)] * 6 + [plate_rollout(0.42, T)], spec)
    assert mean_is_success([plate_rollout(0.0, T)] * 6 + [plate_rollout(0.28, T)], spec)
    # an episode the plant ended early fails the mean whatever the others do
    broken = plate_rollout(0.0, T, status="nan")
    assert not mean_is_success([plate_rollout(0.0, T)] * 6 + [broken], spec)
    summary = evaluation_summary([plate_rollout(0.0, T)] * 6 + [broken], spec)
    assert summary["failed"] == 1 and summary["successes"] == 6 and not summary["mean_success"]
    summary = evaluation_summary(pair, spec)
    assert summary["final_distance_mean"] == pytest.approx(0.08) and summary["final_distance_std"] == pytest.approx(0.0)


def test_the_mean_rule_needs_evaluation_episodes():
    data = spec_data(PLATE_1D).data
    data["stop"]["evaluation_episodes"] = 0
    data["stop"]["success"]["judged_by"] = "evaluation_mean"
    with pytest.raises(SpecError, match="evaluation_mean needs evaluation_episodes >= 1"):
        parse_spec(data, "test")


def test_train_prints_the_evaluation_episodes(tmp_path):
    from tests.cli_runner import run_cli

    data = spec_data(ROOT / "experiments" / "pendulum" / "ilqr.yaml").data
    data.update(horizon=20, ilqr={**data["ilqr"], "max_iter": 30})     # the printout needs no converged plan
    data["stop"] = {**data.get("stop", {}), "evaluation_episodes": 2}
    data["stop"]["success"] = {**data["stop"]["success"], "judged_by": "rollout"}
    spec = tmp_path / "ilqr-eval.yaml"
    spec.write_text(yaml.safe_dump(data))
    res = run_cli("train", spec, "--out", tmp_path / "runs")
    assert res.returncode == 0, res.stderr
    (run,) = (tmp_path / "runs").iterdir()
    (summary,) = RunReader(run).summaries()
    ev = summary["evaluation"]
    assert "evaluation: final distance" in res.stdout
    assert f"{ev['final_distance_mean']:.4g} ± {ev['final_distance_std']:.4g}" in res.stdout
    assert f"{ev['successes']}/2" in res.stdout
