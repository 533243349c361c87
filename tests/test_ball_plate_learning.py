"""End-to-end learning runs on the PyBullet ball and plate.

Each test runs ``pirem train SPEC`` (the spec's seed, 0, unless it names one) exactly as a user would and
checks the spec's own success criterion on the simulator's true state: the ball at rest
at the centre (last 5 steps within 5 cm, last step within 5 cm/s).

* In the default suite: PILCO on the 1D rigid-ball plate of the study (seed 3), which must
  learn from its random first rollout to bring the ball to rest within the thesis' 4
  rollouts with the cost falling; and closed-loop PIREM-iLQR on the 1D sponge ball, where
  the rolling model is wrong (the sponge rolls at ~45-70 % of 5/7 g sin theta), at rest
  within three rollouts.  Since the plate is effectively immovable for soft balls
  (``plant.SOFT_PLATE_MASS_SCALE``, the fix of the sideways drift) the sponge breaks away at
  ~3.9 deg wherever it sits and the model plan with its feedback K^a already succeeds on
  seed 0 (seeds 1-4: 6, 1, 7 and more than 10 rollouts); before, the plate's recoil held it
  at 0.6 m up to ~5.8 deg and the residual GP needed three rollouts.
* ``slow``: the other algorithms of the rigid-ball study (thesis 3.2.1), 1D and 2D, on seed 0
  (2D PILCO: seed 1, whose uniform random rollout once left the x axis unlearned, README),
  against the thesis' rollout counts (tables 3.3/3.5); the full five-seed study is ``pirem sweep experiments/thesis.yaml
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


def test_pirem_ilqr_closed_on_the_sponge_1d(tmp_path):
    spec = ROOT / "experiments" / "ball_plate_1d_sponge" / "pirem-ilqr-closed.yaml"
    summaries, rollouts = train_and_read(spec, tmp_path)
    assert summaries[-1]["success"] and len(summaries) <= 3
    assert_at_rest_at_the_centre(rollouts[-1], 1)


def test_pilco_learns_the_rigid_ball_1d(tmp_path):
    """PILCO on the rigid-ball plate of the study (seed 3: 4 real rollouts, about 1.5 minutes):
    from its random first rollout, which leaves the ball far from the centre, the learned GP
    and policy must bring the ball to rest at the centre within the thesis' 4 rollouts, with
    the cost of the real rollout falling."""
    summaries, rollouts = train_and_read(ROOT / "experiments" / "ball_plate_1d" / "pilco.yaml", tmp_path,
                                         "--seeds", "3")
    assert summaries[0]["plan"]["kind"] == "random" and not summaries[0]["success"]
    assert summaries[-1]["success"] and len(summaries) <= THESIS_ROLLOUTS[1]["pilco"]
    assert summaries[-1]["plan"]["kind"] == "pilco"
    assert_at_rest_at_the_centre(rollouts[-1], 1)
    assert summaries[-1]["total_cost"] < summaries[0]["total_cost"]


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
@pytest.mark.parametrize("algorithm", ["pirem", "pilco-ilqr"])
def test_rigid_ball_study_learners_1d(tmp_path, algorithm):
    """The 1D learners on seed 0 (PIREM 2, PILCO-iLQR 4 real rollouts; seeds 0-4 in the
    README), within the thesis' count (PILCO: in the default suite, above)."""
    summaries, rollouts = train_and_read(ROOT / "experiments" / "ball_plate_1d" / f"{algorithm}.yaml", tmp_path)
    assert summaries[-1]["success"]
    assert len(summaries) <= THESIS_ROLLOUTS[1][algorithm]
    assert_at_rest_at_the_centre(rollouts[-1], 1)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm,seed", [("pirem", 0), ("pilco-ilqr", 0), ("pilco", 1)])
def test_rigid_ball_study_learners_2d(tmp_path, algorithm, seed):
    """The 2D learners on a seed where the study's run succeeds (PIREM seed 0: 3, PILCO-iLQR
    seed 0: 5, PILCO seed 1: 5 real rollouts; seeds 0-4 in the README), within the thesis'
    count.  2D PILCO's four policy searches take about 4 minutes."""
    summaries, rollouts = train_and_read(ROOT / "experiments" / "ball_plate_2d" / f"{algorithm}.yaml", tmp_path,
                                         "--seeds", str(seed), timeout=3600)
    assert summaries[-1]["success"]
    assert len(summaries) <= THESIS_ROLLOUTS[2][algorithm]
    assert_at_rest_at_the_centre(rollouts[-1], 2)
