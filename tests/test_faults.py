"""Bad input and faults, scripted: each case checks the exit code the README promises, a
message without a traceback, and that no finished iteration or episode is lost.

One short PILCO run (three iterations of a 10-step pendulum) is trained once per module;
every case works on copies of it.  Most cases call the command line in-process (Typer's
runner: the same code path as ``python -m cli.main`` without the interpreter start) and are
in the fast tier; the signal cases run it as a subprocess and are in the default tier.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cli.main import app
from pirem.spec import parse_spec, spec_data
from pirem.store import RunReader, RunWriter, StoreError
from pirem.store.claim import run_lock

from .cli_runner import ROOT
from .stored_runs import trained

PILCO = ROOT / "experiments" / "pendulum" / "pilco.yaml"
#: Three iterations of a 10-step pendulum, never a success (tolerance 1e-9): a complete run of 3.
SHORT = dict(name="short", horizon=10, policy={"n_basis": 4, "max_iter": 3}, gp={"restarts": 0, "max_iter": 20},
             stop={"max_rollouts": 3, "evaluation_episodes": 0, "evaluation_workers": 1,
                   "success": {"last_steps": 5, "dims": [1], "tolerance": 1e-9}})


def short_spec_data(**over) -> dict:
    data = spec_data(PILCO).data
    for key, value in {**SHORT, **over}.items():
        data[key] = {**data[key], **value} if isinstance(value, dict) and isinstance(data.get(key), dict) else value
    return data


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    """The one stored short run (never modified: cases copy it)."""
    return trained(tmp_path_factory.mktemp("stored"), parse_spec(short_spec_data()), "short-s0")


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "short.yaml"
    path.write_text(yaml.safe_dump(short_spec_data()))
    return path


def pirem(*args) -> tuple[int, str, str]:
    """``pirem ARGS`` in-process: exit code, stdout, stderr; an escaped exception fails the test."""
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    return res.exit_code, res.stdout, res.stderr


def finished_files(folder: Path) -> dict[str, str]:
    """Hash of every finished iteration and episode file below ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for pattern in ("iter_*.mcap", "rollouts_*.mcap") for p in folder.rglob(pattern)}


def assert_kept(before: dict[str, str], folder: Path) -> None:
    after = finished_files(folder)
    assert {k: after.get(k) for k in before} == before, "a finished iteration or episode file was lost or changed"


def assert_clean(code: int, stdout: str, stderr: str, expected: int) -> None:
    assert code == expected, (code, stdout, stderr)
    assert "Traceback" not in stdout + stderr


def copy_run(stored: Path, folder: Path, name: str = "run") -> Path:
    return Path(shutil.copytree(stored, folder / name))


# ---------------------------------------------------------------- report over a damaged folder
def _zero_byte(run):
    (run / "iter_001.mcap").write_bytes(b"")


def _not_mcap(run):
    (run / "iter_001.mcap").write_text("hello")


def _truncated_meta(run):
    os.truncate(run / "meta.mcap", 300)


def _unfinished_meta(run):
    os.replace(run / "meta.mcap", run / "meta.mcap.tmp")


def _missing_middle(run):
    (run / "iter_001.mcap").unlink()


def _unfinished(run):
    (run / "iter_002.mcap").unlink()


def _truncated_last(run):
    os.truncate(run / "iter_002.mcap", 200)


DAMAGE = {
    "zero-byte iteration": (_zero_byte, "damaged file iter_001.mcap", "pirem train --resume"),
    "non-MCAP iteration": (_not_mcap, "damaged file iter_001.mcap", "pirem train --resume"),
    "truncated meta.mcap": (_truncated_meta, "meta.mcap is damaged", None),
    "unfinished meta.mcap": (_unfinished_meta, "meta.mcap was never finished", "delete"),
    "missing middle iteration": (_missing_middle, "missing iteration 1 (iter_001.mcap)", None),
    "unfinished run": (_unfinished, "unfinished: 2 finished iterations", "pirem train --resume"),
    "truncated last iteration": (_truncated_last, "damaged file iter_002.mcap", "pirem train --resume"),
}


