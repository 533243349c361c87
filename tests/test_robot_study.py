"""The robot study (thesis 3.2.2-3.2.3) end to end, under ``slow``: ``pirem train`` of the
closed-loop PIREM-iLQR and PILCO-iLQR specs on the KUKA plate, then ``pirem report``.

What is asserted is what the study stores and what the issue asks of the compute: every
iteration stores its training rollout and its 7 evaluation episodes (never training
data: the GP's data are the training rollouts' transitions less the fence exclusions),
the report writes the study's figures, and the policy search stays flat (the 10th
iteration's at most twice the 3rd's).  The hold counts are the tests at the end.
About 40 minutes on two cores: ``python -m pytest -m slow tests/test_robot_study.py``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pirem.report import robot
from pirem.report.tables import collect
from pirem.store import RunReader
from tests.cli_runner import ROOT, run_cli

pytestmark = pytest.mark.slow

SPECS = ROOT / "experiments" / "robot"


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    runs = tmp_path_factory.mktemp("robot-study")
    for ball in ("sponge", "water", "rice"):
        res = run_cli("train", SPECS / f"{ball}-pirem-ilqr-closed.yaml", "--seeds", "0-4", "--out", runs,
                      timeout=3600)
        assert res.returncode == 0, res.stderr
    res = run_cli("train", SPECS / "sponge-pilco-ilqr.yaml", "--seeds", "0-1", "--out", runs, timeout=3600)
    assert res.returncode == 0, res.stderr
    return runs


def test_every_iteration_stores_seven_evaluation_episodes_outside_the_training_data(study):
    for record in collect(study):
        reader = RunReader(Path(record.path))
        for k in reader.iterations():
            kinds = sorted((r["kind"], r["episode"]) for r in reader.rollouts(iteration=k))
            assert kinds == [("eval", e) for e in range(1, 8)] + [("train", 0)]
            gp = [m.data for m in reader.messages("/gp", iteration=k)]
            if gp:
                excluded = sum(len(e["steps"]) for e in gp[0]["data"].get("excluded", []))
                steps = sum(len(r["u"]) for r in reader.rollouts(kind="train") if r["iteration"] < k)
                assert gp[0]["n_data"] == steps - excluded


def test_the_report_writes_the_study_figures(study, tmp_path):
    res = run_cli("report", study, "--out", tmp_path)
    assert res.returncode == 0, res.stderr
    for name in ("fig3_7_sponge", "fig3_8_sponge", "fig3_9_sponge", "fig3_10_sponge", "fig3_7_rice", "fig3_12"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert "## Robot study (thesis 3.2.2)" in (tmp_path / "report.md").read_text()


def test_policy_search_stays_flat(study):
    for row in robot.robot_rows(collect(study)):
        if row.algorithm == "pirem-ilqr-closed" and row.growth is not None:
            assert row.growth <= 2.0, (row.ball, row.search_medians)


def rows(study):
    return {(r.ball, r.algorithm): r for r in robot.robot_rows(collect(study))}


#: Seeds out of 0-4 whose closed-loop PIREM-iLQR policy holds (6 of 7 evaluation episodes at rest
#: at the centre, true state) within the spec's 10 rollouts, as measured with the shipped specs
#: (README, docs/results.md): sponge 2, 1, 2, 2, 10 rollouts, water 1 on every seed (the model plan,
#: on the delay-compensated state).  Rice holds on none of seeds 0-9: no entry.
MIN_HOLDS = {"sponge": 5, "water": 5}


@pytest.mark.parametrize("ball", sorted(MIN_HOLDS))
def test_closed_loop_pirem_ilqr_holds_over_seeds(study, ball):
    row = rows(study)[(ball, "pirem-ilqr-closed")]
    assert row.judged_by == ["hold"] * len(row.seeds)
    assert row.successes >= MIN_HOLDS[ball], row.rollouts_to_success
