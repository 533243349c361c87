"""Time GP fitting: ExactGP.fit over N and SparseGP.fit (FITC) over M.

    python benchmarks/gp_fit.py [--dim 16] [--out 6] [--exact 100 400 1600]
                                [--sparse-n 1600] [--inducing 50 100 200]
                                [--restarts 0] [--max-iter 100]

Synthetic smooth targets in D dimensions.  Prints, per configuration, the time of
one NLML + gradient evaluation, the full fit time, and the L-BFGS-B iterations
and evaluations used.  BLAS threads default to 1 (OPENBLAS_NUM_THREADS), which
is much faster than threaded BLAS for these matrix sizes on a shared machine.
"""
import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from pirem.gp import ExactGP, SparseGP  # noqa: E402
from pirem.gp.exact import exact_nlml, init_log_hyp_from_data  # noqa: E402
from pirem.gp.sparse import fitc_nlml  # noqa: E402


def make_data(rng, N, D, E):
    X = rng.normal(size=(N, D))
    P = rng.normal(size=(D, E)) / np.sqrt(D)
    Y = np.sin(2.0 * X @ P) + 0.3 * np.cos(X[:, :E]) + 0.05 * rng.normal(size=(N, E))
    return X, Y


def per_eval(fn, reps=3):
    fn()
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t) / reps


def summary(info):
    it = sum(r["iterations"] for r in info["runs"])
    ev = sum(r["evaluations"] for r in info["runs"])
    return it, ev


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, default=16)
    ap.add_argument("--out", type=int, default=6)
    ap.add_argument("--exact", type=int, nargs="*", default=[100, 400, 1600])
    ap.add_argument("--sparse-n", type=int, default=1600)
    ap.add_argument("--inducing", type=int, nargs="*", default=[50, 100, 200])
    ap.add_argument("--restarts", type=int, default=0)
    ap.add_argument("--max-iter", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    D, E = a.dim, a.out
    print(f"D={D} E={E} restarts={a.restarts} max_iter={a.max_iter} "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"{'kind':7s} {'N':>5s} {'M':>4s} {'eval [s]':>9s} {'fit [s]':>8s} {'iters':>6s} {'evals':>6s} {'nlml':>10s}")
    for N in a.exact:
        rng = np.random.default_rng(a.seed)
        X, Y = make_data(rng, N, D, E)
        h = init_log_hyp_from_data(X, Y)
        te = per_eval(lambda: exact_nlml(X, Y, h))
        t = time.perf_counter()
        gp = ExactGP.fit(X, Y, rng=rng, restarts=a.restarts, max_iter=a.max_iter)
        tf = time.perf_counter() - t
        it, ev = summary(gp.fit_info)
        print(f"{'exact':7s} {N:5d} {'-':>4s} {te:9.4f} {tf:8.2f} {it:6d} {ev:6d} "
              f"{gp.neg_log_marginal_likelihood():10.2f}", flush=True)
    for M in a.inducing:
        rng = np.random.default_rng(a.seed)
        N = a.sparse_n
        X, Y = make_data(rng, N, D, E)
        h = init_log_hyp_from_data(X, Y)
        U = X[rng.choice(N, size=M, replace=False)]
        te = per_eval(lambda: fitc_nlml(X, Y, h, U))
        t = time.perf_counter()
        sgp = SparseGP.fit(X, Y, n_inducing=M, rng=rng, restarts=a.restarts, max_iter=a.max_iter)
        tf = time.perf_counter() - t
        it, ev = summary(sgp.fit_info)
        print(f"{'sparse':7s} {N:5d} {M:4d} {te:9.4f} {tf:8.2f} {it:6d} {ev:6d} "
              f"{sgp.neg_log_marginal_likelihood():10.2f}  (incl. ExactGP init on 256 points)",
              flush=True)


if __name__ == "__main__":
    main()