@pytest.mark.fast
@pytest.mark.parametrize("case", list(DAMAGE))
def test_report_counts_the_good_run_and_lists_the_damaged_one(stored, tmp_path, case):
    damage, reason, repair = DAMAGE[case]
    good = copy_run(stored, tmp_path, "good")
    bad = copy_run(stored, tmp_path, "bad")
    damage(bad)
    before = finished_files(tmp_path)
    for fmt in ("md", "csv"):
        code, stdout, stderr = pirem("report", tmp_path, "--format", fmt)
        assert_clean(code, stdout, stderr, 0)
        line = next(l for l in stderr.splitlines() if l.startswith(f"not counted: {bad}: "))
        assert reason in line and (repair is None or f"repair: {repair}" in line), line
        assert "warning: 1 run not counted" in stderr
        if fmt == "md":
            assert "### Runs not counted" in stdout and f"- {bad}: {reason}" in stdout
            assert "| pilco | 1 | 0 | 3 |" in stdout           # the good run alone, with its 3 rollouts
        else:
            header, row = stdout.splitlines()
            assert dict(zip(header.split(","), row.split(",")))["runs"] == "1"
    assert_kept(before, tmp_path)
    assert good.exists()


@pytest.mark.fast
def test_missing_middle_iteration_is_not_a_complete_run_with_less_search_time(stored, tmp_path):
    run = copy_run(stored, tmp_path)
    _missing_middle(run)
    code, stdout, stderr = pirem("report", tmp_path, "--format", "json")
    assert_clean(code, stdout, stderr, 2)                    # the only run is not usable
    assert f"not counted: {run}: missing iteration 1" in stderr
    assert f"error: no usable run in {tmp_path}" in stderr


@pytest.mark.fast
def test_report_with_nothing_usable_exits_2(stored, tmp_path):
    run = copy_run(stored, tmp_path)
    _zero_byte(run)
    before = finished_files(tmp_path)
    code, stdout, stderr = pirem("report", tmp_path)
    assert_clean(code, stdout, stderr, 2)
    assert f"not counted: {run}: damaged file iter_001.mcap" in stderr and stdout == ""
    assert_kept(before, tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    code, stdout, stderr = pirem("report", empty)
    assert_clean(code, stdout, stderr, 2)
    assert f"error: no run folder in {empty}" in stderr


@pytest.mark.fast
def test_same_seed_twice_counts_once(stored, tmp_path):
    copy_run(stored, tmp_path, "first")
    copy_run(stored, tmp_path, "second")
    code, stdout, stderr = pirem("report", tmp_path, "--format", "csv")
    assert_clean(code, stdout, stderr, 0)
    header, row = stdout.splitlines()
    assert dict(zip(header.split(","), row.split(",")))["runs"] == "1"
    assert f"not counted: {tmp_path / 'first'}: same settings and seed 0 as second: counted once (the newer)" in stderr


def _rewrite_meta(run: Path, spec: dict) -> None:
    """Replace a run's stored spec (the grouping reads only the spec)."""
    meta = RunReader(run).metadata()
    fresh = RunWriter.create(run.parent, spec, meta["run"]["seed"], name="tmp-meta")
    os.replace(fresh.run_dir / "meta.mcap", run / "meta.mcap")
    fresh.run_dir.rmdir()


@pytest.mark.fast
def test_runs_of_one_name_with_other_settings_get_their_own_rows(stored, tmp_path):
    copy_run(stored, tmp_path, "a")
    other = copy_run(stored, tmp_path, "b")
    _rewrite_meta(other, parse_spec(short_spec_data(u_max=[3.0])).model_dump(mode="json"))
    code, stdout, stderr = pirem("report", tmp_path)
    assert_clean(code, stdout, stderr, 0)
    assert "| pilco (u_max=[5.0]) | 1 |" in stdout and "| pilco (u_max=[3.0]) | 1 |" in stdout
    assert "not counted" not in stderr                    # different settings, not duplicates


def _synthetic_run(runs: Path, name: str, final_theta: float) -> Path:
    """A one-iteration run whose last rollout ends at ``final_theta``."""
    from pirem.systems import Rollout

    data = short_spec_data(stop={"max_rollouts": 1})
    w = RunWriter.create(runs, parse_spec(data).model_dump(mode="json"), 0 if name == "up" else 1, name=name)
    x = np.zeros((11, 2))
    x[:, 1] = np.linspace(0.0, final_theta, 11)
    with w.iteration(0) as it:
        it.write_rollout(Rollout(x=x, u=np.zeros((10, 1)), t=np.arange(11) * 0.1), cost=np.zeros(11))
        it.write_summary({"iteration": 0, "success": True, "real_rollouts": 1, "policy_search_s": 0.0,
                          "final_state": x[-1].tolist(), "final_cost": 0.0, "total_cost": 0.0, "status": "ok",
                          "run_complete": True})
    return w.run_dir


@pytest.mark.fast
def test_final_angles_are_wrapped_to_the_target_and_the_json_keeps_the_unwrapped(tmp_path):
    import json

    _synthetic_run(tmp_path, "up", 9.441)      # 3 pi + 0.016: upright after one and a half turns
    _synthetic_run(tmp_path, "up-other-way", -9.499)
    errors = [np.angle(np.exp(1j * (t - np.pi))) for t in (9.441, -9.499)]      # the circle, independently
    code, stdout, stderr = pirem("report", tmp_path, "--format", "csv")
    assert_clean(code, stdout, stderr, 0)
    header, row = stdout.splitlines()
    row = dict(zip(header.split(","), row.split(",")))
    assert float(row["final_state_1_mean"]) == pytest.approx(np.pi + np.mean(errors), abs=1e-9)
    assert float(row["final_state_1_distance_to_target_mean"]) == pytest.approx(np.mean(np.abs(errors)), abs=1e-9)
    assert float(row["final_state_1_std"]) < 0.1
    code, stdout, _ = pirem("report", tmp_path, "--format", "json")
    runs = {r["name"]: r for r in json.loads(stdout)}
    assert runs["up"]["final_state"][1] == pytest.approx(9.441)
    assert runs["up"]["final_state_wrapped"][1] == pytest.approx(np.pi + errors[0])
    wrapped = np.degrees(np.pi + np.asarray(errors))
    code, stdout, _ = pirem("report", tmp_path)
    assert f"| pilco | {wrapped.mean():.3g} ± {wrapped.std(ddof=1):.2g} |" in stdout      # upright, in degrees
    code, stdout, stderr = pirem("replay", tmp_path / "up")
    assert_clean(code, stdout, stderr, 0)
    assert f"│ {np.pi + errors[0]:.3f} " in stdout and "9.441" not in stdout              # the rollouts table


# ---------------------------------------------------------------- bad input: exit 2 before any work
def _spec(tmp_path, **over) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(short_spec_data(**over)))
    return path


