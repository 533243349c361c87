"""How far the rice balloon must be tilted before it rolls: its breakaway tilt over many hulls.

The rice balloon (``pirem/systems/bullet/balls.py``) is the convex hull of 300 points drawn on the
sphere at every reset, so every episode has a ball of its own.  Per hull (reset seed), on the
plant of ``experiments/robot/rice-pirem-ilqr-closed.yaml`` (the KUKA-held plate, a start drawn from
N(0.30 m, 1 cm)): the ball settles as at an episode's start,
then the plate tilts from level towards the centre at 3 deg/s (half the robot's rate limit) until
the ball's true centre has moved 1 cm; the tilt then is its breakaway tilt.  Also the ball's true
speed when it has settled (a hull that still rocks at the start).

What the hold rule asks of a controller follows from it: at 6 deg/s a tilt of ``b`` deg takes
``b / 6`` s to reach and, once the ball rolls, about as long again to take back, so a hull that
sticks to 8-12 deg spends 3-4 s of the 4 s episode on tilting alone.

Run: ``python benchmarks/rice_breakaway.py [--hulls 40]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.spec import load_spec  # noqa: E402
from pirem.systems.bullet.plant import BulletBallPlate, plant_from_spec  # noqa: E402

SPEC = Path(__file__).resolve().parents[1] / "experiments" / "robot" / "rice-pirem-ilqr-closed.yaml"


def _step(plant: BulletBallPlate, du: np.ndarray, seed: int) -> dict:
    _, info = plant.step(du)
    if info["status"] != "ok":
        raise RuntimeError(f"hull {seed}: {info['status']}: {info.get('message', '')}")
    return info


def breakaway(seed: int, rate_deg_s: float = 3.0, moved: float = 0.01, max_deg: float = 25.0,
              rest: float = 0.005, rest_steps: int = 8, max_settle_s: float = 4.0) -> tuple[float, float, float]:
    """``(breakaway tilt [deg], speed after the plant's reset [m/s], time to come to rest [s])`` of
    the hull drawn by reset seed ``seed``: the level plate is held until the ball's true speed has
    stayed under ``rest`` for ``rest_steps`` control steps (``nan`` tilt: not moved by
    ``max_deg``; ``nan`` tilt and time: not at rest within ``max_settle_s``)."""
    plant = plant_from_spec(load_spec(SPEC))
    cfg = plant.cfg
    try:
        plant.reset(np.random.default_rng(seed))
        level, calm, speed0 = np.zeros(1), 0, None
        for k in range(int(max_settle_s / cfg.dt)):
            x0, v = _step(plant, level, seed)["true_state"][:2]
            speed0 = abs(v) if speed0 is None else speed0
            calm = calm + 1 if abs(v) < rest else 0
            if calm == rest_steps:
                break
        else:
            return float("nan"), float(speed0), float("nan")
        settle_s = (k + 1) * cfg.dt
        du = np.array([-np.deg2rad(rate_deg_s) * cfg.dt])
        for _ in range(int(max_deg / (rate_deg_s * cfg.dt)) + cfg.delay_steps):
            info = _step(plant, du, seed)
            if abs(info["true_state"][0] - x0) > moved:
                return float(np.degrees(abs(info["tilt"][0]))), float(speed0), settle_s
        return float("nan"), float(speed0), settle_s
    finally:
        plant.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hulls", type=int, default=40, help="number of hulls (reset seeds 0..N-1)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    tilts, speeds, settle = np.array([breakaway(s) for s in range(args.hulls)]).T
    rested = np.isfinite(settle)
    stuck = rested & ~np.isfinite(tilts)
    print(f"rice balloon, {args.hulls} hulls on the plant of {SPEC.name}, tilting at 3 deg/s "
          f"({time.perf_counter() - t0:.0f} s)")
    print(f"after the plant's reset: median speed {100 * np.median(speeds):.1f} cm/s, over 5 cm/s on "
          f"{np.mean(speeds > 0.05):.0%} of the hulls; at rest after a median {np.median(settle[rested]):.2f} s "
          f"(not within 4 s: {int((~rested).sum())})")
    q = np.percentile(tilts[rested & ~stuck], [10, 25, 50, 75, 90])
    print("breakaway tilt [deg]: 10/25/50/75/90 % " + " / ".join(f"{v:.1f}" for v in q)
          + f"; not moved by 25 deg: {int(stuck.sum())}")
    for b in (3.0, 4.0, 6.0, 8.0, 12.0):
        print(f"  sticks past {b:4.1f} deg: {np.mean(stuck[rested] | (tilts[rested] > b)):.0%} of the hulls at rest")
    print("per hull (breakaway deg / rest s): " + ", ".join(f"{t:.1f}/{s:.2f}" for t, s in zip(tilts, settle)))


if __name__ == "__main__":
    main()
