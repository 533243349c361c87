"""Which starts, tilt-rate limits and horizons let the ball reach the centre at rest?

Two checks, printed as tables:

1. Jerk-limited bound (no optimiser).  With ``a ~ 5/7 g theta`` and ``|dtheta/dt| <= w``
   the ball is a triple integrator with ``|x'''| <= J = 5/7 g w``.  The largest distance
   covered from rest to rest with the plate level at both ends is ``J T^3 / 32``
   (bang-bang jerk +J, -J, -J, +J, T/4 each); with the plate allowed to end tilted
   (only v = 0) it is found by a linear programme over the per-step jerk.
2. iLQR (``pirem.control.ilqr``, if present) on the approximate model (``rolling`` and
   ``tanh_friction``), start at rest at distance d, quadratic cost towards the centre
   at rest with the plate level; reports the final position, velocity and tilt.

Run: ``python benchmarks/feasibility.py``.
"""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.systems.ball_plate import GRAVITY, ROLLING_FACTOR, BallPlateModel  # noqa: E402

DT = 1.0 / 40.0


def level_bound(rate_deg: float, T: float, factor: float = ROLLING_FACTOR) -> float:
    """``J T^3 / 32``: rest-to-rest distance with the plate level at both ends."""
    return factor * GRAVITY * np.deg2rad(rate_deg) * T**3 / 32.0


def lp_bound(rate_deg: float, steps: int, level_end: bool, factor: float = ROLLING_FACTOR) -> float:
    """Max distance by LP over per-step tilt rates (linearised model, exact per-step ramp)."""
    w = np.deg2rad(rate_deg)
    k = factor * GRAVITY
    T = steps * DT
    # theta(t) piecewise linear; x(T) = k * sum_i r_i * c_i with c_i = int over ramp contributions
    t_i = np.arange(steps) * DT
    # contribution of rate r_i on [t_i, t_i+DT] to theta(s): r_i * clip(s - t_i, 0, DT)
    # v(T) = k int theta ds ; x(T) = k int (T - s) theta(s) ds
    rem = T - t_i - DT  # time after the ramp ends
    v_coef = k * (DT**2 / 2 + DT * rem)
    x_coef = k * (DT**3 / 6 + DT**2 / 2 * rem + DT * rem**2 / 2)
    A_eq = [v_coef]
    b_eq = [0.0]
    if level_end:
        A_eq.append(np.full(steps, DT))
        b_eq.append(0.0)
    res = linprog(-x_coef, A_eq=np.asarray(A_eq), b_eq=b_eq, bounds=[(-w, w)] * steps, method="highs")
    return float(-res.fun) if res.success else float("nan")


def ilqr_check(model: BallPlateModel, d: float, steps: int):
    """iLQR from ``[d, 0, 0]`` to the centre at rest, plate level; returns final state."""
    from pirem.control.ilqr import ilqr

    q = np.array([0.0, 0.0, 0.0])
    qf = np.array([1e4, 1e3, 1e3])
    r = 1e-2

    def running(x, u, t):
        return (x**2) @ q + r * np.sum(u**2, axis=1)

    def final(x):
        return (x**2) @ qf

    lim = model.rate_limit * model.dt
    free = replace(model, clip=False)
    # bang-bang warm start (towards the centre, then braking): the tanh model has zero
    # gradient at rest below its threshold, so iLQR cannot leave u = 0 by itself
    q1, q3 = steps // 4, (3 * steps) // 4
    u0 = np.zeros((steps, 1))
    u0[:q1], u0[q1:q3], u0[q3:] = -lim, lim, -lim
    u0 *= np.sign(d)
    res = ilqr(free.step, running, final, np.array([d, 0.0, 0.0]), u0, u_min=-lim, u_max=lim,
               max_iter=200, tol=1e-10, grad_tol=1e-12, reg_init=1e-6, reg_min=1e-9)
    xs = model.rollout(np.array([d, 0.0, 0.0]), res.u)
    return xs[-1]


def main() -> None:
    print("Jerk-limited reach from rest (rigid ball, a = 5/7 g theta), metres")
    print(f"{'rate deg/s':>10} {'T s':>5} {'steps':>5} {'level: JT^3/32':>15} {'level: LP':>10} {'tilted end: LP':>15}"
          f" {'shell 3/5g level':>17}")
    for rate in (6.0, 8.0, 10.0, 12.0):
        for steps in (100, 120, 125, 140, 160):
            T = steps * DT
            print(f"{rate:10.1f} {T:5.2f} {steps:5d} {level_bound(rate, T):15.3f} {lp_bound(rate, steps, True):10.3f}"
                  f" {lp_bound(rate, steps, False):15.3f} {lp_bound(rate, steps, True, 0.6):17.3f}")
    try:
        import pirem.control.ilqr  # noqa: F401
    except ImportError:
        print("\npirem.control.ilqr not available: iLQR check skipped")
        return
    print("\niLQR on the approximate model: final |x| [cm], |v| [cm/s], |theta| [deg] (reached: < 2 cm, < 5 cm/s)")
    print(f"{'model':>14} {'d m':>5} {'rate':>5} {'steps':>5} {'|x_T|':>7} {'|v_T|':>7} {'|th_T|':>7} {'reached':>8}")
    for kind in ("rolling", "tanh_friction"):
        for d in (0.6, 0.7):
            for rate, steps in ((6.0, 100), (6.0, 125), (6.0, 140), (10.0, 100), (12.0, 100)):
                model = BallPlateModel(dims=1, dt=DT, kind=kind, rate_limit=float(np.deg2rad(rate)))
                xT = ilqr_check(model, d, steps)
                ok = abs(xT[0]) < 0.02 and abs(xT[1]) < 0.05
                print(f"{kind:>14} {d:5.2f} {rate:5.1f} {steps:5d} {100 * abs(xT[0]):7.2f} {100 * abs(xT[1]):7.2f}"
                      f" {np.rad2deg(abs(xT[2])):7.2f} {str(ok):>8}")


if __name__ == "__main__":
    main()