BAD_TRAIN = {
    "--seed -1": (lambda t, s: [s, "--seed", "-1"], "--seed: a seed is a whole number from 0 to 4294967295 (got -1)"),
    "--seed too large": (lambda t, s: [s, "--seed", str(2**32)], "(got 4294967296)"),
    "--seed text": (lambda t, s: [s, "--seed", "abc"], "Invalid value for '--seed'"),
    "--seeds reversed": (lambda t, s: [s, "--seeds", "3-1"], "--seeds: expected a range like 0-4"),
    "--seeds too many": (lambda t, s: [s, "--seeds", "0-99999999"], "more than 10000 seeds"),
    "--seeds negative": (lambda t, s: [s, "--seeds", "-1"], "--seeds: expected a range like 0-4"),
    "seed: -5": (lambda t, s: [_spec(t, seed=-5)], "seed: Input should be greater than or equal to 0 (got -5)"),
    'dt: "0.1"': (lambda t, s: [_spec(t, dt="0.1")], "dt: Input should be a valid number (got the text '0.1'"),
    'gp.max_iter: "20"': (lambda t, s: [_spec(t, gp={"max_iter": "20"})],
                          "gp.max_iter: Input should be a valid integer"),
    'u_max: ["5"]': (lambda t, s: [_spec(t, u_max=["5"])], "u_max.0: Input should be a valid number (got the text '5'"),
    'name: ""': (lambda t, s: [_spec(t, name="")], "name: must be a plain folder name"),
    "name: ../x": (lambda t, s: [_spec(t, name="../x")], "name: must be a plain folder name"),
    "--out /proc/x": (lambda t, s: [s, "--out", "/proc/x"], "--out /proc/x: cannot write there"),
    "--out a file": (lambda t, s: [s, "--out", t / "file"], "exists and is not a folder"),
    "--out file/sub": (lambda t, s: [s, "--out", t / "file" / "sub"], "a part of the path is a file"),
    "--out /dev/null": (lambda t, s: [s, "--out", "/dev/null"], "--out /dev/null: exists and is not a folder"),
}


