"""Wall time of one iteration's evaluation episodes, run in turn or in forked workers.

Setting: the model plan of ``experiments/ball_plate_{1d,2d}/ilqr.yaml`` (the sponge ball, or
``--ball``), executed ``stop.evaluation_episodes`` times by :func:`pirem.algorithms.loop.evaluate`
with ``stop.evaluation_workers`` 1 (the baseline) and 2, interleaved in the same process; each
figure is the median of ``--runs``.  The episodes of both are checked to be bit for bit equal.

Run: ``python benchmarks/evaluation_workers.py [--dims 1] [--ball sponge] [--runs 3]``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pirem.algorithms import build_experiment  # noqa: E402
from pirem.algorithms.loop import evaluate  # noqa: E402
from pirem.spec import load_spec  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dims", type=int, default=1, choices=(1, 2))
    ap.add_argument("--ball", default="sponge", choices=("rigid", "sponge", "water", "rice"))
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()

    spec = load_spec(ROOT / "experiments" / f"ball_plate_{args.dims}d" / "ilqr.yaml")
    spec = spec.model_copy(update={"system": spec.system.model_copy(update={"ball": args.ball})})
    exp = build_experiment(spec)
    policy = exp.algorithm.plan(0, [], np.random.default_rng(0)).policy
    times: dict[int, list[float]] = {1: [], 2: []}
    episodes: dict[int, list] = {}
    try:
        for _ in range(args.runs):
            for workers in (1, 2):
                exp.spec = spec.model_copy(update={"stop": spec.stop.model_copy(update={"evaluation_workers": workers})})
                t0 = time.perf_counter()
                episodes[workers] = evaluate(exp, policy, 0)
                times[workers].append(time.perf_counter() - t0)
    finally:
        exp.plant.close()
    same = all(np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u) for a, b in zip(episodes[1], episodes[2]))
    n = spec.stop.evaluation_episodes
    print(f"{args.dims}D plate, {args.ball} ball, {n} evaluation episodes of {spec.horizon} steps, "
          f"median of {args.runs}")
    print("| workers | wall [s] | ratio |")
    print("|---|---|---|")
    base = float(np.median(times[1]))
    for workers in (1, 2):
        med = float(np.median(times[workers]))
        print(f"| {workers} | {med:.2f} | {base / med:.2f} |")
    print(f"episodes bit for bit equal: {same}")


if __name__ == "__main__":
    main()
