"""The command line end to end: train, replay, rollout, report and the exit codes."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from pirem.spec import spec_data
import pytest

from .cli_runner import run_cli as pirem

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "experiments" / "pendulum" / "ilqr.yaml"


def test_help_lists_the_commands():
    res = pirem("--help")
    assert res.returncode == 0
    for cmd in ("train", "rollout", "replay", "report"):
        assert cmd in res.stdout


def test_help_reads_as_sentences_and_version():
    for cmd in ("train", "rollout", "replay", "report"):
        res = pirem(cmd, "--help")
        assert res.returncode == 0, res.stderr
        assert "<" not in res.stdout and "│" not in res.stdout, res.stdout      # no type noise, no boxes
    text = " ".join(pirem("replay", "--help").stdout.split())
    assert "replay a stored rollout in PyBullet (offscreen with TinyRenderer" in text
    assert "train [OPTIONS] [SPEC]..." in pirem("train", "--help").stdout
    res = pirem("--version")
    assert res.returncode == 0 and res.stdout.startswith("pirem ") and len(res.stdout.split()) == 2


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs-with-a-long-folder-name-so-that-lines-exceed-eighty-columns")
    res = pirem("train", SPEC, "--out", out)
    assert res.returncode == 0, res.stderr
    runs = [p for p in out.iterdir() if p.is_dir()]
    assert len(runs) == 1
    return out, runs[0], res


def test_train_plans_the_swing_up(trained):
    from pirem.store import RunReader

    out, run, res = trained
    assert f"run folder: {run}" in res.stdout.splitlines()        # one line, however long, when piped
    header = next(line for line in res.stdout.splitlines() if "iteration" in line)
    for col in ("policy search [s]", "final dθ", "final θ", "final cost", "success"):
        assert col in header
    assert "pybullet build time" not in res.stdout + res.stderr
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
    assert res.returncode == 0 and "iLQR trace:" in res.stdout and "┃ iLQR iteration" not in res.stdout
    assert "final dθ" in res.stdout
    res = pirem("replay", run, "--trace")
    assert res.returncode == 0 and "┃ iLQR iteration" in res.stdout
    n = len(doc["ilqr_trace"])
    assert sum(line.startswith("│ 0 ") for line in res.stdout.splitlines()) >= n      # every trace row shown


def test_rollout_adds_episodes(trained):
    from pirem.store import RunReader

    _, run, _ = trained
    before = len(RunReader(run).rollouts(kind="eval"))     # the training's evaluation episodes
    res = pirem("rollout", run, "--episodes", 2)
    assert res.returncode == 0, res.stderr
    evals = RunReader(run).rollouts(kind="eval")[before:]
    assert len(evals) == 2
    written = evals[0]["file"]
    assert f"wrote {written}: 2 episodes, 2 met the success criterion" in res.stdout.splitlines()
    assert "success" in next(line for line in res.stdout.splitlines() if "episode" in line)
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
    p.write_text((ROOT / "tests" / "spec_fixtures" / "pendulum-ilqr.yaml").read_text().replace(*edit))   # SPEC as one file
    res = pirem("train", p, "--out", tmp_path)
    assert res.returncode == 2
    assert expected in res.stderr
    assert "Traceback" not in res.stderr
    assert not any(tmp_path.glob("*/meta.mcap"))   # nothing was started


def test_missing_paths_exit_2(tmp_path):
    res = pirem("train", tmp_path / "missing.yaml")
    assert res.returncode == 2 and "spec file not found" in res.stderr and "Traceback" not in res.stderr
    long = tmp_path / ("a-very-long-folder-name-" * 5) / "missing.yaml"
    res = pirem("train", long)
    assert f"  spec file not found: {long} (expected an experiment YAML file)" in res.stderr.splitlines()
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

    spec = _spec_with(tmp_path, "pilco-four", **SHORT_PILCO)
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
    assert done[:2] == [0, 1] and len(done) < 4          # killed mid-run: the resume has work left
    res = pirem("train", "--resume", run)
    assert res.returncode == 0, res.stderr
    ref = pirem("train", spec, "--out", tmp_path / "b")
    assert ref.returncode == 0, ref.stderr
    (ref_run,) = [p for p in (tmp_path / "b").iterdir() if p.is_dir()]
    resumed, uninterrupted = RunReader(run), RunReader(ref_run)
    assert resumed.iterations() == uninterrupted.iterations() == [0, 1, 2, 3]
    for a, b in zip(resumed.rollouts(kind="train"), uninterrupted.rollouts(kind="train")):
        np.testing.assert_allclose(a["x"], b["x"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("algorithm", ["ilqr", "pilco", "pirem-ilqr-open"])
def test_every_stored_message_validates_against_its_schema(tmp_path, algorithm):
    """Each MCAP file of a real run reads back with the mcap reader; every message is
    valid JSON for the jsonschema stored with it (learning runs: GP, prediction, L-BFGS/iLQR)."""
    import jsonschema
    import yaml
    from mcap.reader import make_reader

    spec = spec_data(ROOT / "experiments" / "pendulum" / f"{algorithm}.yaml").data
    spec["horizon"] = 15                                # every message kind is written at any length
    spec["stop"].update(max_rollouts=2, evaluation_episodes=1)
    spec["stop"]["success"].update(tolerance=1e-9, judged_by="rollout")   # run both iterations
    if "gp" in spec:
        spec["gp"].update(restarts=0, max_iter=30)
    if algorithm == "pilco":
        spec["policy"].update(n_basis=5, max_iter=10)
    if algorithm == "pirem-ilqr-open":
        spec["ilqr"].update(belief_max_iter=10)
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec))
    res = pirem("train", path, "--out", tmp_path / "runs")
    assert res.returncode == 0, res.stderr
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    topics, files, times = set(), sorted(run.glob("*.mcap")), {}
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
                times.setdefault((f.name, channel.topic), []).append(message.log_time)
    assert {"/rollout/step", "/rollout/summary", "/policy", "/iteration/summary"} <= topics
    if algorithm != "ilqr":
        assert {"/gp", "/prediction"} <= topics
        predicted = [f for f, topic in times if topic == "/prediction"]
        assert predicted
        for f in predicted:                              # Foxglove overlays prediction and rollout
            predicted_times = times[(f, "/prediction")]      # the training rollout's steps come first
            assert predicted_times == times[(f, "/rollout/step")][:len(predicted_times)]
        assert ("/policy_search/iteration" if algorithm == "pilco" else "/ilqr/iteration") in topics


def _no_run_advice(res):
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert "--resume" not in res.stderr and "run failed" not in res.stderr and "Traceback" not in res.stderr


def test_user_mistakes_are_exit_2_with_what_was_expected(trained, tmp_path):
    out, run, _ = trained
    readme = ROOT / "README.md"
    res = pirem("replay", run, "--frames", readme)
    _no_run_advice(res)
    assert f"error: --frames {readme}: exists and is not a folder; give a folder to write into" in res.stderr
    res = pirem("report", out, "--out", readme)
    _no_run_advice(res)
    assert f"--out {readme}: exists and is not a folder" in res.stderr
    res = pirem("train", ROOT / "experiments")
    _no_run_advice(res)
    assert f"{ROOT / 'experiments'} is a folder; expected an experiment YAML file" in res.stderr
    res = pirem("report", readme)
    _no_run_advice(res)
    assert f"{readme} is a file; expected a folder holding run folders" in res.stderr
    res = pirem("replay", run, "--iteration", 7)
    _no_run_advice(res)
    assert "--iteration 7:" in res.stderr and "finished iterations [0]" in res.stderr
    res = pirem("rollout", run, "--iteration", 7)
    _no_run_advice(res)
    assert "iteration 7 is not a finished iteration" in res.stderr


def test_rollout_of_an_iteration_without_policy_is_exit_2(tmp_path):
    from pirem.spec import load_spec
    from pirem.store import RunWriter
    from pirem.systems import Rollout

    spec = load_spec(SPEC)
    w = RunWriter.create(tmp_path, spec.model_dump(mode="json"), 0, name="nopolicy")
    ro = Rollout(x=np.zeros((41, 2)), u=np.zeros((40, 1)), t=np.arange(41) * 0.1)
    with w.iteration(0) as it:
        it.write_rollout(ro)
    res = pirem("rollout", w.run_dir)
    _no_run_advice(res)
    assert f"error: iteration 0 of {w.run_dir} stored no policy" in res.stderr


#: a PILCO pendulum run cut down to what crash safety needs: four iterations (all run: the
#: tolerance is never met) of a short horizon, a small policy and one evaluation episode
SHORT_PILCO = dict(horizon=15, policy={"n_basis": 5, "max_iter": 10}, gp={"restarts": 0, "max_iter": 30},
                   stop={"max_rollouts": 4, "evaluation_episodes": 1, "evaluation_workers": 1,
                         "success": {"last_steps": 5, "dims": [1], "tolerance": 1e-9}})


def _spec_with(tmp_path, name, algorithm="pilco", **over):
    import yaml

    data = spec_data(ROOT / "experiments" / "pendulum" / f"{algorithm}.yaml").data
    for key, value in over.items():
        data[key] = {**data[key], **value} if isinstance(value, dict) else value
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _only_run(folder):
    (run,) = [p for p in folder.iterdir() if p.is_dir()]
    return run


def test_report_survives_nan_unfinished_and_damaged_runs(trained, tmp_path):
    """One good run, one whose rollout went NaN (dt 100 s), one interrupted, one truncated."""
    import shutil

    from pirem.store import RunReader

    _, good, _ = trained
    runs = tmp_path / "runs"
    shutil.copytree(good, runs / good.name, ignore=shutil.ignore_patterns("rollouts_*"))
    res = pirem("train", _spec_with(tmp_path, "nan", "ilqr", dt=100.0), "--out", runs / "nan")
    assert res.returncode == 0, res.stderr
    nan_run = _only_run(runs / "nan")
    (summary,) = RunReader(nan_run).summaries()
    assert summary["status"] == "nan" and summary["final_cost"] is None      # stored as null
    fast = dict(horizon=10, policy={"n_basis": 4, "max_iter": 3}, gp={"restarts": 0, "max_iter": 20},
                stop={"max_rollouts": 3, "evaluation_episodes": 0, "evaluation_workers": 1,
                      "success": {"last_steps": 5, "dims": [1], "tolerance": 1e-9}})
    res = pirem("train", _spec_with(tmp_path, "pilco-short", **fast), "--out", runs / "cut")
    assert res.returncode == 0, res.stderr
    cut = _only_run(runs / "cut")
    shutil.copytree(cut, runs / "unfinished" / cut.name)
    (runs / "unfinished" / cut.name / "iter_002.mcap").unlink()                 # as if stopped after iteration 1
    kept = (cut / "iter_001.mcap").read_bytes()
    os.truncate(cut / "iter_001.mcap", 100)

    res = pirem("report", runs, "--format", "json")
    assert res.returncode == 0, res.stderr
    rows = {r["path"]: r for r in json.loads(res.stdout)}
    assert rows[str(runs / good.name)]["complete"] and rows[str(runs / good.name)]["success"]
    assert rows[str(nan_run)]["complete"] and rows[str(nan_run)]["final_cost"] is None
    assert not rows[str(runs / "unfinished" / cut.name)]["complete"]
    damaged = rows[str(cut)]
    assert not damaged["complete"] and damaged["iterations"] == 2      # iterations 0 and 2 are intact
    assert list(damaged["damaged_files"]) == ["iter_001.mcap"]
    assert f"damaged: {cut / 'iter_001.mcap'}: truncated or corrupt MCAP file" in res.stderr
    md = pirem("report", runs)
    assert md.returncode == 0, md.stderr
    assert f"- {cut}: damaged file iter_001.mcap; repair: pirem train --resume {cut}" in md.stdout
    unfinished = runs / "unfinished" / cut.name
    assert f"- {unfinished}: unfinished: 2 finished iterations; repair: pirem train --resume {unfinished}" in md.stdout
    assert "warning: 2 runs not counted" in md.stderr
    assert f"- damaged file: {cut.name}/iter_001.mcap: truncated or corrupt MCAP file" in md.stdout
    assert "| pilco |" not in md.stdout                         # no 'successes 0' row for unfinished runs
    csv = pirem("report", runs, "--format", "csv")
    header, *lines = csv.stdout.splitlines()
    assert "real_rollouts_mean,real_rollouts_std" in header and "±" not in csv.stdout

    res = pirem("replay", cut)
    assert res.returncode == 0, res.stderr
    assert "iter_001.mcap (damaged)" in res.stdout and f"damaged: {cut / 'iter_001.mcap'}" in res.stderr
    res = pirem("train", "--resume", cut)
    assert res.returncode == 0, res.stderr
    assert "iter_001.mcap is damaged: kept as iter_001.mcap.damaged; its iteration is redone" in res.stderr
    assert "iter_002.mcap is superseded: kept as iter_002.mcap.superseded" in res.stderr
    reader = RunReader(cut)
    assert reader.iterations() == [0, 1, 2] and reader.damaged_files() == {}
    (cut / "redone.mcap").write_bytes(kept)
    np.testing.assert_array_equal(RunReader(cut / "redone.mcap").rollouts()[0]["x"],
                                  reader.rollouts(iteration=1)[0]["x"])     # redone exactly as before


def _interrupt_once(args: list[str], ready, settle_s: float = 0.0) -> tuple[int, str]:
    """Run ``pirem ARGS``, send it Ctrl-C once ``ready()`` holds (plus ``settle_s``), and
    return its exit code and stderr.  The child gets SIGINT at its default whatever the
    test runner inherited (a shell starts background jobs with it ignored, and Python
    keeps an ignored SIGINT)."""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "cli.main", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while not ready():
        assert proc.poll() is None and time.time() < deadline
        time.sleep(0.02)
    time.sleep(settle_s)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    return proc.returncode, stderr


def test_ctrl_c_names_the_run_and_keeps_finished_rollout_episodes(trained, tmp_path):
    from pirem.store import RunReader

    spec = ROOT / "experiments" / "pendulum" / "pilco.yaml"
    code, stderr = _interrupt_once(["train", str(spec), "--out", str(tmp_path)],
                                   lambda: bool(list(tmp_path.glob("*/iter_000.mcap"))))
    run = _only_run(tmp_path)
    assert code == 1
    assert f"interrupted: finished iterations are kept in {run}; continue with: pirem train --resume {run}" in stderr

    _, good, _ = trained
    before = len(RunReader(good).rollouts(kind="eval"))
    files = set(good.glob("rollouts_*.mcap"))
    code, stderr = _interrupt_once(["rollout", str(good), "--episodes", "100000"],
                                   lambda: bool(set(good.glob("rollouts_*.mcap")) - files), settle_s=1.0)
    assert code == 1 and "--resume" not in stderr
    kept = len(RunReader(good).rollouts(kind="eval")) - before
    assert kept >= 1
    assert f"interrupted after {kept} of 100000 episodes: kept in " in stderr
