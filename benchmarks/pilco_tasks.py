"""PILCO on the public implementations' own pendulum tasks (issue 13).

Usage: python benchmarks/pilco_tasks.py [--tasks reference,gym,thesis] [--seeds 0-4]
                                        [--set policy.restarts=0 ...] [--out DIR]

Runs ``experiments/pendulum/pilco-<task>.yaml`` (``thesis``: ``pilco.yaml``, the thesis
pendulum, for ablations across the three tasks) for each seed exactly as ``pirem train``
does (runs stored under --out, default a temporary folder) and prints per seed the real
rollouts (the random ones included), the total policy-search time (GP training plus
policy learning, wall time as ``pirem train`` reports it), the CPU time of the whole run
(which the other jobs on a shared machine inflate less than wall time; it includes the
simulated rollouts, a few milliseconds each) and success (last 0.5 s within 0.2 rad of upright); per task the
successes and medians beside the public implementation's figures measured on this
machine (quoted, not re-run: UCL-SML/pilco-matlab in GNU Octave 7.3, nrontsis/PILCO
in TensorFlow + GPflow) and the targets of issue 13.  ``--set key=value`` overrides a
dotted spec key (value parsed as YAML) for ablations.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli.main import parse_seeds  # noqa: E402
from pendulum_study import train_seed  # noqa: E402
from pirem.spec import parse_spec  # noqa: E402

#: Public implementations on their own task, as measured on this machine (issue 13):
#: successes / seeds, real rollouts to success, seconds of GP training plus policy learning.
PUBLIC = {
    "reference": {"name": "pilco-matlab (Octave)", "successes": "3/3", "rollouts": "2, 3, 3",
                  "search_s": "60, 110, 101"},
    "gym": {"name": "nrontsis/PILCO (TF)", "successes": "1/3 within 10", "rollouts": "8",
            "search_s": "480"},
}
#: Targets of issue 13 over seeds 0-4: successes, median real rollouts, median policy search [s].
TARGETS = {"reference": (5, 2, 5.0), "gym": (5, 5, 30.0)}


def set_key(data: dict, dotted: str, value) -> None:
    """``data[a][b] = value`` for ``dotted = "a.b"`` (intermediate mappings created)."""
    *path, last = dotted.split(".")
    for key in path:
        data = data.setdefault(key, {})
    data[last] = value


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
    print(f"{'task':<10} {'seed':>4} {'rollouts':>8} {'search [s]':>10} {'run CPU [s]':>11} {'wall [s]':>9} success")
    results: dict[str, list[tuple[int, float, float, bool]]] = {}
    for task in args.tasks.split(","):
        path = ROOT / "experiments" / "pendulum" / ("pilco.yaml" if task == "thesis" else f"pilco-{task}.yaml")
        data = yaml.safe_load(path.read_text())
        for item in args.set:
            key, _, value = item.partition("=")
            set_key(data, key, yaml.safe_load(value))
        for seed in seeds:
            summaries, wall, cpu = train_seed(parse_spec({**data, "seed": seed}, str(path)), out)
            last = summaries[-1]
            search = sum(s.policy_search_s for s in summaries)
            results.setdefault(task, []).append((last.real_rollouts, search, cpu, last.success))
            print(f"{task:<10} {seed:>4} {last.real_rollouts:>8} {search:>10.2f} {cpu:>11.2f} {wall:>9.1f} "
                  f"{'yes' if last.success else 'no'}", flush=True)
    print()
    print(f"{'task':<10} {'success':>7} {'med. rollouts':>13} {'med. search [s]':>15} {'(run CPU)':>9} "
          f"{'target':>14}   public implementation")
    for task, rows in results.items():
        n, s, c, ok = (np.array(v) for v in zip(*rows))
        head = (f"{task:<10} {int(ok.sum()):>3}/{len(ok):<3} {np.median(n):>13g} {np.median(s):>15.2f} "
                f"{np.median(c):>9.2f}")
        if task not in TARGETS:  # the thesis pendulum: no public implementation, no target
            print(head)
            continue
        t_ok, t_n, t_s = TARGETS[task]
        pub = PUBLIC[task]
        print(f"{head} {f'{t_ok}/5, {t_n}, {t_s:g} s':>14}   {pub['name']}: {pub['successes']}, "
              f"rollouts {pub['rollouts']}, {pub['search_s']} s")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
