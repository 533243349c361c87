"""FITC fit time against the number of data points, on all of them or on ``gp.fit_points``.

The data: transitions of the 1D ball-and-plate residual GP's shape (8 inputs, 3 outputs,
100 pseudo-inputs, 200 L-BFGS iterations at most, warm-started from the hyperparameters of
the smallest set as the learning loop does), drawn from a smooth random function plus
noise.  Prints per N the median wall time of ``--runs`` fits and its ratio to the smallest
N, for the full fit and for ``fit_points`` (default 500).
Run: ``python benchmarks/gp_fit_scaling.py [--runs 3] [--sizes 480,960,1440] [--fit-points 500]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.gp import SparseGP  # noqa: E402


def data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, 8))
    W = np.random.default_rng(1).standard_normal((8, 3))
    Y = np.sin(X @ W) + 0.05 * rng.standard_normal((n, 3))
    return X, Y


def timed_fit(X, Y, init, fit_points, seed) -> float:
    t0 = time.perf_counter()
    SparseGP.fit(X, Y, n_inducing=100, rng=np.random.default_rng(seed), restarts=0, max_iter=200,
                 init_log_hyp=init, fit_points=fit_points)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--sizes", default="480,960,1440")
    ap.add_argument("--fit-points", type=int, default=500)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    X0, Y0 = data(sizes[0])
    init = SparseGP.fit(X0, Y0, n_inducing=100, rng=np.random.default_rng(0), restarts=0, max_iter=200).log_hyp
    print(f"{'N':>6} {'all points [s]':>15} {'ratio':>6} {f'fit_points={args.fit_points} [s]':>22} {'ratio':>6}")
    base = {}
    for n in sizes:
        X, Y = data(n)
        row = []
        for fp in (None, args.fit_points):
            t = float(np.median([timed_fit(X, Y, init, fp, seed) for seed in range(args.runs)]))
            base.setdefault(fp, t)
            row += [t, t / base[fp]]
        print(f"{n:6d} {row[0]:15.2f} {row[1]:6.2f} {row[2]:22.2f} {row[3]:6.2f}")


if __name__ == "__main__":
    main()
