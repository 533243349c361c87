"""The pendulum study of thesis tables 3.1 and 3.2: five algorithms over several seeds.

Usage: python benchmarks/pendulum_study.py [--seeds 0-4] [--algorithms pilco,pirem,...] [--out DIR]

Runs every experiments/pendulum/<algorithm>.yaml for each seed exactly as ``pirem
train`` does (runs stored under --out, default a temporary folder), then prints per
seed: real rollouts, total policy-search time, success; and per algorithm the medians
beside the thesis' table 3.1 and the target of a tenth of its time.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli.main import parse_seeds  # noqa: E402
from pirem.algorithms import build_experiment, train  # noqa: E402
from pirem.registry import thesis_values  # noqa: E402
from pirem.report.tables import collect, render  # noqa: E402
from pirem.spec import load_spec  # noqa: E402
from pirem.store import RunWriter  # noqa: E402

ALGORITHMS = ["pilco", "pirem", "pilco-ilqr", "pirem-ilqr-open", "pirem-ilqr-closed"]


def train_seed(spec, out: Path):
    """Run ``spec`` as ``pirem train`` does, stored under ``out``: ``(summaries, wall seconds,
    CPU seconds of this process)``."""
    writer = RunWriter.create(out, spec.model_dump(mode="json"), spec.seed)
    exp = build_experiment(spec)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        summaries = train(exp, writer)
    finally:
        exp.plant.close()
    return summaries, time.perf_counter() - t0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--algorithms", default=",".join(ALGORITHMS))
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="pendulum-study-"))
    seeds = parse_seeds(args.seeds)
    print(f"runs in {out}")
    print(f"{'algorithm':<20} {'seed':>4} {'rollouts':>8} {'search [s]':>10} {'wall [s]':>9} success")
    results: dict[str, list[tuple[int, float, bool]]] = {}
    for name in args.algorithms.split(","):
        base = load_spec(ROOT / "experiments" / "pendulum" / f"{name}.yaml")
        for seed in seeds:
            summaries, wall, _ = train_seed(base.model_copy(update={"seed": seed}), out)
            last = summaries[-1]
            search = sum(s.policy_search_s for s in summaries)
            results.setdefault(name, []).append((last.real_rollouts, search, last.success))
            print(f"{name:<20} {seed:>4} {last.real_rollouts:>8} {search:>10.2f} {wall:>9.1f} {'yes' if last.success else 'no'}",
                  flush=True)
    print()
    print(f"{'algorithm':<20} {'success':>7} {'med. rollouts':>13} {'thesis':>6} {'med. search [s]':>15} "
          f"{'thesis [s]':>10} {'target [s]':>10} {'speed-up':>8}")
    for name, rows in results.items():
        n, s, ok = (np.array(c) for c in zip(*rows))
        thesis = thesis_values(name, "pendulum")
        med = float(np.median(s))
        print(f"{name:<20} {int(ok.sum()):>3}/{len(ok):<3} {np.median(n):>13g} {thesis.real_rollouts:>6} "
              f"{med:>15.2f} {thesis.policy_search_s:>10.0f} {thesis.policy_search_s / 10:>10.1f} "
              f"{thesis.policy_search_s / med if med else float('inf'):>7.0f}x")
    print()
    print(render(collect(out), "md"))


if __name__ == "__main__":
    main()
