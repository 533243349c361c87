"""Timings of one policy-search evaluation (expected cost and its analytic gradient).

Setting: the thesis pendulum (experiments/pendulum/pilco.yaml: 40 steps, 50 RBF centres,
one control) with a transition GP on three rollouts (N = 120), and PIREM's residual task
(experiments/pendulum/pirem.yaml) with a residual GP on the same amount of data.  Each
entry is the median CPU time of ``--runs`` calls; "ratio" is J+gradient against J alone
(the cost of the forward tangents), measured in the same process.

Usage: python benchmarks/policy_search.py [--runs N]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from pirem.algorithms import build_experiment  # noqa: E402
from pirem.algorithms.dataset import residual_dataset, transition_dataset  # noqa: E402
from pirem.algorithms.loop import execute  # noqa: E402
from pirem.algorithms.pilco import fit_dynamics_gp, init_rbf_policy, start_distribution  # noqa: E402
from pirem.algorithms.policy_search import ResidualTask, expected_cost, prepare_gp  # noqa: E402
from pirem.spec import load_spec  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def _rollouts(exp, alg, n_random: int, rng):
    """The first rollout of the algorithm, then random RBF policies."""
    history = [execute(exp, alg.plan(0, [], np.random.default_rng([0, 0])).policy, rng)]
    for _ in range(n_random):
        history.append(execute(exp, init_rbf_policy(50, history[0].x, alg.u_max, rng), rng))
    return history


def pilco_problem():
    spec = load_spec(os.path.join(ROOT, "experiments/pendulum/pilco.yaml"))
    exp = build_experiment(spec)
    alg = exp.algorithm
    rng = np.random.default_rng(3)
    history = _rollouts(exp, alg, 2, rng)
    X, Y = transition_dataset(history, alg.angle_idx)
    gp = prepare_gp(fit_dynamics_gp(spec, X, Y, np.random.default_rng(1), None))
    pol = init_rbf_policy(spec.policy.n_basis, history[0].x, alg.u_max, np.random.default_rng(2))
    m0, s0 = start_distribution(spec)
    return X.shape[0], lambda g: expected_cost(pol, gp, m0, s0, spec.horizon, alg.cost, alg.angle_idx, gradient=g)


def pirem_problem():
    spec = load_spec(os.path.join(ROOT, "experiments/pendulum/pirem.yaml"))
    exp = build_experiment(spec)
    alg = exp.algorithm
    rng = np.random.default_rng(3)
    history = _rollouts(exp, alg, 2, rng)
    nom: ResidualTask = alg.nominal
    X, Y = residual_dataset(history, nom.x_a, nom.u_a)
    gp = prepare_gp(fit_dynamics_gp(spec, X, Y, np.random.default_rng(1), None))
    dxs = np.concatenate([r.x - nom.x_a for r in history])
    pol = init_rbf_policy(spec.policy.n_basis, dxs, alg.u_max, np.random.default_rng(2))
    m0, s0 = start_distribution(spec)
    T = min(spec.horizon, nom.u_a.shape[0])
    return X.shape[0], lambda g: expected_cost(pol, gp, m0 - nom.x_a[0], s0, T, alg.cost, residual=nom, gradient=g)


def median_ms(fn, runs: int) -> float:
    ts = []
    for _ in range(runs):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return 1e3 * float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="runs per entry")
    args = ap.parse_args(argv)
    print("CPU time per evaluation [ms] (median of %d)" % args.runs)
    print(f"{'task':28s} {'N':>5s} {'J':>8s} {'J+grad':>8s} {'ratio':>6s}")
    for name, make in (("PILCO pendulum (T=40)", pilco_problem), ("PIREM residual (T=40)", pirem_problem)):
        N, fn = make()
        fn(True)
        tj, tg = median_ms(lambda: fn(False), args.runs), median_ms(lambda: fn(True), args.runs)
        print(f"{name:28s} {N:5d} {tj:8.1f} {tg:8.1f} {tg / tj:6.2f}")


if __name__ == "__main__":
    main()
