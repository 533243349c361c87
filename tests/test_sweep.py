"""``pirem sweep`` and ``pirem train --workers``: manifests, executors, idempotence, crashes.

The oracle for the executors is ``pirem train`` run alone: the same (spec, seed) must
store bitwise-identical rollouts whether it ran alone, in the local pool or through
Ray.  The crash test kills the sweep's parent with SIGKILL and checks the re-run
against what was stored before the kill.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from .cli_runner import ROOT, run_cli as pirem

PENDULUM = {"system": {"kind": "pendulum"}, "dt": 0.1, "start": {"mean": [0.0, 0.0], "std": 0.1},
            "target": [0.0, float(np.pi)], "u_max": [5.0]}
ILQR = {**PENDULUM, "name": "tiny-ilqr", "algorithm": "ilqr", "horizon": 10, "ilqr": {"max_iter": 5},
        "cost": {"kind": "quadratic", "Q": [0.01, 0.1], "R": [0.01], "Qf": [100.0, 1000.0]},
        "stop": {"max_rollouts": 1}}
# PILCO with a success criterion it cannot meet: every run uses all its iterations
PILCO = {**PENDULUM, "name": "tiny-pilco", "algorithm": "pilco", "horizon": 10,
         "cost": {"kind": "saturating", "width": 0.5, "weights": [0.0, 1.0]},
         "gp": {"restarts": 0, "max_iter": 20}, "policy": {"kind": "rbf", "n_basis": 4, "max_iter": 3},
         "stop": {"max_rollouts": 3, "success": {"last_steps": 1, "dims": [1], "tolerance": 1e-9}}}
# about 3 s a run: long enough to be killed halfway
LONG = {**PILCO, "name": "tiny-long", "horizon": 20, "policy": {"kind": "rbf", "n_basis": 4, "max_iter": 10},
        "stop": {**PILCO["stop"], "max_rollouts": 5}}
# passes validation but fails when run: two initial controls for the pendulum's one torque
BROKEN = {**ILQR, "name": "tiny-broken", "ilqr": {"max_iter": 5, "init_control": [1.0, 2.0]}}


def _write(folder: Path, name: str, doc: dict) -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _manifest(folder: Path, specs: dict[str, list[int]], name: str = "manifest.yaml") -> Path:
    studies = {f"s{i}": {"regenerates": ["table 3.1"], "seeds": {"quick": seeds}, "specs": [spec]}
               for i, (spec, seeds) in enumerate(specs.items())}
    return _write(folder, name, {"profiles": {"quick": "test"}, "studies": studies})


def _said(res: subprocess.CompletedProcess) -> str:
    """stderr with Rich's line wrapping undone."""
    return " ".join(res.stderr.split())


def _rollout_bytes(run: Path) -> list[bytes]:
    """Every stored train rollout of a run as raw float64 bytes (t, x, u, cost)."""
    from pirem.store import RunReader

    return [b"".join(np.ascontiguousarray(r[k], dtype=np.float64).tobytes() for k in ("t", "x", "u", "cost"))
            for r in RunReader(run).rollouts(kind="train")]


def _files(run: Path) -> dict[str, tuple[int, int]]:
    """File name -> (inode, mtime) of a run folder: changes when a file is rewritten."""
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in run.iterdir()}