@pytest.mark.fast
@pytest.mark.parametrize("case", list(BAD_TRAIN))
def test_bad_train_input_exits_2_before_any_work(stored, spec_file, tmp_path, case):
    make_args, message = BAD_TRAIN[case]
    (tmp_path / "file").write_text("not a folder")
    runs = tmp_path / "runs"
    copy_run(stored, runs)
    before = finished_files(runs)
    args = make_args(tmp_path, spec_file)
    if "--out" not in args:
        args += ["--out", runs]
    code, stdout, stderr = pirem("train", *args)
    assert_clean(code, stdout, stderr, 2)
    assert message in stderr, stderr
    assert sorted(p.name for p in runs.iterdir()) == ["run"]        # no new (empty) run folder
    assert_kept(before, runs)


@pytest.mark.fast
@pytest.mark.parametrize("out", ["/proc/x", "file", "file/sub", "/dev/null"])
def test_report_out_must_be_writable(stored, tmp_path, out):
    copy_run(stored, tmp_path / "runs")
    (tmp_path / "file").write_text("not a folder")
    target = out if out.startswith("/") else tmp_path / out
    code, stdout, stderr = pirem("report", tmp_path / "runs", "--out", target)
    assert_clean(code, stdout, stderr, 2)
    assert stderr.startswith(f"error: --out {target}: ") and len(stderr.splitlines()) == 1


# ---------------------------------------------------------------- resume: locks, hints, unfinished meta
@pytest.mark.fast
def test_resume_of_an_unfinished_meta_names_it(stored, tmp_path):
    run = copy_run(stored, tmp_path)
    _unfinished_meta(run)
    before = finished_files(tmp_path)
    code, stdout, stderr = pirem("train", "--resume", run)
    assert_clean(code, stdout, stderr, 2)
    assert f"error: {run}: meta.mcap was never finished" in stderr and "it holds iter_000.mcap" in stderr
    assert_kept(before, tmp_path)
    assert (run / "meta.mcap.tmp").exists()


@pytest.mark.fast
@pytest.mark.parametrize("command", ["train --resume", "rollout"])
def test_a_locked_run_is_refused_at_once_naming_the_holder(stored, tmp_path, command):
    run = copy_run(stored, tmp_path)
    _unfinished(run)
    before = finished_files(tmp_path)
    with run_lock(tmp_path, run.name):
        start = time.monotonic()
        code, stdout, stderr = pirem(*command.split(), run)
        waited = time.monotonic() - start
    assert_clean(code, stdout, stderr, 2)
    assert f"is being written by another process ({{\"pid\": {os.getpid()}" in stderr
    assert waited < 5.0
    assert_kept(before, tmp_path)
    assert not list(run.glob("rollouts_*"))


@pytest.mark.fast
@pytest.mark.parametrize("damage,first", [(_truncated_last, 2), (_zero_byte, 1), (_not_mcap, 1)])
def test_resume_after_damage_redoes_the_damaged_iteration_and_later(stored, tmp_path, damage, first):
    run = copy_run(stored, tmp_path)
    damage(run)
    before = {k: v for k, v in finished_files(tmp_path).items() if int(k.split("_")[-1][:3]) < first}
    code, stdout, stderr = pirem("train", "--resume", run)
    assert_clean(code, stdout, stderr, 0)
    assert f"iter_00{first}.mcap is damaged: kept as iter_00{first}.mcap.damaged" in stderr
    assert_kept(before, tmp_path)
    assert RunReader(run).iterations() == [0, 1, 2] and RunReader(run).damaged_files() == {}


