"""The ball-and-plate velocity estimates against the true velocity (the rigid-ball plant).

Each seed runs one episode on the 2D plate with the plant's random tilt commands of PILCO's
first rollout (a level drawn per axis and held 0.5 s, at most the 6 deg/s rate limit), once
per estimate (``difference``, ``kalman``, ``kalman_ca``).  The physics and the measurement
noise are the same in every pass (same seed); only the velocity differs.  Prints, over the
steps before the first fence contact: the RMS error of the velocity, its mean error along the
ball's acceleration (negative: the estimate lags behind), and the std of the step-to-step
change of the error, the noise a transition GP sees in its velocity-change targets.

Run: ``python benchmarks/velocity_filters.py [--seeds 0-9] [--jerk 1.0] [--accel 0.5]``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cli.main import parse_seeds  # noqa: E402
from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig  # noqa: E402

STEPS = 160
HOLD = 20  # control steps per random level (0.5 s at 40 Hz)


def episode(estimate: str, seed: int, accel: float, jerk: float) -> tuple[np.ndarray, np.ndarray]:
    """Estimated and true velocities (n, 2) of one episode up to the first fence contact."""
    cfg = BulletConfig(dims=2, ball="rigid", lag_s=0.0, velocity_estimate=estimate, kalman_accel_std=accel,
                       kalman_jerk_std=jerk, start_mean=(0.3, 0.3, 0.0, 0.0, 0.0, 0.0))
    plant = BulletBallPlate(cfg)
    draws = np.random.default_rng([seed, 1])
    lim = cfg.rate_limit * cfg.dt
    est, true = [], []
    try:
        plant.reset(np.random.default_rng(seed))
        for k in range(STEPS):
            if k % HOLD == 0:
                u = draws.uniform(-lim, lim, 2)
            x, info = plant.step(u)
            if info["status"] != "ok" or info["fence_contact"]:
                break
            est.append(x[2:4])
            true.append(info["true_state"][2:4])
    finally:
        plant.close()
    return np.asarray(est), np.asarray(true)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9", help="a range a-b or a comma list")
    ap.add_argument("--accel", type=float, default=0.5, help="kalman: white-noise acceleration std [m/s^2]")
    ap.add_argument("--jerk", type=float, default=1.0, help="kalman_ca: white-noise jerk std [m/s^3]")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    print(f"{'estimate':<11} {'RMS error m/s':>14} {'mean error along the acceleration m/s':>38} "
          f"{'std of the step change of the error m/s':>40} {'steps':>6}")
    for estimate in ("difference", "kalman", "kalman_ca"):
        errs, along, steps = [], [], []
        for seed in seeds:
            v, vt = episode(estimate, seed, args.accel, args.jerk)
            if len(v) < 10:
                continue
            e = v - vt
            acc = np.gradient(vt, axis=0)
            # from step 5 on (the start transient); the error projected on the sign of the true
            # acceleration per axis, averaged over the two axes
            errs.append(e[5:])
            along.append(np.sum(e[5:] * np.sign(acc[5:]), axis=1) / 2.0)
            steps.append(np.diff(e[5:], axis=0))
        e, a, d = np.concatenate(errs), np.concatenate(along), np.concatenate(steps)
        print(f"{estimate:<11} {np.sqrt(np.mean(e ** 2)):14.4f} {np.mean(a):38.4f} {np.std(d):40.4f} {len(e):6d}")


if __name__ == "__main__":
    main()
