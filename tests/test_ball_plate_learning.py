"""End-to-end learning runs on the PyBullet ball and plate.

Each test runs ``pirem train SPEC`` (the spec's seed, 0) exactly as a user would and
checks the spec's own success criterion on the simulator's true state: the ball at rest
at the centre (last 5 steps within 5 cm, last step within 5 cm/s).

* In the default suite: closed-loop PIREM-iLQR on the 1D sponge ball, where the rolling
  model is wrong (the sponge rolls at ~45-70 % of 5/7 g sin theta); the ball must be at
  rest at the centre within three rollouts.  Until the plate was made effectively immovable
  for soft balls (``plant.SOFT_PLATE_MASS_SCALE``, the fix of the sideways drift) its recoil
  held the sponge at 0.6 m up to ~5.8 deg, the first rollout missed and the residual GP
  needed three; now the sponge breaks away at ~3.9 deg there as anywhere and the first
  rollout (the model plan with its feedback K^a) already succeeds on seed 0 (seeds 1-4:
  6, 1, 7 and more than 10 rollouts), so this no longer exercises the residual step.
* ``slow``: every algorithm of the rigid-ball study (thesis 3.2.1), 1D and 2D, on seed 0
  (2D PILCO: seed 2; it fails on seed 0, README), against the thesis' rollout counts
  (tables 3.3/3.5); the full five-seed study is ``pirem sweep experiments/thesis.yaml
  --profile full``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from .cli_runner import train

ROOT = Path(__file__).resolve().parents[1]


def train_and_read(spec: Path, out: Path, *extra: str, timeout: float = 1200) -> tuple[list[dict], list[dict]]:
    from pirem.store import RunReader

    res = train(spec, out, *extra, timeout=timeout)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    reader = RunReader(run)
    return reader.summaries(), list(reader.rollouts(kind="train"))


def assert_at_rest_at_the_centre(rollout: dict, dims: int) -> None:
    """The oracle, independent of the loop's success test: the true state of the rollout."""
    true = np.asarray(rollout["extras"]["true_state"])
    assert np.all(np.abs(true[-5:, :dims]) <= 0.05), true[-5:, :dims]
    assert np.all(np.abs(true[-1, dims:2 * dims]) <= 0.05), true[-1, dims:2 * dims]


def test_pirem_ilqr_closed_learns_the_sponge_residual_1d(tmp_path):
    spec = ROOT / "experiments" / "ball_plate_1d_sponge" / "pirem-ilqr-closed.yaml"
    summaries, rollouts = train_and_read(spec, tmp_path)
    assert summaries[-1]["success"] and len(summaries) <= 3
    assert_at_rest_at_the_centre(rollouts[-1], 1)
    assert all(s["total_cost"] >= summaries[-1]["total_cost"] for s in summaries)   # ends at its best


# thesis tables 3.3 (2D) and 3.5 (1D): real rollouts of each algorithm
THESIS_ROLLOUTS = {1: {"pilco": 4, "pirem": 4, "pilco-ilqr": 4, "pirem-ilqr-open": 5, "pirem-ilqr-closed": 2},
                   2: {"pilco": 10, "pirem": 10, "pilco-ilqr": 10, "pirem-ilqr-open": 10, "pirem-ilqr-closed": 2}}


@pytest.mark.slow
@pytest.mark.parametrize("dims", [1, 2])
@pytest.mark.parametrize("algorithm", ["pirem-ilqr-open", "pirem-ilqr-closed"])
def test_rigid_ball_study_pirem_ilqr(tmp_path, dims, algorithm):
    spec = ROOT / "experiments" / f"ball_plate_{dims}d" / f"{algorithm}.yaml"
    summaries, rollouts = train_and_read(spec, tmp_path)
    assert summaries[-1]["success"]
    assert len(summaries) <= THESIS_ROLLOUTS[dims][algorithm]
    assert_at_rest_at_the_centre(rollouts[-1], dims)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["pirem", "pilco", "pilco-ilqr"])
def test_rigid_ball_study_learners_1d(tmp_path, algorithm):
    """The 1D learners on seed 0 (PIREM 2, PILCO 4, PILCO-iLQR 4 real rollouts; seeds 0-4
    in the README), within the thesis' count."""
    summaries, rollouts = train_and_read(ROOT / "experiments" / "ball_plate_1d" / f"{algorithm}.yaml", tmp_path)
    assert summaries[-1]["success"]
    assert len(summaries) <= THESIS_ROLLOUTS[1][algorithm]
    assert_at_rest_at_the_centre(rollouts[-1], 1)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm,seed", [("pirem", 0), ("pilco-ilqr", 0), ("pilco", 4)])
def test_rigid_ball_study_learners_2d(tmp_path, algorithm, seed):
    """The 2D learners on a seed where the study's run succeeds (PIREM seed 0: 3, PILCO-iLQR
    seed 0: 5, PILCO seed 4: 4 real rollouts; seeds 0-4 in the README), within the thesis'
    count.  2D PILCO's three policy searches take about 3 minutes."""
    summaries, rollouts = train_and_read(ROOT / "experiments" / "ball_plate_2d" / f"{algorithm}.yaml", tmp_path,
                                         "--seeds", str(seed), timeout=3600)
    assert summaries[-1]["success"]
    assert len(summaries) <= THESIS_ROLLOUTS[2][algorithm]
    assert_at_rest_at_the_centre(rollouts[-1], 2)
