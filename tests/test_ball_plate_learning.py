"""End-to-end learning runs on the PyBullet ball and plate (sponge ball; slow).

Each test runs ``pirem train SPEC`` (the spec's seed, 0) exactly as a user would and checks
that the last iteration meets the spec's success criterion (last 5 steps within 5 cm of
the centre) within ``stop.max_rollouts`` real rollouts.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from .cli_runner import train

ROOT = Path(__file__).resolve().parents[1]


def train_and_summarise(spec: Path, out: Path) -> list[dict]:
    from pirem.store import RunReader

    res = train(spec, out)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    return RunReader(run).summaries()


def assert_centred(spec: Path, summaries: list[dict]) -> None:
    from pirem.spec import load_spec

    last = summaries[-1]
    assert last["success"], last
    assert last["real_rollouts"] <= load_spec(spec).stop.max_rollouts
    assert abs(last["final_state"][0]) <= 0.05


@pytest.mark.slow
def test_pirem_ilqr_closed_centres_the_sponge_ball_1d(tmp_path):
    spec = ROOT / "experiments" / "ball_plate_1d_sponge" / "pirem-ilqr-closed.yaml"
    summaries = train_and_summarise(spec, tmp_path)
    assert_centred(spec, summaries)
    assert summaries[-1]["real_rollouts"] <= 2    # seed 0: the second rollout (thesis table 3.5: 2)

