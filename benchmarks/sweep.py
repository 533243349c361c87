"""Wall time of a sweep profile: 2 workers against 1, Ray against the local pool, and a kill.

Usage: python benchmarks/sweep.py [--manifest experiments/thesis.yaml] [--profile quick]
                                  [--repeat 1] [--no-ray] [--no-kill]

Each measurement runs ``pirem sweep MANIFEST --profile P --out <fresh folder>`` as a
user would (a subprocess, so start-up and the report are included) and prints the
median wall time over ``--repeat`` runs per configuration and the ratios against
``--workers 1``.  The kill test starts the same sweep with 2 workers, sends SIGKILL to
the parent once half of the runs are finished, checks that no worker outlives it,
runs the command again and prints how many runs were reused and whether every run
folder is complete, with no duplicate and no leftover temporary file.

Wall times mean something only on an otherwise idle machine: with other sessions
busy, Linux's autogroup scheduler gives each session one share of the cores, so the
local pool (workers in the sweep's session) gains nothing from a second worker, while
Ray's workers run in sessions of their own and get a share each.  The load average
is printed beside every run.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pirem.store import RunReader  # noqa: E402
from pirem.sweep import finished, load_manifest, plan_runs  # noqa: E402
from pirem.spec import parse_spec  # noqa: E402


def sweep_cmd(manifest: Path, profile: str, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "cli.main", "sweep", str(manifest), "--profile", profile, "--out", str(out), *extra]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_sweep(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds of ``cmd`` and the CPU seconds of its reaped process tree."""
    t0, cpu0 = time.perf_counter(), _children_cpu()
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        sys.exit(f"{' '.join(cmd)} exited {res.returncode}:\n{res.stderr}")
    return wall, _children_cpu() - cpu0


def is_complete(run_dir: Path, spec: dict) -> bool:
    if not (run_dir / "meta.mcap").is_file():
        return False
    return finished(parse_spec(spec), RunReader(run_dir).summaries())


def kill_and_rerun(manifest: Path, profile: str, base: Path) -> None:
    runs = plan_runs(load_manifest(manifest), manifest.parent, profile)
    out = base / "kill"
    cmd = sweep_cmd(manifest, profile, out, "--workers", "2")
    t0 = time.perf_counter()
    parent = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    while sum(is_complete(out / r.name, r.spec) for r in runs) < len(runs) // 2:
        if parent.poll() is not None:
            sys.exit("the sweep ended before half of its runs were finished")
        time.sleep(0.1)
    holders = {json.loads(p.read_text())["pid"] for p in (out / ".locks").glob("*.lock") if p.read_text()}
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    killed_at = time.perf_counter() - t0
    before = {r.name: {p.name: p.stat().st_mtime_ns for p in (out / r.name).iterdir()}
              for r in runs if is_complete(out / r.name, r.spec)}
    time.sleep(1.0)
    orphans = [pid for pid in holders if _alive(pid)]
    rerun, _ = timed_sweep(cmd)
    records = {r["run"]: r["status"] for r in json.loads((out / "report" / "sweep.json").read_text())}
    reused = {n for n, s in records.items() if s == "reused"}
    untouched = all({p.name: p.stat().st_mtime_ns for p in (out / n).iterdir()} == files for n, files in before.items())
    folders = sorted(p.name for p in out.iterdir() if p.is_dir() and p.name not in (".locks", "report"))
    complete = all(is_complete(out / r.name, r.spec) and not list((out / r.name).glob("*.tmp")) for r in runs)
    print(f"kill test: SIGKILL after {killed_at:.1f} s with {len(before)}/{len(runs)} runs finished; "
          f"workers still running 1 s later: {len(orphans)} of {len(holders)}")
    print(f"  re-run: {rerun:.1f} s, reused {len(reused)} (= the {len(before)} finished before the kill: "
          f"{reused == set(before)}), their files untouched: {untouched}")
    print(f"  run folders: {len(folders)} for {len(runs)} runs (expected names only: "
          f"{folders == sorted(r.name for r in runs)}), all complete without temporary files: {complete}")


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (Linux; an exited process not yet reaped, a zombie, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--manifest", type=Path, default=ROOT / "experiments" / "thesis.yaml")
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray executor")
    ap.add_argument("--no-pool", action="store_true", help="skip the local pools (time Ray alone)")
    ap.add_argument("--no-kill", action="store_true", help="skip the kill test")
    args = ap.parse_args()
    manifest = args.manifest.resolve()
    n_runs = len(plan_runs(load_manifest(manifest), manifest.parent, args.profile))
    configs = {} if args.no_pool else {"local, 1 worker": ("--workers", "1"), "local, 2 workers": ("--workers", "2")}
    if not args.no_ray:
        configs["ray, 2 CPUs"] = ("--workers", "2", "--executor", "ray")
    base = Path(tempfile.mkdtemp(prefix="sweep-bench-"))
    print(f"{manifest.name} --profile {args.profile}: {n_runs} runs; folders under {base}; "
          f"load before: {os.getloadavg()[0]:.2f}")
    walls: dict[str, list[float]] = {name: [] for name in configs}
    for i in range(args.repeat):
        for name, extra in configs.items():
            out = base / f"{name.replace(', ', '-').replace(' ', '')}-{i}"
            wall, cpu = timed_sweep(sweep_cmd(manifest, args.profile, out, *extra))
            walls[name].append(wall)
            print(f"  {name:<18} run {i}: {wall:6.1f} s wall, {cpu:6.1f} s CPU of its process tree "
                  f"(load {os.getloadavg()[0]:.2f})", flush=True)
    median = {name: statistics.median(w) for name, w in walls.items()}
    print(f"\n{'configuration':<18} {'median wall [s]':>15} {'speed-up vs 1 worker':>21}")
    for name, m in median.items():
        ratio = f"{median['local, 1 worker'] / m:>20.2f}x" if "local, 1 worker" in median else ""
        print(f"{name:<18} {m:>15.1f} {ratio}")
    if "ray, 2 CPUs" in median and "local, 2 workers" in median:
        print(f"ray / local pool (2 workers): {median['ray, 2 CPUs'] / median['local, 2 workers']:.2f}")
    if not args.no_kill:
        print()
        kill_and_rerun(manifest, args.profile, base)


if __name__ == "__main__":
    main()
