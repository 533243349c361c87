"""Run folders written before the live view and the arm stay readable by replay, report and --resume.

tests/data/run_before_live: iteration 0 of 2 of tests/data/kuka-tiny.yaml (closed-loop PIREM-iLQR on
the KUKA mount), written by the store as it was before the live view (commit 2b21b40).
"""
from __future__ import annotations

import json
import shutil
import socket
from pathlib import Path

import numpy as np

from typer.testing import CliRunner

from cli.main import app
from pirem.store import RunReader

OLD_RUN = Path(__file__).resolve().parent / "data" / "run_before_live"


def pirem(*args):
    """The command line in this process (the CLI tests' subprocess costs a second per call)."""
    return CliRunner().invoke(app, [str(a) for a in args])


def test_folder_written_before_the_live_view_replays_reports_and_resumes(tmp_path):
    runs = tmp_path / "runs"
    run = runs / OLD_RUN.name
    shutil.copytree(OLD_RUN, run)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    old = RunReader(run)
    assert "joint_angles" not in old.rollouts(kind="train")[0]["extras"]   # the fixture predates the arm

    res = pirem("replay", run, "--json")
    assert res.exit_code == 0, res.stderr
    doc = json.loads(res.stdout)
    assert [(r["iteration"], r["kind"]) for r in doc["rollouts"]] == [(0, "train"), (0, "eval")]

    res = pirem("train", "--resume", run)
    assert res.exit_code == 0, res.stderr
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.name in before} == before   # nothing rewritten
    reader = RunReader(run)
    assert reader.iterations() == [0, 1]
    rollouts = reader.rollouts(kind="train")
    np.testing.assert_array_equal(rollouts[0]["x"], old.rollouts(kind="train")[0]["x"])
    # the resumed iteration carries the arm: eight link frames beside the plate frame per step
    frames = {m.data["child_frame_id"] for m in reader.messages("/tf", iteration=1)}
    assert "plate" in frames and sum(f.startswith("lbr_iiwa_link_") for f in frames) == 8
    assert {m.data["child_frame_id"] for m in reader.messages("/tf", iteration=0)} == {"plate"}

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = pirem("rollout", run, "--live", "--port", port)   # the old run's policy, served live
    assert res.exit_code == 0, res.stderr
    assert f"live view: open ws://127.0.0.1:{port}" in res.stderr
    assert len({m.data["child_frame_id"] for m in RunReader(run / "rollouts_000.mcap").messages("/tf")}) == 9

    res = pirem("report", runs)   # the old iteration and the new one, reported together
    assert res.exit_code == 0, res.stderr
    assert "| pirem-ilqr-closed | 1 |" in res.stdout and "unfinished" not in res.stdout
