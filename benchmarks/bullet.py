"""Wall (and CPU) seconds per simulated second of the PyBullet ball-and-plate plant.

For each ball kind on the plate and on the KUKA mount: median of 3 episodes of 2.5 s
(100 control steps at 40 Hz, 1 kHz physics) under a slow tilt ramp; reset (world rebuild
+ 0.2 s settling) is timed separately.
Run: ``python benchmarks/bullet.py [--runs N] [--cases kuka:rice,plate:water]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig  # noqa: E402

CASES = [("plate", "rigid"), ("plate", "sponge"), ("plate", "water"), ("plate", "rice"),
         ("kuka", "rigid"), ("kuka", "sponge"), ("kuka", "water"), ("kuka", "rice")]


def one_run(mount: str, ball: str, seed: int, steps: int = 100) -> tuple[float, float, float, str]:
    cfg = BulletConfig(dims=2, ball=ball, mount=mount, lag_s=0.05 if mount == "plate" else 0.1,
                       start_mean=(0.6, 0.7, 0.0, 0.0, 0.0, 0.0))
    plant = BulletBallPlate(cfg)
    try:
        t0 = time.perf_counter()
        plant.reset(np.random.default_rng(seed))
        t_reset = time.perf_counter() - t0
        lim = cfg.rate_limit * cfg.dt
        w0, c0 = time.perf_counter(), time.process_time()
        status = "ok"
        for k in range(steps):
            u = -lim if k < steps // 2 else lim
            _, info = plant.step(np.array([u, u]))
            if info["status"] != "ok":
                status = info["status"]
                break
        sim = (k + 1) * cfg.dt
        return (time.perf_counter() - w0) / sim, (time.process_time() - c0) / sim, t_reset, status
    finally:
        plant.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--cases", default="", help="mount:ball,... (default: every case)")
    args = ap.parse_args()
    cases = [tuple(c.split(":")) for c in args.cases.split(",")] if args.cases else CASES
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        ap.error(f"unknown cases {unknown}; known: {', '.join(f'{m}:{b}' for m, b in CASES)}")
    print(f"{'mount':<6} {'ball':<7} {'wall s/sim s':>12} {'cpu s/sim s':>12} {'reset s':>8}  runs  status")
    for mount, ball in cases:
        rows = [one_run(mount, ball, seed) for seed in range(args.runs)]
        wall, cpu, reset = (float(np.median([r[i] for r in rows])) for i in range(3))
        status = ",".join(sorted({r[3] for r in rows}))
        print(f"{mount:<6} {ball:<7} {wall:12.3f} {cpu:12.3f} {reset:8.3f}  {args.runs:4d}  {status}")


if __name__ == "__main__":
    main()
