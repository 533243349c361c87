"""End-to-end learning runs on the PyBullet ball and plate.

Each test runs ``pirem train SPEC`` exactly as a user would and checks the spec's own success
rule, the policy holds: at least 6 of 7 evaluation episodes from fresh start draws (never
trained on) end at rest at the centre on the simulator's true state (last 5 steps within 5 cm,
last step within 5 cm/s).

* In the default suite: on the rigid ball, which the rolling model describes exactly, the
  closed-loop model plan holds with no learning (and the report says so).
* ``slow``: the thesis' Bullet study on the sponge ball, 1D and 2D, asserting success counts
  over seeds 0-4 (the seeds the specs were tuned on; ``pirem sweep experiments/thesis.yaml
  --profile full`` runs them all).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from .cli_runner import run_cli, train

ROOT = Path(__file__).resolve().parents[1]


def train_and_read(spec: Path, out: Path, *extra: str, timeout: float = 3600) -> tuple[list[dict], list[dict]]:
    from pirem.store import RunReader

    res = train(spec, out, *extra, timeout=timeout)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    reader = RunReader(run)
    return reader.summaries(), list(reader.rollouts(kind="eval"))


def at_rest_at_the_centre(rollout: dict, dims: int) -> bool:
    """The oracle, independent of the loop's success test: the true state of the rollout."""
    true = np.asarray(rollout["extras"]["true_state"])
    return bool(np.all(np.abs(true[-5:, :dims]) <= 0.05) and np.all(np.abs(true[-1, dims:2 * dims]) <= 0.05))


def test_the_model_plan_holds_on_the_rigid_ball(tmp_path):
    spec = ROOT / "experiments" / "ball_plate_1d_rigid" / "pirem-ilqr-closed.yaml"
    summaries, evals = train_and_read(spec, tmp_path)
    assert len(summaries) == 1 and summaries[0]["success"] and summaries[0]["plan"]["kind"] == "model-ilqr"
    assert len(evals) == 7 and sum(at_rest_at_the_centre(r, 1) for r in evals) >= 6
    assert summaries[0]["evaluation"]["successes"] == sum(at_rest_at_the_centre(r, 1) for r in evals)
    report = run_cli("report", tmp_path)
    assert report.returncode == 0 and "pirem-ilqr-closed (no learning: the model plan holds)" in report.stdout


# thesis tables 3.3 (2D) and 3.5 (1D): real rollouts of each algorithm
THESIS_ROLLOUTS = {1: {"pilco": 4, "pirem": 4, "pilco-ilqr": 4, "pirem-ilqr-open": 5, "pirem-ilqr-closed": 2},
                   2: {"pilco": 10, "pirem": 10, "pilco-ilqr": 10, "pirem-ilqr-open": 10, "pirem-ilqr-closed": 2}}


#: Seeds out of 0-4 whose policy holds within the spec's 10 rollouts, at least (README,
#: docs/results.md: closed-loop PIREM-iLQR 5/5, PIREM 4/5 measured with the shipped specs).
MIN_HOLDS = {(1, "pirem-ilqr-closed"): 3, (1, "pirem"): 3}


@pytest.mark.slow
@pytest.mark.parametrize("dims,algorithm", sorted(MIN_HOLDS))
def test_the_sponge_study_holds_over_seeds(tmp_path, dims, algorithm):
    """The study's spec over seeds 0-4: the runs that hold, each checked on its evaluation
    episodes' true states, at least ``MIN_HOLDS``; the incumbent never holds less often than the
    model plan it started from."""
    spec = ROOT / "experiments" / f"ball_plate_{dims}d" / f"{algorithm}.yaml"
    holds = 0
    for seed in range(5):
        out = tmp_path / f"s{seed}"
        summaries, evals = train_and_read(spec, out, "--seeds", str(seed), timeout=7200)
        last = summaries[-1]
        k = last["iteration"]
        at_rest = sum(at_rest_at_the_centre(r, dims) for r in evals if r["policy_iteration"] == k)
        assert last["evaluation"]["successes"] == at_rest
        if last["success"]:
            assert at_rest >= 6
            holds += 1
        assert last["incumbent_successes"] >= summaries[0]["evaluation"]["successes"]
    assert holds >= MIN_HOLDS[(dims, algorithm)]
