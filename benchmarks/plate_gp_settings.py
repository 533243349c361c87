"""The 1D plate PILCO spec's GP settings: FITC from 200 points on, and ``gp.fit_points``.

On PILCO's random rollouts of the 1D rigid-ball plate (tilt changes held 0.5 s, the
constant-velocity Kalman filter, the spec's per-output inputs; benchmarks/plate_model.py):

* two training rollouts (about 300 points, the spec's second policy search): the exact GP
  against FITC with 100 pseudo-inputs (``gp.sparse_above: 200``): fit time, one-step RMSE
  on a held-out rollout, and the time of one policy-search evaluation (expected cost and
  gradient over 160 steps, 20 RBF centres);
* nine training rollouts (about 1400 points): FITC fitted on all of them against fitted on
  ``gp.fit_points: 480`` random ones (the predictor conditions on all): fit time and RMSE.

Times are medians of ``--runs`` in one process, with ratios to the first setting.
Run: ``python benchmarks/plate_gp_settings.py [--runs 3] [--seed 0]``.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from plate_model import held_out_scores, random_rollout  # noqa: E402

from pirem.algorithms.costs import saturating_cost  # noqa: E402
from pirem.algorithms.dataset import active_inputs, training_set  # noqa: E402
from pirem.algorithms.pilco import init_policy, start_distribution  # noqa: E402
from pirem.algorithms.policy_search import expected_cost, prepare_gp  # noqa: E402
from pirem.gp import fit_gp  # noqa: E402
from pirem.spec import load_spec  # noqa: E402
from pirem.systems import control_limit  # noqa: E402

SPEC = Path(__file__).resolve().parents[1] / "experiments" / "ball_plate_1d_rigid" / "pilco.yaml"


def median_time(f, runs: int) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(runs):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    spec = load_spec(SPEC)
    g = spec.gp
    rolls = [random_rollout(1, 100 * args.seed + i, "kalman", 0.5) for i in range(10)]
    test = rolls[-1]
    cost = saturating_cost(spec)
    m0, s0 = start_distribution(spec)
    u_max = control_limit(spec)

    def fit(train, sparse_above, fit_points):
        X, Y, rec = training_set(train, "transition", 2)
        active = active_inputs(rec["columns"], g.input_groups, Y.shape[1])
        return fit_gp(X, Y, np.random.default_rng(args.seed), sparse_above=sparse_above, n_inducing=g.n_inducing,
                      restarts=0, max_iter=g.max_iter, fit_points=fit_points, active=active), X.shape[0]

    print(f"1D plate, random rollouts (seed {args.seed}), medians of {args.runs} runs")
    print(f"{'setting':<34} {'N':>5} {'fit s':>7} {'ratio':>6} {'eval s':>7} {'ratio':>6}  held-out RMSE dx, dv, dtheta")
    train = rolls[:2]
    states = np.concatenate([r.x for r in train])
    policy = init_policy(spec, states, u_max, np.random.default_rng(1))
    base = {}
    for name, sparse_above in (("exact GP", 10_000), ("FITC, 100 pseudo-inputs", 200)):
        t_fit, (gp, n) = median_time(lambda: fit(train, sparse_above, None), args.runs)
        pg = prepare_gp(gp)
        t_eval, _ = median_time(lambda: expected_cost(policy, pg, m0, s0, spec.horizon, cost), args.runs)
        base.setdefault("fit", t_fit)
        base.setdefault("eval", t_eval)
        rmse, _ = held_out_scores(gp, test)
        print(f"{name:<34} {n:>5} {t_fit:>7.2f} {t_fit / base['fit']:>6.2f} {t_eval:>7.3f} "
              f"{t_eval / base['eval']:>6.2f}  " + ", ".join(f"{r:.2e}" for r in rmse))
    train = rolls[:9]
    base = {}
    for name, fit_points in (("FITC fitted on all points", None), ("FITC fitted on 480 points", 480)):
        t_fit, (gp, n) = median_time(lambda: fit(train, 200, fit_points), args.runs)
        base.setdefault("fit", t_fit)
        rmse, _ = held_out_scores(gp, test)
        print(f"{name:<34} {n:>5} {t_fit:>7.2f} {t_fit / base['fit']:>6.2f} {'':>7} {'':>6}  "
              + ", ".join(f"{r:.2e}" for r in rmse))


if __name__ == "__main__":
    main()
