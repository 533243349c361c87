"""Timings of one policy-search evaluation (expected cost and its analytic gradient) and of
belief-space iLQR's dynamics Jacobians.

Settings: the thesis pendulum (experiments/pendulum/pilco.yaml: 40 steps, one control) with a
transition GP on three rollouts (N = 120), PIREM's residual task (experiments/pendulum/pirem.yaml)
with a residual GP on the same amount of data, and a 2D-plate-sized task (6 states, 2 controls,
no angles: a FITC GP with 8 inputs, 6 outputs and 50 pseudo-inputs on synthetic data, an RBF
policy of 50 centres, 160 steps).  Each entry is the median CPU time of ``--runs`` calls, back
to back in one process; "ratio" is J+gradient against J alone.  "MFLOP" estimates the
floating-point work of one J+gradient (:func:`flop_estimate`: the P x P pair products of the SE
moment core and the tangent pushes), "at gemm" the time that work takes at the rate this
process measures for a 200 x 200 matrix product: the floor numpy's per-call overhead sits on.
The iLQR rows time ``dynamics.derivatives`` along a 40-step trajectory, per step.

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
from pirem.algorithms.belief_ilqr import GPBeliefDynamics, ResidualBeliefDynamics  # noqa: E402
from pirem.algorithms.policy_search import ResidualTask, expected_cost, prepare_gp  # noqa: E402
from pirem.control.policies import RBFPolicy  # noqa: E402
from pirem.control.trig_cost import TrigSaturatingCost  # noqa: E402
from pirem.gaussian import pack  # noqa: E402
from pirem.gp import ExactGP  # noqa: E402
from pirem.gp.sparse import SparseGP  # noqa: E402
from pirem.spec import load_spec  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def _rollouts(exp, alg, n_random: int, rng):
    """The first rollout of the algorithm, then random RBF policies."""
    history = [execute(exp, alg.plan(0, [], np.random.default_rng([0, 0])).policy, rng)]
    for _ in range(n_random):
        history.append(execute(exp, init_rbf_policy(50, history[0].x, alg.u_max, rng), rng))
    return history


def _setup(algorithm: str):
    """Spec, algorithm and three real rollouts of ``experiments/pendulum/<algorithm>.yaml``."""
    spec = load_spec(os.path.join(ROOT, f"experiments/pendulum/{algorithm}.yaml"))
    exp = build_experiment(spec)
    return spec, exp.algorithm, _rollouts(exp, exp.algorithm, 2, np.random.default_rng(3))


def pilco_problem():
    spec, alg, history = _setup("pilco")
    X, Y = transition_dataset(history, alg.angle_idx)
    gp = prepare_gp(fit_dynamics_gp(spec, X, Y, np.random.default_rng(1), None))
    pol = init_rbf_policy(spec.policy.n_basis, history[0].x, alg.u_max, np.random.default_rng(2))
    m0, s0 = start_distribution(spec)
    return _sizes(gp, pol, spec.horizon), lambda g: expected_cost(pol, gp, m0, s0, spec.horizon, alg.cost,
                                                                  alg.angle_idx, gradient=g)


def pirem_problem():
    spec, alg, history = _setup("pirem")
    nom: ResidualTask = alg.nominal
    X, Y = residual_dataset(history, nom.x_a, nom.u_a)
    gp = prepare_gp(fit_dynamics_gp(spec, X, Y, np.random.default_rng(1), None))
    dxs = np.concatenate([r.x - nom.x_a for r in history])
    pol = init_rbf_policy(spec.policy.n_basis, dxs, alg.u_max, np.random.default_rng(2))
    m0, s0 = start_distribution(spec)
    T = min(spec.horizon, nom.u_a.shape[0])
    return _sizes(gp, pol, T), lambda g: expected_cost(pol, gp, m0 - nom.x_a[0], s0, T, alg.cost, residual=nom,
                                                       gradient=g)


def _sizes(gp, pol, T) -> dict:
    """The sizes :func:`flop_estimate` reads: GP outputs, support, inputs; states, controls,
    policy centres; steps."""
    E, P, D = gp.support.shape
    return {"E": E, "P": P, "D": D, "n": pol.centres.shape[1], "k": pol.control_dim, "N": pol.n_basis, "T": T}


def plate_problem():
    """The 2D plate's sizes: FITC GP on [x, y, vx, vy, tx, ty, ux, uy] -> 6 changes."""
    rng = np.random.default_rng(5)
    n, k, T, M = 6, 2, 160, 50
    X = np.concatenate([rng.normal(size=(400, n)) * 0.3, rng.normal(size=(400, k)) * 0.05], axis=1)
    Y = 0.05 * np.tanh(X[:, :n] @ rng.normal(size=(n, n)) * 0.5 + X[:, n:] @ rng.normal(size=(k, n)))
    lh = np.column_stack([np.log(np.full((n, n + k), 1.5)), np.full(n, np.log(0.05)), np.full(n, np.log(0.005))])
    gp = prepare_gp(SparseGP.from_log_hyp(X, Y, lh, X[rng.choice(400, M, replace=False)]))
    pol = RBFPolicy(rng.normal(size=(50, n)) * 0.3, 0.1 * rng.normal(size=(50, k)), np.zeros((k, n)), 0.0026)
    cost = TrigSaturatingCost(np.zeros(n), np.ones(n), 0.5)
    m0, s0 = np.array([0.6, 0.7, 0, 0, 0, 0]), np.diag([1e-4, 1e-4, 1e-6, 1e-6, 1e-8, 1e-8])
    return _sizes(gp, pol, T), lambda g: expected_cost(pol, gp, m0, s0, T, cost, (), gradient=g)