def _wait_for(condition, what: str, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def _running(pid: int) -> bool:
    """Whether process ``pid`` runs (an exited process not yet reaped, a zombie, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.fixture(scope="module")
def specs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("specs")
    for name, doc in (("ilqr.yaml", ILQR), ("pilco.yaml", PILCO), ("broken.yaml", BROKEN), ("long.yaml", LONG)):
        _write(folder, name, doc)
    return folder


def test_manifest_problems_exit_2_one_line_each(specs, tmp_path):
    bad = _write(specs, "bad.yaml", {
        "profiles": {"quick": "test"},
        "studies": {"a": {"regenerates": ["table 3.1"], "seed": {"quick": [0]}, "specs": ["ilqr.yaml"]},
                    "b": {"regenerates": ["table 3.1"], "seeds": {"quik": [0]}, "specs": ["ilqr.yaml"]}},
        "profile": {}})
    res = pirem("sweep", bad, "--out", tmp_path / "out")
    assert res.returncode == 2
    said = _said(res)
    assert "studies.a.seed: unknown key" in said and f"{bad}: profile: unknown key" in said, said
    assert said.count("error: ") == 2 and "Traceback" not in said  # one message per problem

    undeclared = _write(specs, "undeclared.yaml", {"profiles": {"quick": "test"}, "studies": {
        "b": {"regenerates": ["table 3.1"], "seeds": {"quik": [0]}, "specs": ["ilqr.yaml"]}}})
    res = pirem("sweep", undeclared, "--out", tmp_path / "out")
    assert res.returncode == 2 and "studies.b.seeds.quik: unknown profile" in _said(res)

    missing = _manifest(specs, {"ilqr.yaml": [0], "nowhere/pilco.yaml": [0]}, "missing.yaml")
    res = pirem("sweep", missing, "--out", tmp_path / "out")
    assert res.returncode == 2 and "spec file not found" in _said(res) and "nowhere/pilco.yaml" in _said(res)

    good = _manifest(specs, {"ilqr.yaml": [0]}, "good.yaml")
    res = pirem("sweep", good, "--profile", "ful", "--out", tmp_path / "out")
    assert res.returncode == 2 and "--profile 'ful'" in _said(res)
    assert not (tmp_path / "out").exists()  # nothing ran, nothing was written


def test_thesis_manifest_names_existing_specs():
    from pirem.sweep import load_manifest, plan_runs

    manifest = load_manifest(ROOT / "experiments" / "thesis.yaml")
    quick = plan_runs(manifest, ROOT / "experiments", "quick")
    full = plan_runs(manifest, ROOT / "experiments", "full")
    assert {r.name for r in quick} < {r.name for r in full}
    assert len({r.name for r in full}) == len(full)
    assert all(Path(r.spec_path).is_file() for r in full)


@pytest.fixture(scope="module")
def local_sweep(specs, tmp_path_factory):
    """A local-pool sweep of iLQR, PILCO (2 seeds each) and a spec that fails; and PILCO seed 1 alone."""
    out = tmp_path_factory.mktemp("local")
    manifest = _manifest(specs, {"ilqr.yaml": [0, 1], "pilco.yaml": [0, 1], "broken.yaml": [0]})
    alone = tmp_path_factory.mktemp("alone")
    assert pirem("train", specs / "pilco.yaml", "--seed", 1, "--out", alone).returncode == 0
    res = pirem("sweep", manifest, "--out", out, "--workers", 2)
    return manifest, out, next(alone.iterdir()), res


def test_local_sweep_isolates_a_failing_run(local_sweep):
    _, out, _, res = local_sweep
    assert res.returncode == 1, res.stderr
    assert "tiny-broken-s0 failed:" in _said(res) and "ValueError" in _said(res)
    records = {r["run"]: r for r in json.loads((out / "report" / "sweep.json").read_text())}
    assert records["tiny-broken-s0"]["status"] == "failed" and "Traceback" in records["tiny-broken-s0"]["detail"]
    for name in ("tiny-ilqr-s0", "tiny-ilqr-s1", "tiny-pilco-s0", "tiny-pilco-s1"):
        assert records[name]["status"] == "done" and (out / name / "meta.mcap").is_file()
    assert records["tiny-pilco-s0"]["iterations"] == 3
    report = (out / "report" / "report.md").read_text()
    assert "| pilco | 2 |" in report and "| ilqr | 2 |" in report


def test_pool_and_train_alone_store_identical_rollouts(local_sweep, specs, tmp_path):
    _, out, alone, _ = local_sweep
    reference = _rollout_bytes(alone)
    assert len(reference) == 3
    assert _rollout_bytes(out / "tiny-pilco-s1") == reference
    assert _rollout_bytes(out / "tiny-pilco-s0") != reference  # another seed, other rollouts
    res = pirem("train", specs / "pilco.yaml", specs / "ilqr.yaml", "--seeds", "0-1", "--workers", 2, "--out", tmp_path)
    assert res.returncode == 0, res.stderr
    runs = {p.name.rsplit("-", 2)[0]: p for p in tmp_path.iterdir() if (p / "meta.mcap").is_file()}
    assert set(runs) == {"tiny-pilco-s0", "tiny-pilco-s1", "tiny-ilqr-s0", "tiny-ilqr-s1"}
    for name, run in runs.items():
        assert _rollout_bytes(run) == _rollout_bytes(out / name), name


def test_rerun_reuses_finished_runs(local_sweep, specs):
    manifest, out, _, _ = local_sweep
    before = {p.name: _files(p) for p in out.iterdir() if p.name.startswith("tiny-") and p.name != "tiny-broken-s0"}
    res = pirem("sweep", manifest, "--out", out, "--workers", 2)
    assert res.returncode == 1  # the broken spec fails again, nothing else runs
    records = {r["run"]: r["status"] for r in json.loads((out / "report" / "sweep.json").read_text())}
    assert records == {**{name: "reused" for name in before}, "tiny-broken-s0": "failed"}
    assert {p.name: _files(p) for p in out.iterdir() if p.name in before} == before

    changed = _write(specs, "pilco-changed.yaml", {**PILCO, "horizon": 11})
    conflict = _manifest(specs, {changed.name: [0]}, "conflict.yaml")
    res = pirem("sweep", conflict, "--out", out)
    assert res.returncode == 2 and "holds a run of another spec (differs in horizon)" in _said(res)


def test_ray_executor_stores_the_same_rollouts(local_sweep, tmp_path):
    pytest.importorskip("ray", reason='the Ray executor needs the extra: pip install -e ".[ray]"')
    manifest, local, _, _ = local_sweep
    res = pirem("sweep", manifest, "--out", tmp_path, "--executor", "ray", "--workers", 2)
    assert res.returncode == 1, res.stderr
    assert "tiny-broken-s0 failed:" in _said(res) and "ValueError" in _said(res)
    for name in ("tiny-ilqr-s0", "tiny-ilqr-s1", "tiny-pilco-s0", "tiny-pilco-s1"):
        assert _rollout_bytes(tmp_path / name) == _rollout_bytes(local / name), name


def test_sigkill_of_the_parent_then_rerun(specs, tmp_path):
    """Kill the sweep's parent once a run has finished and another is under way; re-run it."""
    from pirem.store import RunReader

    manifest = _manifest(specs, {"long.yaml": [0, 1, 2]}, "long-manifest.yaml")
    out = tmp_path / "out"
    names = [f"tiny-long-s{s}" for s in range(3)]
    parent = subprocess.Popen([sys.executable, "-m", "cli.main", "sweep", manifest, "--out", out, "--workers", "2"],
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _wait_for(lambda: any(len(list((out / n).glob("iter_*.mcap"))) == 5 for n in names if (out / n).is_dir())
                  or parent.poll() is not None, "no run finished")
        assert parent.poll() is None, "the sweep ended before it was killed"
        holders = [json.loads(p.read_text())["pid"] for p in (out / ".locks").glob("*.lock") if p.read_text()]
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        time.sleep(1.0)  # the workers notice their parent is gone within 0.2 s
        alive = [pid for pid in set(holders) if _running(pid)]
        assert not alive, f"workers {alive} outlived the killed parent"
    finally:
        if parent.poll() is None:
            os.killpg(parent.pid, signal.SIGKILL)
    complete = {n: _files(out / n) for n in names
                if (out / n).is_dir() and len(RunReader(out / n).iterations()) == 5}
    assert 1 <= len(complete) < 3

    res = pirem("sweep", manifest, "--out", out, "--workers", 2)
    assert res.returncode == 0, res.stderr
    records = {r["run"]: r["status"] for r in json.loads((out / "report" / "sweep.json").read_text())}
    assert {n for n, s in records.items() if s == "reused"} == set(complete)
    assert {p.name for p in out.iterdir()} == {*names, ".locks", "report"}  # no duplicated folder
    for n in names:
        assert RunReader(out / n).iterations() == list(range(5)), n
        assert not list((out / n).glob("*.tmp")), n
        assert len(_rollout_bytes(out / n)) == 5
    assert {n: _files(out / n) for n in complete} == complete  # finished runs untouched


def test_a_killed_worker_is_replaced_and_its_run_resumed(specs, tmp_path):
    from pirem.store import RunReader

    manifest = _manifest(specs, {"long.yaml": [0, 1]}, "two-long.yaml")
    sweep = subprocess.Popen([sys.executable, "-m", "cli.main", "sweep", manifest, "--out", tmp_path, "--workers", "2"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = tmp_path / ".locks" / "tiny-long-s0.lock"
    _wait_for(lambda: (tmp_path / "tiny-long-s0" / "iter_001.mcap").is_file(), "run s0 did not get going")
    os.kill(json.loads(lock.read_text())["pid"], signal.SIGKILL)
    _, stderr = sweep.communicate(timeout=300)
    assert sweep.returncode == 0, stderr
    for name in ("tiny-long-s0", "tiny-long-s1"):
        assert RunReader(tmp_path / name).iterations() == list(range(5)), name


def test_claim_remakes_a_half_created_folder_and_refuses_foreign_ones(tmp_path):
    from pirem.spec import parse_spec
    from pirem.store import StoreError
    from pirem.store.claim import RunBusy, claim_run, run_lock

    spec = parse_spec(ILQR).model_dump(mode="json")
    half = tmp_path / "half"
    half.mkdir()
    (half / "meta.mcap.tmp").write_bytes(b"\x89MCAP0\r\n")  # killed while writing meta.mcap
    writer = claim_run(tmp_path, "half", spec, 0)
    assert writer.run_dir == half and (half / "meta.mcap").is_file() and writer.spec == spec

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="not a run folder"):
        claim_run(tmp_path, "foreign", spec, 0)
    assert (foreign / "notes.txt").read_text() == "mine"

    with run_lock(tmp_path, "half"):
        with pytest.raises(RunBusy, match=f"pid.*{os.getpid()}"):
            with run_lock(tmp_path, "half", wait_s=0.3):
                pass
    with run_lock(tmp_path, "half", wait_s=0.0):  # released with its holder
        pass
