"""Timings of moment matching (``pirem.gp.propagate``) and GP fitting.

Setting: the 2D ball-and-plate residual model -- input dimension 16 of which 8 are
deterministic (PIREM's approximate-model inputs), 6 outputs.  Exact GPs with
N in {100, 400, 1600} training points and FITC GPs with M in {50, 100, 200}
pseudo-inputs (N = 1600 training points).  Each entry is the median of >= 5 runs.
The "baseline" column is the same computation with the deterministic-dimension
factorisation switched off (all 16 dimensions treated as random); "ratio" is
baseline / factorised.

Usage: python benchmarks/gp.py [--no-fit] [--runs N]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from pirem.gp.moments import propagate  # noqa: E402

try:  # the GP classes are optional for this benchmark
    from pirem.gp import ExactGP, SparseGP  # noqa: E402
except Exception:  # pragma: no cover
    ExactGP = SparseGP = None

D, D_DET, E = 16, 8, 6


@dataclass
class SyntheticGP:
    support: np.ndarray
    beta: np.ndarray
    W: np.ndarray
    log_hyp: np.ndarray


def _kern(A, B, ll, lsf):
    il = np.exp(-ll)
    As, Bs = A * il, B * il
    d2 = (As * As).sum(1)[:, None] + (Bs * Bs).sum(1)[None, :] - 2 * As @ Bs.T
    return np.exp(2 * lsf - 0.5 * np.maximum(d2, 0))


def _spd_inv(K):
    L = np.linalg.cholesky(K)
    Li = np.linalg.solve(L, np.eye(K.shape[0]))
    return Li.T @ Li


def synthetic_data(rng, N):
    X = rng.normal(size=(N, D))
    Y = np.tanh(X @ rng.normal(size=(D, E)) / 4) + 0.05 * rng.normal(size=(N, E))
    return X, Y


def log_hyp(rng):
    return np.column_stack([np.log(2.0) + 0.3 * rng.normal(size=(E, D)),
                            np.zeros(E), np.full(E, np.log(0.05))])


def exact_gp(rng, N):
    """Exact GP; uses ExactGP.from_log_hyp when available."""
    X, Y = synthetic_data(rng, N)
    lh = log_hyp(rng)
    if ExactGP is not None:
        return ExactGP.from_log_hyp(X, Y, lh)
    beta, W = [], []
    for e in range(E):
        K = _kern(X, X, lh[e, :D], lh[e, D]) + np.exp(2 * lh[e, D + 1]) * np.eye(N)
        Wi = _spd_inv(K)
        W.append(Wi)
        beta.append(Wi @ Y[:, e])
    return SyntheticGP(np.broadcast_to(X, (E, N, D)), np.array(beta), np.array(W), lh)


def sparse_gp(rng, M, N=1600):
    """FITC GP; uses SparseGP.from_log_hyp when available."""
    X, Y = synthetic_data(rng, N)
    lh = log_hyp(rng)
    U = X[rng.choice(N, M, replace=False)]
    if SparseGP is not None:
        return SparseGP.from_log_hyp(X, Y, lh, U)
    beta, W = [], []
    for e in range(E):
        ll, lsf, sn2 = lh[e, :D], lh[e, D], np.exp(2 * lh[e, D + 1])
        Km = _kern(U, U, ll, lsf) + 1e-8 * np.eye(M)
        Kmn = _kern(U, X, ll, lsf)
        iKm = _spd_inv(Km)
        lam = np.exp(2 * lsf) - np.einsum("mn,mk,kn->n", Kmn, iKm, Kmn) + sn2
        iQm = _spd_inv(Km + (Kmn / lam) @ Kmn.T)
        beta.append(iQm @ (Kmn / lam) @ Y[:, e])
        W.append(iKm - iQm)
    return SyntheticGP(np.broadcast_to(U, (E, M, D)), np.array(beta), np.array(W), lh)


def test_input(rng):
    m = 0.3 * rng.normal(size=D)
    A = 0.2 * rng.normal(size=(D - D_DET, D - D_DET))
    s = np.zeros((D, D))
    s[: D - D_DET, : D - D_DET] = A @ A.T + 0.01 * np.eye(D - D_DET)
    return m, s


def median_time(fn, runs):
    fn()  # warm-up
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-fit", action="store_true", help="skip GP fit timings")
    ap.add_argument("--runs", type=int, default=7, help="runs per entry (>= 5)")
    args = ap.parse_args(argv)
    runs = max(5, args.runs)
    rng = np.random.default_rng(0)
    m, s = test_input(rng)

    cases = [("exact", "N", n, lambda n=n: exact_gp(rng, n)) for n in (100, 400, 1600)]
    cases += [("FITC", "M", k, lambda k=k: sparse_gp(rng, k)) for k in (50, 100, 200)]
    do_fit = not args.no_fit and ExactGP is not None and hasattr(ExactGP, "fit")

    print(f"propagate: D = {D} ({D_DET} deterministic), E = {E}; median of {runs} runs, ms")
    hdr = (f"{'GP':<6}{'size':>8} | {'plain':>9} {'baseline':>9} {'ratio':>6} | "
           f"{'derivs':>9} {'baseline':>9} {'ratio':>6}")
    if do_fit:
        hdr += f" | {'fit [s]':>8}"
    print(hdr)
    print("-" * len(hdr))
    for kind, lab, size, make in cases:
        gp = make()
        t_p = median_time(lambda: propagate(gp, m, s), runs)
        t_pb = median_time(lambda: propagate(gp, m, s, factorise=False), runs)
        t_d = median_time(lambda: propagate(gp, m, s, derivatives=True), runs)
        t_db = median_time(lambda: propagate(gp, m, s, derivatives=True, factorise=False), runs)
        line = (f"{kind:<6}{lab + '=' + str(size):>8} | {1e3 * t_p:9.2f} {1e3 * t_pb:9.2f} "
                f"{t_pb / t_p:6.2f} | {1e3 * t_d:9.2f} {1e3 * t_db:9.2f} {t_db / t_d:6.2f}")
        if do_fit:
            frng = np.random.default_rng(1)
            if kind == "exact":
                X, Y = synthetic_data(frng, size)
                fit_runs = 1 if size >= 1600 else 2
                fn = lambda: ExactGP.fit(X, Y, rng=frng, restarts=0)  # noqa: E731
            else:
                X, Y = synthetic_data(frng, 1600)
                fit_runs = 1
                fn = lambda: SparseGP.fit(X, Y, n_inducing=size, rng=frng, restarts=0)  # noqa: E731
            ts = []
            for _ in range(fit_runs):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
            line += f" | {np.median(ts):8.2f}"
        print(line, flush=True)
    print("\nbaseline = same propagate with factorise=False (all 16 dims treated as random)")
    if do_fit:
        print("fit: one evidence maximisation, restarts=0 (FITC on N=1600), median of 1-2 runs")


if __name__ == "__main__":
    main()