def flop_estimate(E, P, D, n, k, N, T) -> float:
    """Floating-point operations of one J+gradient: per step, the GP's and the policy's output
    pairs each form a P x P matrix (a product with D + 2 columns, its exponential counted as
    10, the weighted sums and the gradient's product with D columns) and the tangent pushes
    contract the (m, s) Jacobians with K = N (n + 1) + k n parameter columns."""
    K = N * (n + 1) + k * n

    def core(E, P, D):
        pairs = E * (E + 1) // 2
        return pairs * P * P * (2 * (D + 2) + 10 + 2 * D + 4)

    def push(E, D, R):
        return 2 * (E + E * E + R * E) * (D + D * D) * K

    return T * (core(E, P, D) + core(k, N, n) + push(E, D, n) + push(k, n, n))


def gemm_rate() -> float:
    """FLOP/s of a 200 x 200 matrix product in this process."""
    a = np.random.default_rng(0).normal(size=(200, 200))
    t = median_s(lambda: a @ a, 30)
    return 2 * 200**3 / t


def ilqr_problems():
    """Belief-iLQR dynamics on the pendulum's sizes (T = 40): PILCO-iLQR with feedback K_c,
    PIREM-iLQR closed loop with the linear prior; their derivatives along a trajectory."""
    rng = np.random.default_rng(7)
    n, k, T = 2, 1, 40

    def gp(D):
        X = rng.normal(size=(120, D))
        Y = 0.3 * np.sin(X @ rng.normal(size=(D, n)))
        lh = np.column_stack([np.zeros((n, D)), np.full(n, np.log(0.5)), np.full(n, np.log(0.05))])
        return ExactGP.from_log_hyp(X, Y, lh)

    b = np.stack([pack(0.1 * rng.normal(size=n), np.diag([0.01, 0.02])) for _ in range(T)])
    u = 0.3 * rng.normal(size=(T, k))
    pilco = GPBeliefDynamics(gp(n + 2 + k), n, (1,), K_c=0.3 * rng.normal(size=(T, k, n)))
    xa, ua = 0.1 * rng.normal(size=(T + 1, n)), 0.2 * rng.normal(size=(T, k))
    pirem = ResidualBeliefDynamics(gp(2 * n + 2 * k), xa, ua, K_a=rng.normal(size=(T, k, n)),
                                   prior=0.2 * rng.normal(size=(T, n, n + k)))
    return [("PILCO-iLQR K_c (T=40)", lambda: pilco.derivatives(b, u, np.arange(T))),
            ("PIREM-iLQR prior (T=40)", lambda: pirem.derivatives(b, u, np.arange(T)))]


def median_s(fn, runs: int) -> float:
    ts = []
    for _ in range(runs):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return float(np.median(ts))


def median_ms(fn, runs: int) -> float:
    return 1e3 * median_s(fn, runs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="runs per entry")
    args = ap.parse_args(argv)
    rate = gemm_rate()
    print("CPU time per evaluation [ms] (median of %d); gemm rate %.1f GFLOP/s" % (args.runs, rate / 1e9))
    print(f"{'task':28s} {'P':>5s} {'J':>8s} {'J+grad':>8s} {'ratio':>6s} {'MFLOP':>7s} {'at gemm':>8s}")
    tasks = (("PILCO pendulum (T=40)", pilco_problem), ("PIREM residual (T=40)", pirem_problem),
             ("2D plate FITC (T=160)", plate_problem))
    for name, make in tasks:
        sz, fn = make()
        fn(True)
        tj, tg = median_ms(lambda: fn(False), args.runs), median_ms(lambda: fn(True), args.runs)
        fl = flop_estimate(**sz)
        print(f"{name:28s} {sz['P']:5d} {tj:8.1f} {tg:8.1f} {tg / tj:6.2f} {fl / 1e6:7.1f} {1e3 * fl / rate:8.1f}")
    print("belief-iLQR dynamics derivatives [ms per step]")
    for name, fn in ilqr_problems():
        fn()
        print(f"{name:28s} {median_ms(fn, args.runs) / 40:8.3f}")


if __name__ == "__main__":
    main()
