"""Sideways (y) drift of each ball kind on a plate tilted about theta_x alone.

The 1D-study setup: ``dims=1`` plant, start (0.6, 0, 0), the commanded tilt ramps at the
rate limit to ``--deg`` and is held; y must stay at its start value (symmetric setup).
Prints max |y - y0| and the final y - y0 over ``--steps`` control steps for each ball kind
and seed, y read from ``info["ball_position"]`` (world axes; equal to plate y at theta_y = 0),
and the largest measured |theta_y| of the plate (commanded 0; a ball that swings the plate
within a physics step shows here: 3e-8 rad for the soft balls before their plate was made
effectively immovable, ``mount.PLATE_MASS_SCALE``; the drift then was sponge 0.048 m,
water 0.020 m, now ~0.002 m).  The ball reaching the fence ends the symmetric part: with
``--sign 1`` it sits against the fence from ~2 s on and the sponge wanders ~3 cm along it.
Run: ``python benchmarks/ball_drift.py [--kinds rigid,sponge] [--seeds 0,1,2] [--deg 3.5] [--sign -1]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig  # noqa: E402


def y_drift(kind: str, seed: int, deg: float, sign: float,
            steps: int) -> tuple[np.ndarray, np.ndarray, float, str]:
    """Ball (x, y) per control step under the ramp-and-hold tilt, max |theta_y|; the final status."""
    cfg = BulletConfig(dims=1, ball=kind, start_mean=(0.6, 0.0, 0.0))
    plant = BulletBallPlate(cfg)
    try:
        plant.reset(np.random.default_rng(seed))
        lim = cfg.rate_limit * cfg.dt
        n_ramp = int(np.ceil(np.deg2rad(deg) / lim))
        xy, tilt_y, status = [], 0.0, "ok"
        for k in range(steps):
            _, info = plant.step(np.array([sign * lim if k < n_ramp else 0.0]))
            if info["status"] != "ok":
                status = info["status"]
                break
            xy.append(info["ball_position"][:2])
            tilt_y = max(tilt_y, abs(float(info["tilt"][1])))
        xy = np.asarray(xy)
        return xy[:, 0], xy[:, 1], tilt_y, status
    finally:
        plant.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", default="rigid,sponge,water,rice")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--deg", type=float, default=3.5)
    ap.add_argument("--sign", type=float, default=-1.0, help="ramp direction of theta_x")
    ap.add_argument("--steps", type=int, default=160)
    args = ap.parse_args()
    print(f"{'ball':<7} {'seed':>4} {'max|y-y0| m':>12} {'y_end-y0 m':>11} {'x0 -> x_end m':>15} "
          f"{'max|θy| rad':>11} {'cpu s':>6}  status")
    for kind in args.kinds.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            t0 = time.process_time()
            x, y, tilt_y, status = y_drift(kind, seed, args.deg, args.sign, args.steps)
            print(f"{kind:<7} {seed:4d} {np.max(np.abs(y - y[0])):12.4f} {y[-1] - y[0]:+11.4f} "
                  f"{x[0]:+7.2f}->{x[-1]:+6.2f} {tilt_y:11.1e} {time.process_time() - t0:6.1f}  {status}")


if __name__ == "__main__":
    main()