@pytest.mark.fast
def test_a_new_run_names_the_unfinished_one_of_its_settings_and_seed(stored, spec_file, tmp_path):
    run = copy_run(stored, tmp_path)
    _unfinished(run)
    before = finished_files(tmp_path)
    code, stdout, stderr = pirem("train", spec_file, "--seed", "0", "--out", tmp_path, "--resume-existing")
    assert_clean(code, stdout, stderr, 0)
    assert f"continuing {run}: an unfinished run of these settings and seed 0" in stderr
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir() and p.name != ".locks") == ["run"]
    assert_kept(before, tmp_path)
    assert RunReader(run).iterations() == [0, 1, 2]
    other = copy_run(stored, tmp_path / "more")
    _unfinished(other)
    code, stdout, stderr = pirem("train", spec_file, "--seed", "1", "--out", tmp_path / "more")
    assert_clean(code, stdout, stderr, 0)
    assert "unfinished run" not in stderr                        # another seed: no hint
    code, stdout, stderr = pirem("train", spec_file, "--seed", "0", "--out", tmp_path / "more")
    assert_clean(code, stdout, stderr, 0)
    assert (f"note: {other} is an unfinished run of these settings and seed 0; continue it with: "
            f"pirem train --resume {other} (or add --resume-existing); starting a new run") in stderr


@pytest.mark.fast
def test_a_full_disk_while_writing_meta_leaves_no_half_folder(tmp_path, monkeypatch):
    import errno

    import pirem.store.writer as writer

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(writer.os, "fsync", full)
    with pytest.raises(OSError):
        RunWriter.create(tmp_path, parse_spec(short_spec_data()).model_dump(mode="json"), 0, name="full")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.fast
@pytest.mark.parametrize("command", ["train --resume", "rollout", "replay"])
def test_a_damaged_meta_is_named_with_what_can_be_done(stored, tmp_path, command):
    run = copy_run(stored, tmp_path)
    _truncated_meta(run)
    before = finished_files(tmp_path)
    code, stdout, stderr = pirem(*command.split(), run)
    assert_clean(code, stdout, stderr, 2)
    assert stderr.startswith(f"error: {run / 'meta.mcap'} is damaged") and "train it anew" in stderr
    assert_kept(before, tmp_path)


@pytest.mark.fast
def test_replay_shows_a_run_with_a_zero_byte_iteration(stored, tmp_path):
    run = copy_run(stored, tmp_path)
    _zero_byte(run)
    code, stdout, stderr = pirem("replay", run)
    assert_clean(code, stdout, stderr, 0)
    assert "iter_001.mcap (damaged)" in stdout and f"damaged: {run / 'iter_001.mcap'}: empty file" in stderr


# ---------------------------------------------------------------- signals (subprocesses)
def _start(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cli.main", *map(str, args)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for(ready, proc, timeout=30.0) -> None:
    """Wait until ``ready()``; the process ending first or the timeout fails the test (and ends the process)."""
    deadline = time.monotonic() + timeout
    while not ready():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            _, stderr = proc.communicate()
            pytest.fail(f"not ready after {timeout} s (exit code {proc.returncode}): {stderr}")
        time.sleep(0.05)


def _episodes(run: Path) -> int:
    try:
        return len(RunReader(run).rollouts(kind="eval"))
    except StoreError:          # the file is being written: not a whole record yet
        return 0


def test_sigterm_during_rollout_keeps_the_episodes_and_exits_143(stored, tmp_path):
    run = copy_run(stored, tmp_path)
    before = finished_files(tmp_path)
    proc = _start("rollout", run, "--episodes", "100000")
    _wait_for(lambda: _episodes(run) >= 3, proc)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "Traceback" not in stderr, stderr
    kept = _episodes(run)
    assert kept >= 3 and f"terminated (SIGTERM) after {kept} of 100000 episodes: kept in " in stderr
    assert f"rollout {run}: 1 of 100000 episodes (about " in stderr                  # plain lines when piped
    assert RunReader(run).damaged_files() == {}
    assert_kept(before, tmp_path)


def test_kill_9_during_rollout_keeps_every_finished_episode(stored, tmp_path):
    run = copy_run(stored, tmp_path)
    before = finished_files(tmp_path)
    proc = _start("rollout", run, "--episodes", "100000")
    _wait_for(lambda: _episodes(run) >= 3, proc)
    proc.kill()
    proc.communicate(timeout=60)
    seen = _episodes(run)
    assert seen >= 3                                         # readable right away, up to the last flush
    writer = RunWriter.open(run)                             # the next writer finishes the killed file
    assert writer.finished_rollout_files == [(run / "rollouts_000.mcap", seen)]
    assert RunReader(run).damaged_files() == {} and _episodes(run) == seen
    assert [r["episode"] for r in RunReader(run).rollouts(kind="eval")] == list(range(seen))
    assert_kept({k: v for k, v in before.items()}, tmp_path)


TRAIN_SIGNALS = {"SIGTERM": (signal.SIGTERM, 143, "terminated (SIGTERM)"),
                 "Ctrl-C": (signal.SIGINT, 1, "interrupted"),
                 "kill -9": (signal.SIGKILL, -signal.SIGKILL, None)}


@pytest.mark.parametrize("case", list(TRAIN_SIGNALS))
def test_a_signal_during_train_keeps_the_finished_iterations(tmp_path, case):
    signum, code, what = TRAIN_SIGNALS[case]
    spec = _spec(tmp_path, stop={"max_rollouts": 50})       # never done before the signal
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "train", str(spec), "--out", str(tmp_path / "runs")],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for(lambda: bool(list(tmp_path.glob("runs/*/iter_001.mcap"))), proc)
    stored = finished_files(tmp_path / "runs")
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir() and p.name != ".locks"]
    assert proc.returncode == code and "Traceback" not in stderr, stderr
    if what is not None:
        assert (f"{what}: finished iterations are kept in {run}; continue with: "
                f"pirem train --resume {run}") in stderr
    assert_kept(stored, tmp_path / "runs")
    assert RunReader(run).iterations()[:2] == [0, 1]
    assert "iteration 0 plan" in stderr and "[0:00:" in stderr      # plain progress lines when piped
    res = CliRunner().invoke(app, ["report", str(tmp_path / "runs")])
    assert res.exit_code == 2 and f"not counted: {run}: unfinished: " in res.stderr
    assert f"repair: pirem train --resume {run}" in res.stderr


