"""Wall time of one PILCO policy improvement on the ball and plate, searches in turn or at once.

Setting: ``experiments/ball_plate_{1d,2d}/pilco.yaml`` (GP fit, the warm-started search and
``policy.restarts`` searches from fresh random policies), planned after ``--rollouts`` random
rollouts of the spec's own plant (PILCO's random policy).  Each figure is the median wall
time of ``--runs`` plans with ``policy.search_workers`` 1 (one search after another, the
baseline) and 2 (forked workers), measured in the same process; "ratio" is 1 worker over 2.
Both plan the same policy (checked).  ``--n-inducing`` overrides ``gp.n_inducing``.

Run: ``python benchmarks/plate_search_workers.py [--dims 1] [--rollouts 3] [--runs 3]``.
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
from pirem.algorithms.pilco import Pilco, random_policy  # noqa: E402
from pirem.spec import load_spec  # noqa: E402
from pirem.systems import control_limit  # noqa: E402
from pirem.systems.base import run_episode  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dims", type=int, default=1, choices=(1, 2))
    ap.add_argument("--rollouts", type=int, default=3)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--n-inducing", type=int, default=None)
    args = ap.parse_args()

    base = load_spec(ROOT / "experiments" / f"ball_plate_{args.dims}d" / "pilco.yaml")
    if args.n_inducing is not None:
        base = base.model_copy(update={"gp": base.gp.model_copy(update={"n_inducing": args.n_inducing})})
    u_max = control_limit(base)
    exp = build_experiment(base)
    rng = np.random.default_rng(0)
    try:
        history = [run_episode(exp.plant, random_policy(base, u_max, rng), base.horizon, rng, -u_max, u_max)
                   for _ in range(args.rollouts)]
    finally:
        exp.plant.close()
    n = sum(r.steps for r in history)
    print(f"{args.dims}D PILCO, {args.rollouts} random rollouts ({n} transitions), n_inducing "
          f"{base.gp.n_inducing}, {1 + base.policy.restarts} searches of {base.policy.max_iter} iterations")
    times: dict[int, list[float]] = {1: [], 2: []}
    params: dict[int, np.ndarray] = {}
    for _ in range(args.runs):
        for workers in (1, 2):
            spec = base.model_copy(update={"policy": base.policy.model_copy(update={"search_workers": workers})})
            alg = Pilco(spec, exp.model, u_max)          # fresh: no warm start from the previous plan
            t0 = time.perf_counter()
            plan = alg.plan(args.rollouts, history, np.random.default_rng(1))
            times[workers].append(time.perf_counter() - t0)
            params[workers] = plan.policy.get_params()
    same = np.array_equal(params[1], params[2])
    t1, t2 = np.median(times[1]), np.median(times[2])
    print(f"search_workers 1: {t1:6.1f} s   search_workers 2: {t2:6.1f} s   ratio {t1 / t2:4.2f}   "
          f"same policy: {same}")


if __name__ == "__main__":
    main()
