"""PILCO on the public implementations' own pendulum tasks (issues 13 and 30).

Usage: python benchmarks/pilco_tasks.py [--tasks reference,gym,thesis] [--seeds 0-4]
                                        [--set policy.restarts=0 ...] [--out DIR]

Runs ``experiments/pendulum/pilco-<task>.yaml`` (``thesis``: ``pilco.yaml``, the thesis
pendulum) for each seed exactly as ``pirem train`` does (runs stored under --out, default a
temporary folder) and prints per seed the real rollouts (the random ones included), the
policy search's wall time as ``pirem train`` reports it (GP training plus policy learning,
summed over the iterations) and its CPU time (this process's, over the same calls; the other
jobs on a shared machine inflate it less than the wall time), the expected-cost evaluations
of L-BFGS, the wall time of the whole run and success (as the spec's ``stop.success``).
Per task it prints the successes, the median and the mean ± std of the rollouts and of both
times, beside the targets of issue 30 and the public implementation's figures measured on
this machine (quoted, not re-run: UCL-SML/pilco-matlab in GNU Octave 7.3, nrontsis/PILCO in
TensorFlow + GPflow).  ``--set key=value`` overrides a dotted spec key (value parsed as YAML)
for ablations.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli.main import parse_seeds  # noqa: E402
from pirem.algorithms import build_experiment, train  # noqa: E402
from pirem.spec import parse_spec  # noqa: E402
from pirem.store import RunWriter  # noqa: E402

#: Public implementations on their own task, as measured on this machine (issue 13):
#: successes / seeds, real rollouts to success, seconds of GP training plus policy learning.
PUBLIC = {
    "reference": {"name": "pilco-matlab (Octave)", "successes": "3/3", "rollouts": "2, 3, 3",
                  "search_s": "60, 110, 101"},
    "gym": {"name": "nrontsis/PILCO (TF)", "successes": "1/3 within 10", "rollouts": "8",
            "search_s": "480"},
}
#: Targets of issue 30 on seeds not tuned on: every seed succeeds (the gym task within 10 rollouts),
#: median real rollouts, median policy search [s] (``None``: no time target).
TARGETS = {"reference": (2, 5.0), "gym": (5, 30.0), "thesis": (3, None)}


@dataclass
class SeedResult:
    """One run: real rollouts, policy search wall and CPU seconds, L-BFGS evaluations, the run's
    wall seconds and success."""

    rollouts: int
    search_s: float
    search_cpu_s: float
    evaluations: int
    wall_s: float
    success: bool


def task_path(task: str) -> Path:
    return ROOT / "experiments" / "pendulum" / ("pilco.yaml" if task == "thesis" else f"pilco-{task}.yaml")


def set_key(data: dict, dotted: str, value) -> None:
    """``data[a][b] = value`` for ``dotted = "a.b"`` (intermediate mappings created)."""
    *path, last = dotted.split(".")
    for key in path:
        data = data.setdefault(key, {})
    data[last] = value


def train_seed(spec, out: Path) -> SeedResult:
    """Run ``spec`` as ``pirem train`` does, stored under ``out``; the CPU time of the policy
    search is this process's time inside the algorithm's ``plan`` calls."""
    writer = RunWriter.create(out, spec.model_dump(mode="json"), spec.seed)
    exp = build_experiment(spec)
    plan, cpu, evaluations = exp.algorithm.plan, [0.0], [0]

    def timed_plan(*args):
        c0 = time.process_time()
        result = plan(*args)
        cpu[0] += time.process_time() - c0
        evaluations[0] += result.record.evaluations or 0
        return result

    exp.algorithm.plan = timed_plan
    t0 = time.perf_counter()
    try:
        summaries = train(exp, writer)
    finally:
        exp.plant.close()
    last = summaries[-1]
    return SeedResult(last.real_rollouts, sum(s.policy_search_s for s in summaries), cpu[0], evaluations[0],
                      time.perf_counter() - t0, last.success)


def stats_rows(task: str, rows: list[SeedResult]) -> list[str]:
    """The task's median row (with the targets and the public implementation) and mean ± std row."""
    n = np.array([r.rollouts for r in rows], dtype=float)
    s = np.array([r.search_s for r in rows])
    c = np.array([r.search_cpu_s for r in rows])
    ok = sum(r.success for r in rows)
    target = ""
    if task in TARGETS:
        t_n, t_s = TARGETS[task]
        target = f"{len(rows)}/{len(rows)}, {t_n}" + ("" if t_s is None else f", {t_s:g} s")
    pub = PUBLIC.get(task)
    public = "" if pub is None else (f"{pub['name']}: {pub['successes']}, rollouts {pub['rollouts']}, "
                                     f"{pub['search_s']} s")

    def mean_std(v: np.ndarray) -> str:
        return f"{v.mean():.2f} ± {v.std(ddof=1) if v.size > 1 else 0.0:.2f}"

    med = (f"{task:<10} {'median':<6} {f'{ok}/{len(rows)}':>7} {np.median(n):>12g} {np.median(s):>14.2f} "
           f"{np.median(c):>14.2f}   target {target:<15} {public}")
    mean = f"{task:<10} {'mean':<6} {'':>7} {mean_std(n):>12} {mean_std(s):>14} {mean_std(c):>14}"
    return [med, mean]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="reference,gym")
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="pilco-tasks-"))
    seeds = parse_seeds(args.seeds)
    print(f"runs in {out}; load average {os.getloadavg()[0]:.2f}; overrides {args.set or 'none'}")
    print(f"{'task':<10} {'seed':>4} {'rollouts':>8} {'search [s]':>10} {'search CPU':>10} {'evals':>5} "
          f"{'run [s]':>8} success")
    results: dict[str, list[SeedResult]] = {}
    for task in args.tasks.split(","):
        path = task_path(task)
        data = yaml.safe_load(path.read_text())
        for item in args.set:
            key, _, value = item.partition("=")
            set_key(data, key, yaml.safe_load(value))
        for seed in seeds:
            r = train_seed(parse_spec({**data, "seed": seed}, str(path)), out)
            results.setdefault(task, []).append(r)
            print(f"{task:<10} {seed:>4} {r.rollouts:>8} {r.search_s:>10.2f} {r.search_cpu_s:>10.2f} "
                  f"{r.evaluations:>5} {r.wall_s:>8.1f} {'yes' if r.success else 'no'}", flush=True)
    print()
    print(f"{'task':<10} {'row':<6} {'success':>7} {'rollouts':>12} {'search [s]':>14} {'search CPU':>14}")
    for task, rows in results.items():
        print("\n".join(stats_rows(task, rows)))
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
