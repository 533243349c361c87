"""The command line end to end: train, replay, rollout, report and the exit codes."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .cli_runner import run_cli as pirem

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "experiments" / "pendulum" / "ilqr.yaml"


def test_help_lists_the_commands():
    res = pirem("--help")
    assert res.returncode == 0
    for cmd in ("train", "rollout", "replay", "report"):
        assert cmd in res.stdout


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    res = pirem("train", SPEC, "--out", out)
    assert res.returncode == 0, res.stderr
    runs = [p for p in out.iterdir() if p.is_dir()]
    assert len(runs) == 1
    return out, runs[0], res


def test_train_plans_the_swing_up(trained):
    from pirem.store import RunReader

    out, run, res = trained
    assert str(run) in res.stdout.replace("\n", "")
    reader = RunReader(run)
    plan = next(reader.messages("/ilqr/trajectory")).data
    x = np.asarray(plan["x"], float)
    u = np.asarray(plan["u"], float)
    assert abs(x[-1, 1] - np.pi) < 0.05          # the plan swings the approximate pendulum up
    assert np.all(np.abs(u) <= 5.0 + 1e-12)      # within the torque limit
    (real,) = reader.rollouts(kind="train")
    assert np.asarray(real["x"]).shape == (41, 2)
    assert np.all(np.abs(np.asarray(real["u"])) <= 5.0 + 1e-12)
    assert len(list(reader.messages("/ilqr/iteration"))) >= 2


def test_replay_json_and_table(trained):
    _, run, _ = trained
    res = pirem("replay", run, "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    topics = {c["topic"] for c in doc["channels"]}
    assert {"/rollout/step", "/ilqr/iteration", "/ilqr/trajectory", "/policy"} <= topics
    assert doc["rollouts"][0]["steps"] == 40
    assert doc["metadata"]["spec"]["algorithm"] == "ilqr"
    res = pirem("replay", run)
    assert res.returncode == 0 and "iLQR trace" in res.stdout


def test_rollout_adds_episodes(trained):
    from pirem.store import RunReader

    _, run, _ = trained
    res = pirem("rollout", run, "--episodes", 2)
    assert res.returncode == 0, res.stderr
    evals = RunReader(run).rollouts(kind="eval")
    assert len(evals) == 2
    assert not np.allclose(evals[0]["x"][0], evals[1]["x"][0])  # fresh start-state samples
    assert all(e["policy_iteration"] == 0 for e in evals)      # whose policy ran is recorded


def test_report_formats(trained):
    out, _, _ = trained
    res = pirem("report", out, "--format", "json")
    assert res.returncode == 0, res.stderr
    (row,) = json.loads(res.stdout)
    for key in ("name", "system", "algorithm", "seed", "success", "real_rollouts", "policy_search_s", "final_state"):
        assert key in row
    assert row["algorithm"] == "ilqr" and row["system"] == "pendulum"
    md = pirem("report", out)
    assert md.returncode == 0 and "### pendulum" in md.stdout and "| ilqr |" in md.stdout
    csv = pirem("report", out, "--format", "csv")
    assert csv.returncode == 0 and csv.stdout.startswith("system,algorithm")


@pytest.mark.parametrize("edit,expected", [
    (("horizon: 40", "horizn: 40"), "horizn: unknown key"),
    (("max_iter: 200", "max_iter: ten"), "ilqr.max_iter: Input should be a valid integer"),
    (("dt: 0.1", "dt: [0.1"), "YAML syntax error at line"),
])
def test_bad_specs_exit_2(tmp_path, edit, expected):
    p = tmp_path / "bad.yaml"
    p.write_text(SPEC.read_text().replace(*edit))
    res = pirem("train", p, "--out", tmp_path)
    assert res.returncode == 2
    assert expected in res.stderr
    assert "Traceback" not in res.stderr
    assert not any(tmp_path.glob("*/meta.mcap"))   # nothing was started


def test_missing_paths_exit_2(tmp_path):
    res = pirem("train", tmp_path / "missing.yaml")
    assert res.returncode == 2 and "spec file not found" in res.stderr and "Traceback" not in res.stderr
    for cmd in (("replay", tmp_path / "nothing"), ("rollout", tmp_path / "nothing"), ("report", tmp_path / "nothing")):
        res = pirem(*cmd)
        assert res.returncode == 2, cmd
        assert "Traceback" not in res.stderr


def test_bad_seeds_exit_2(tmp_path):
    res = pirem("train", SPEC, "--seeds", "4-1", "--out", tmp_path)
    assert res.returncode == 2 and "--seeds" in res.stderr


def test_report_writes_tables_and_figures(trained, tmp_path):
    out, _, _ = trained
    res = pirem("report", out, "--out", tmp_path / "rep")
    assert res.returncode == 0, res.stderr
    assert "thesis table 3.1" in (tmp_path / "rep" / "report.md").read_text()
    png = (tmp_path / "rep" / "trajectories_pendulum.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_sigkill_then_resume_continues_a_learning_run(tmp_path):
    """`pirem train` killed mid-run keeps finished iterations; `--resume` ends as an uninterrupted run."""
    import os
    import signal
    import time

    from pirem.store import RunReader

    spec = ROOT / "experiments" / "pendulum" / "pilco.yaml"
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "train", str(spec), "--out", str(tmp_path / "a")],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while not list((tmp_path / "a").glob("*/iter_001.mcap")):
        assert proc.poll() is None and time.time() < deadline, "training ended before its second iteration"
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    (run,) = [p for p in (tmp_path / "a").iterdir() if p.is_dir()]
    done = RunReader(run).iterations()
    assert done[:2] == [0, 1]
    res = pirem("train", "--resume", run)
    assert res.returncode == 0, res.stderr
    ref = pirem("train", spec, "--out", tmp_path / "b")
    assert ref.returncode == 0, ref.stderr
    (ref_run,) = [p for p in (tmp_path / "b").iterdir() if p.is_dir()]
    resumed, uninterrupted = RunReader(run), RunReader(ref_run)
    assert resumed.iterations() == uninterrupted.iterations()
    for a, b in zip(resumed.rollouts(kind="train"), uninterrupted.rollouts(kind="train")):
        np.testing.assert_allclose(a["x"], b["x"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("algorithm", ["ilqr", "pilco", "pirem-ilqr-open"])
def test_every_stored_message_validates_against_its_schema(tmp_path, algorithm):
    """Each MCAP file of a real run reads back with the mcap reader; every message is
    valid JSON for the jsonschema stored with it (learning runs: GP, prediction, L-BFGS/iLQR)."""
    import jsonschema
    import yaml
    from mcap.reader import make_reader

    spec = yaml.safe_load((ROOT / "experiments" / "pendulum" / f"{algorithm}.yaml").read_text())
    spec["stop"]["max_rollouts"] = 2
    spec["stop"]["success"]["tolerance"] = 1e-9        # run both iterations
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec))
    res = pirem("train", path, "--out", tmp_path / "runs")
    assert res.returncode == 0, res.stderr
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    topics, files = set(), sorted(run.glob("*.mcap"))
    assert [f.name for f in files][:2] == ["iter_000.mcap", "iter_001.mcap"] or algorithm == "ilqr"
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            if f.name == "meta.mcap":
                assert {m.name for m in reader.iter_metadata()} >= {"spec", "run"}
                continue
            for schema, channel, message in reader.iter_messages():
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
                topics.add(channel.topic)
    assert {"/rollout/step", "/rollout/summary", "/policy", "/iteration/summary"} <= topics
    if algorithm != "ilqr":
        assert {"/gp", "/prediction"} <= topics
        assert ("/policy_search/iteration" if algorithm == "pilco" else "/ilqr/iteration") in topics
