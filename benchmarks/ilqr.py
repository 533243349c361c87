"""Timing of control-limited iLQR (pirem.control.ilqr).

Prints the median (over --runs runs, default 5) wall time per iLQR iteration and the
number of iterations to converge for

* the pendulum swing-up (friction 0.1, dt 0.1, horizon 40, |u| <= 5 N m) with
  finite-difference derivatives and with analytic Jacobians (RK4 variational
  equations) + analytic quadratic-cost derivatives;
* a toy 2D ball-on-plate model (6 states, 2 controls, horizon 100, dt 1/40, tilt rate
  limited to 20 deg/s) with finite differences.

Usage: python benchmarks/ilqr.py [--runs N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.control.ilqr import (  # noqa: E402
    finite_difference_cost_derivatives,
    finite_difference_derivatives,
    ilqr,
)
from pirem.systems.pendulum import Pendulum  # noqa: E402


# --------------------------------------------------------------------------- pendulum
PEND = Pendulum(friction=0.1, dt=0.1)
P_TARGET = np.array([0.0, np.pi])
P_Q = np.diag([0.01, 0.1])       # running state weight (0.1 * diag(0.1, 1))
P_R = 0.01                       # running control weight
P_QF = np.diag([10.0, 100.0])    # final weight on reaching [0, pi]
P_T = 40
P_LIM = 5.0


def pend_rc(x, u, t):
    e = x - P_TARGET
    return 0.5 * np.einsum("bi,ij,bj->b", e, P_Q, e) + 0.5 * P_R * u[:, 0] ** 2


def pend_fc(x):
    e = x - P_TARGET
    return 0.5 * np.einsum("bi,ij,bj->b", e, P_QF, e)


def pend_rc_d(x, u, t):
    T = x.shape[0]
    return ((x - P_TARGET) @ P_Q, P_R * u, np.broadcast_to(P_Q, (T, 2, 2)).copy(),
            np.full((T, 1, 1), P_R), np.zeros((T, 1, 2)))


def pend_fc_d(x):
    return P_QF @ (x - P_TARGET), P_QF.copy()


def pend_jacobians(x, u, p=PEND):
    """Batched analytic Jacobians of the RK4 zero-order-hold step (variational eqs.)."""
    T = x.shape[0]
    I = p.mass * p.length**2 / 3.0
    c = p.mass * p.gravity * p.length / (2.0 * I)
    h = p.dt / p.substeps
    fu = np.zeros((T, 2, 3))
    fu[:, 0, 2] = 1.0 / I

    def fz(z):
        F = np.zeros((T, 2, 3))
        F[:, 0, 0] = -p.friction / I
        F[:, 0, 1] = -c * np.cos(z[:, 1])
        F[:, 1, 0] = 1.0
        return F

    def d(z, Jz):
        # d f / d[x0, u] = F_z(z) J_z + F_u e_u
        return np.einsum("bij,bjk->bik", fz(z)[:, :, :2], Jz) + fu

    def f(z, u):  # state derivative [theta'', theta'] (eq. 3.1)
        return np.stack([p.acceleration(z[:, 0], z[:, 1], u[:, 0]), z[:, 0]], axis=-1)

    z = np.array(x, dtype=float)
    J = np.zeros((T, 2, 3))
    J[:, 0, 0] = J[:, 1, 1] = 1.0
    for _ in range(p.substeps):
        k1 = f(z, u); d1 = d(z, J)
        z2 = z + 0.5 * h * k1; k2 = f(z2, u); d2 = d(z2, J + 0.5 * h * d1)
        z3 = z + 0.5 * h * k2; k3 = f(z3, u); d3 = d(z3, J + 0.5 * h * d2)
        z4 = z + h * k3; k4 = f(z4, u); d4 = d(z4, J + h * d3)
        z = z + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        J = J + (h / 6.0) * (d1 + 2 * d2 + 2 * d3 + d4)
    return J[:, :, :2].copy(), J[:, :, 2:].copy()


def pendulum_problem(analytic: bool):
    kw = dict(u_min=-P_LIM, u_max=P_LIM)
    if analytic:
        kw.update(dynamics_derivatives=pend_jacobians, running_cost_derivatives=pend_rc_d,
                  final_cost_derivatives=pend_fc_d)
    return (PEND.step, pend_rc, pend_fc, np.zeros(2), np.zeros((P_T, 1)), kw,
            lambda res: abs(res.x[-1, 1] - np.pi))


# --------------------------------------------------------------------------- ball on plate
G = 9.81
BP_DT = 1.0 / 40.0
BP_T = 100
BP_LIM = np.deg2rad(20.0) * BP_DT          # tilt change per step (20 deg/s)
BP_X0 = np.array([0.3, 0.3, 0.0, 0.0, 0.0, 0.0])
BP_W = np.array([1.0, 1.0, 0.1, 0.1, 0.1, 0.1])          # running state weights
BP_WF = np.array([1000.0, 1000.0, 100.0, 100.0, 10.0, 10.0])  # final weights
BP_R = 1.0


def ball_plate_step(x, u):
    """Toy 2D ball on a tilting plate: rolling without slipping x'' = 5/7 g sin(theta),
    semi-implicit Euler, control = change of the two tilt angles per step."""
    th = x[:, 4:6] + u
    v = x[:, 2:4] + BP_DT * (5.0 / 7.0) * G * np.sin(th)
    p = x[:, 0:2] + BP_DT * v
    return np.concatenate([p, v, th], axis=1)


def bp_rc(x, u, t):
    return 0.5 * (x**2 @ BP_W) + 0.5 * BP_R * np.sum(u**2, axis=1)


def bp_fc(x):
    return 0.5 * (x**2 @ BP_WF)


def ball_plate_problem():
    return (ball_plate_step, bp_rc, bp_fc, BP_X0, np.zeros((BP_T, 2)),
            dict(u_min=-BP_LIM, u_max=BP_LIM), lambda res: float(np.linalg.norm(res.x[-1, :2])))


# --------------------------------------------------------------------------- driver
def bench(problem, runs: int):
    dyn, rc, fc, x0, u0, kw, err = problem
    per_iter, iters, total = [], [], []
    res = None
    for _ in range(runs):
        t0 = time.perf_counter()
        res = ilqr(dyn, rc, fc, x0, u0, **kw)
        dt = time.perf_counter() - t0
        total.append(dt)
        per_iter.append(dt / res.iterations)
        iters.append(res.iterations)
    return dict(per_iter=statistics.median(per_iter), iters=statistics.median(iters),
                total=statistics.median(total), converged=res.converged, cost=res.cost,
                err=err(res), message=res.message)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args(argv)
    runs = max(args.runs, 1)
    rows = [
        ("pendulum T=40 n=2 m=1", "finite differences", bench(pendulum_problem(False), runs),
         "|theta_T - pi| [rad]"),
        ("pendulum T=40 n=2 m=1", "analytic", bench(pendulum_problem(True), runs),
         "|theta_T - pi| [rad]"),
        ("ball-plate T=100 n=6 m=2", "finite differences", bench(ball_plate_problem(), runs),
         "|p_T| [m]"),
    ]
    print(f"iLQR benchmark (median of {runs} runs)")
    hdr = f"{'problem':<26}{'derivatives':<20}{'ms/iter':>9}{'iters':>7}{'total s':>9}  {'conv':<5}{'cost':>10}  final error"
    print(hdr)
    print("-" * len(hdr))
    for name, kind, r, errname in rows:
        print(f"{name:<26}{kind:<20}{1e3 * r['per_iter']:>9.2f}{r['iters']:>7.0f}{r['total']:>9.2f}  "
              f"{str(r['converged']):<5}{r['cost']:>10.4g}  {errname} = {r['err']:.2e}")
    ratio = rows[0][2]["per_iter"] / rows[1][2]["per_iter"]
    print(f"pendulum time per iteration, finite differences / analytic = {ratio:.2f}")

    # the derivative evaluation alone (one iteration's worth, along a random trajectory)
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, (P_T, 2))
    u = rng.uniform(-P_LIM, P_LIM, (P_T, 1))
    t = np.arange(P_T)

    def timed(f, reps=20):
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts)

    fd = timed(lambda: (finite_difference_derivatives(PEND.step, x, u),
                        finite_difference_cost_derivatives(pend_rc, x, u, t)))
    an = timed(lambda: (pend_jacobians(x, u), pend_rc_d(x, u, t)))
    print(f"pendulum derivatives per iteration: finite differences {1e3 * fd:.2f} ms, "
          f"analytic {1e3 * an:.2f} ms, ratio {fd / an:.1f} "
          f"(the 40 sequential batched line-search steps dominate an iteration)")


if __name__ == "__main__":
    main()