# ---------------------------------------------------------------- progress and absurd horizons
@pytest.mark.fast
def test_an_absurd_horizon_is_announced_with_its_steps(tmp_path):
    from cli.main import horizon_warnings
    from pirem.algorithms import build_experiment

    for horizon, expected in ((10, 0), (10_000_000, 1)):
        exp = build_experiment(parse_spec(short_spec_data(horizon=horizon, stop={"max_rollouts": 4, "evaluation_episodes": 7})))
        try:
            warnings = horizon_warnings(exp)
        finally:
            exp.plant.close()
        assert len(warnings) == expected
    (line,) = warnings
    assert line.startswith("horizon of 10000000 steps (1e+06 s at dt 0.1): up to 320000000 plant steps")  # 4 rollouts, 7 evaluations each


@pytest.mark.fast
def test_progress_lines_estimate_the_time_left_from_the_finished_iterations():
    from cli.main import ProgressLines

    lines = ProgressLines("short seed 0", start=100.0)
    assert lines.line({"iteration": 0, "max_iterations": 5, "stage": "plan"}, 101.0) == \
        "[0:00:01] short seed 0: iteration 0 plan"
    done = {"iteration": 1, "max_iterations": 5, "stage": "done", "summary": {"success": False}}
    lines.line({**done, "iteration": 0}, 160.0)
    # two iterations in 120 s, three still allowed: at most 3 * 60 s
    assert lines.line(done, 220.0) == "[0:02:00] short seed 0: iteration 1 done (2 of at most 5; at most 0:03:00 left)"
    assert lines.line({**done, "iteration": 4, "summary": {"success": True}}, 400.0).endswith("run complete)")


@pytest.mark.fast
def test_the_stage_clock_ticks_between_progress_events(monkeypatch):
    import io

    from rich.console import Console

    import cli.main as cli

    screen = io.StringIO()
    monkeypatch.setattr(cli, "err", Console(file=screen, force_terminal=True, width=100))
    with cli._progress_bar() as bar:
        bar.add_task("short seed 0: iteration 0 plan", total=3)
        deadline = time.monotonic() + 20.0                   # one long stage, no event
        while "0:00:02" not in screen.getvalue() and time.monotonic() < deadline:
            time.sleep(0.1)
        ticked = screen.getvalue()                           # what the refresh thread drew alone
    assert "0:00:02" in ticked, "the clock did not tick without an event"
