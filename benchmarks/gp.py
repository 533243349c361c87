"""Timings of moment matching (``pirem.gp.propagate``) and GP fitting.

Setting: the 2D ball-and-plate residual model -- input dimension 16 of which 8 are
deterministic (PIREM's approximate-model inputs), 6 outputs.  Exact GPs with
N in {100, 400, 1600} training points and FITC GPs with M in {50, 100, 200}
pseudo-inputs (N = 1600 training points).  Each entry is the median of >= 5 runs.
The "baseline" column is the same computation with the deterministic-dimension
factorisation switched off (all 16 dimensions treated as random); "ratio" is
baseline / factorised.

The "8-dim" column is the same GP restricted to the 8 random dimensions (what the
factorised 16-dim call should cost about as much as).  The calls of one row are
interleaved run by run so that load from other processes affects them alike.  BLAS
runs single-threaded unless ``--threads`` says otherwise (small matrix products are
faster that way, and timings on a shared machine are steadier).

Usage: python benchmarks/gp.py [--no-fit] [--runs N] [--threads T] [--fit-max-iter K]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass


def _threads_from_argv() -> str:
    for i, a in enumerate(sys.argv):
        if a == "--threads" and i + 1 < len(sys.argv):
            return sys.argv[i + 1]
        if a.startswith("--threads="):
            return a.split("=", 1)[1]
    return "1"


for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, _threads_from_argv())

import numpy as np  # noqa: E402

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


def interleaved_medians(fns, runs):
    """Median wall and CPU (process) time of each callable; run i of every callable
    before run i + 1."""
    for fn in fns:
        fn()  # warm-up
    wall = np.zeros((runs, len(fns)))
    cpu = np.zeros((runs, len(fns)))
    for i in range(runs):
        for j, fn in enumerate(fns):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[i, j] = time.perf_counter() - t0
            cpu[i, j] = time.process_time() - c0
    return np.median(wall, axis=0), np.median(cpu, axis=0)


def restrict(gp, dims):
    """The same GP on the input dimensions ``dims`` only (for the 8-dim reference)."""
    lh = np.asarray(gp.log_hyp)
    Dfull = np.asarray(gp.support).shape[-1]
    cols = list(dims) + [Dfull, Dfull + 1]
    return SyntheticGP(np.asarray(gp.support)[:, :, dims], np.asarray(gp.beta),
                       np.asarray(gp.W), lh[:, cols])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-fit", action="store_true", help="skip GP fit timings")
    ap.add_argument("--runs", type=int, default=15, help="runs per entry (>= 5)")
    ap.add_argument("--threads", type=int, default=1, help="BLAS threads (default 1)")
    ap.add_argument("--fit-max-iter", type=int, default=30,
                    help="L-BFGS iterations per fit (default 30; exact N=1600 is slow)")
    args = ap.parse_args(argv)
    runs = max(5, args.runs)
    rng = np.random.default_rng(0)
    m, s = test_input(rng)
    Dr = D - D_DET
    m8, s8 = m[:Dr], s[:Dr, :Dr]

    cases = [("exact", "N", n, lambda n=n: exact_gp(rng, n)) for n in (100, 400, 1600)]
    cases += [("FITC", "M", k, lambda k=k: sparse_gp(rng, k)) for k in (50, 100, 200)]
    do_fit = (not args.no_fit and ExactGP is not None and hasattr(ExactGP, "fit")
              and SparseGP is not None and hasattr(SparseGP, "fit"))

    hdr = (f"{'GP':<6}{'size':>7} | {'plain':>8} {'baseline':>8} {'ratio':>5} {'8-dim':>8} | "
           f"{'derivs':>8} {'baseline':>8} {'ratio':>5} {'8-dim':>8}")
    rows_wall, rows_cpu = [], []

    def row(kind, lab, size, t):
        return (f"{kind:<6}{lab + '=' + str(size):>7} | {t[0]:8.2f} {t[1]:8.2f} "
                f"{t[1] / t[0]:5.2f} {t[2]:8.2f} | {t[3]:8.2f} {t[4]:8.2f} {t[4] / t[3]:5.2f} "
                f"{t[5]:8.2f}")

    print(f"propagate: D = {D} ({D_DET} deterministic), E = {E}; median of {runs} runs "
          f"(5 for N = 1600); BLAS threads = {os.environ['OPENBLAS_NUM_THREADS']}")
    print("\nwall-clock time per call [ms]" + (" and fit time [s]" if do_fit else ""))
    print(hdr + (f" | {'fit [s]':>8}" if do_fit else ""))
    print("-" * (len(hdr) + (11 if do_fit else 0)))
    for kind, lab, size, make in cases:
        gp = make()
        g8 = restrict(gp, np.arange(Dr))
        r = runs if size < 1600 else 5
        tw, tc = interleaved_medians([
            lambda: propagate(gp, m, s),
            lambda: propagate(gp, m, s, factorise=False),
            lambda: propagate(g8, m8, s8),
            lambda: propagate(gp, m, s, derivatives=True),
            lambda: propagate(gp, m, s, derivatives=True, factorise=False),
            lambda: propagate(g8, m8, s8, derivatives=True),
        ], r)
        line = row(kind, lab, size, 1e3 * tw)
        rows_cpu.append(row(kind, lab, size, 1e3 * tc))
        if do_fit:
            frng = np.random.default_rng(1)
            if kind == "exact":
                X, Y = synthetic_data(frng, size)
                fn = lambda: ExactGP.fit(X, Y, rng=frng, restarts=0,  # noqa: E731
                                         max_iter=args.fit_max_iter)
            else:
                X, Y = synthetic_data(frng, 1600)
                fn = lambda: SparseGP.fit(X, Y, n_inducing=size, rng=frng,  # noqa: E731
                                          restarts=0, max_iter=args.fit_max_iter)
            t0 = time.perf_counter()
            fn()
            line += f" | {time.perf_counter() - t0:8.2f}"
        print(line, flush=True)
    print("\nCPU (process) time per call [ms] -- insensitive to other processes' load")
    print(hdr)
    print("-" * len(hdr))
    for line in rows_cpu:
        print(line)
    print("\nbaseline = the same call with factorise=False (all 16 dims treated as random);"
          " ratio = baseline / factorised")
    print("8-dim = the same GP restricted to the 8 random input dimensions")
    if do_fit:
        print(f"fit [s] = one evidence maximisation, restarts=0, max_iter={args.fit_max_iter}, "
              "on synthetic data (FITC: N = 1600, hyperparameters initialised by an exact "
              "fit on 256 points), single run")


if __name__ == "__main__":
    main()
