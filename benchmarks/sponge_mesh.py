"""What the sponge's mesh facets do: breakaway tilt, the kick after a braking stop, the rocking at rest.

The sponge is a mass-spring shell on a geodesic mesh (``pirem/systems/bullet/balls.py``); its
facets are ~21 degrees apart at 92 vertices.  Per geodesic frequency ``f`` (``10 f^2 + 2``
vertices, ``BulletConfig.soft_mesh_frequency``), on the 1D plate from 0.6 m:

- breakaway: the plate tilts from level at 3 deg/s; the tilt when the ball has moved 1 cm;
- kick: the plate tilts to -4 deg until the ball rolls at 20 cm/s towards the centre, then to
  +2 deg to brake it; once it has stopped and turned, its acceleration over the next 6 steps
  (0.15 s), against the rigid ball's 5/7 g sin(theta) at the mean tilt of those steps.  A rolling
  sponge accelerates at 45-70 % of the rigid ball; a ratio above 1 is the shell springing back;
- settling (``--settle``, on the plate and on the KUKA-held plate of ``experiments/robot/``): the
  plate tilts to -4.5 deg until the ball rolls at 9 or 12 cm/s, then back to level and stays
  level; from the ball's first reversal on the level plate (it has stopped), the largest true
  speed in each of the next 3 seconds, and the time after which it stays under the hold rule's
  5 cm/s (``inf``: not within the 3 s).  A foam ball stops; a ball that rocks on its facets
  swings back and forth.

``--runs DIR``: the same kick over stored evaluation episodes (iterations after the model plan)
of the run folders in ``DIR``: the last reversal within 10 cm of the centre, its outward
acceleration over 6 steps against the rigid ball's at the mean true tilt.

Run: ``python benchmarks/sponge_mesh.py [--frequencies 3,4] [--settle] [--runs DIR]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.store import RunReader  # noqa: E402
from pirem.store.reader import META_FILE  # noqa: E402
from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig  # noqa: E402

G_RIGID = 5.0 / 7.0 * 9.81
KICK_STEPS = 6


#: the KUKA-held plate of experiments/robot/_base.yaml (1 m square, 10 cm fence, 0.1 s lag, 0.1 s delay)
KUKA = dict(mount="kuka", half_extent=0.5, fence_height=0.10, lag_s=0.1, delay_steps=4, start_mean=(0.3, 0.0, 0.0))


def _plant(frequency: int, **mount) -> tuple[BulletBallPlate, BulletConfig]:
    cfg = BulletConfig(**{**dict(dims=1, ball="sponge", start_mean=(0.6, 0.0, 0.0), soft_mesh_frequency=frequency),
                          **mount})
    plant = BulletBallPlate(cfg)
    plant.reset(np.random.default_rng(0))
    return plant, cfg


def breakaway_deg(frequency: int, rate_deg_s: float = 3.0, moved: float = 0.01) -> float:
    """Tilt [deg] at which the settled sponge has moved ``moved`` m on a plate tilting from level."""
    plant, cfg = _plant(frequency)
    try:
        du = np.array([-np.deg2rad(rate_deg_s) * cfg.dt])
        x0 = None
        for _ in range(400):
            _, info = plant.step(du)
            if info["status"] != "ok":
                raise RuntimeError(f"frequency {frequency}: {info['status']}")
            x = info["true_state"][0]
            x0 = x if x0 is None else x0
            if abs(x - x0) > moved:
                return float(np.degrees(abs(info["tilt"][0])))
        return float("nan")
    finally:
        plant.close()


def kick(frequency: int, drive_deg: float = 4.0, brake_deg: float = 2.0) -> tuple[float, float]:
    """``(a, a_rigid)``: the sponge's acceleration after a braking stop and the rigid ball's at that tilt."""
    plant, cfg = _plant(frequency)
    try:
        lim = cfg.rate_limit * cfg.dt
        target, tilt, braking = -np.deg2rad(drive_deg), 0.0, False
        v, th = [], []
        for _ in range(400):
            if not braking and v and v[-1] < -0.20:
                braking, target = True, np.deg2rad(brake_deg)
            _, info = plant.step(np.array([np.clip(target - tilt, -lim, lim)]))
            if info["status"] != "ok":
                raise RuntimeError(f"frequency {frequency}: {info['status']}")
            tilt = info["tilt"][0]
            v.append(info["true_state"][1])
            th.append(tilt)
            k = len(v) - 1 - KICK_STEPS               # the first step moving outward
            if braking and k > 0 and v[k] > 0 >= v[k - 1]:
                a = (v[-1] - v[k]) / (KICK_STEPS * cfg.dt)
                return float(a), float(G_RIGID * np.sin(np.mean(th[k:])))
        return float("nan"), float("nan")
    finally:
        plant.close()


def settling(frequency: int, roll_in: float, mount: dict, rock_s: float = 3.0) -> tuple[list[float], float]:
    """``(max |v| per second after the first reversal on the level plate [m/s], time from that
    reversal until |v| < 5 cm/s for good [s])`` after the ball was rolled in at ``roll_in`` m/s
    (the module docstring); the time is ``inf`` if the ball is still faster at the end."""
    plant, cfg = _plant(frequency, **mount)
    try:
        lim = cfg.rate_limit * cfg.dt
        target, command, v, reversal = -np.deg2rad(4.5), 0.0, [], None
        per_s = int(round(1.0 / cfg.dt))
        while reversal is None or len(v) - reversal < rock_s * per_s:
            if len(v) > 2000:
                raise RuntimeError(f"frequency {frequency}: no reversal on the level plate")
            if v and abs(v[-1]) >= roll_in:
                target = 0.0
            du = float(np.clip(target - command, -lim, lim))
            command += du
            _, info = plant.step(np.array([du]))
            if info["status"] != "ok":
                raise RuntimeError(f"frequency {frequency}: {info['status']}")
            v.append(info["true_state"][1])
            level = target == 0.0 and command == 0.0 and abs(info["tilt"][0]) < np.deg2rad(0.05)
            if reversal is None and level and len(v) > 1 and v[-1] * v[-2] < 0.0:
                reversal = len(v) - 1
        speed = np.abs(np.asarray(v[reversal:]))
        windows = [float(speed[i * per_s:(i + 1) * per_s].max()) for i in range(int(rock_s))]
        fast = np.flatnonzero(speed >= 0.05)
        rest = 0.0 if fast.size == 0 else np.inf if fast[-1] == speed.size - 1 else (fast[-1] + 1) * cfg.dt
        return windows, float(rest)
    finally:
        plant.close()


def stored_kicks(runs: Path) -> np.ndarray:
    """``(a, a_rigid)`` per stored evaluation episode (after iteration 0) that turns near the centre."""
    rows = []
    for run in sorted(p for p in runs.iterdir() if (p / META_FILE).exists()):
        reader = RunReader(run)
        dt = reader.metadata()["spec"]["dt"]
        for ro in reader.rollouts(kind="eval"):
            if ro.get("iteration", 0) == 0:
                continue
            ts = np.asarray(ro["extras"]["true_state"])
            x, v, th = ts[:, 0], ts[:, 1], ts[:, 2]
            for t in range(len(v) - 1 - KICK_STEPS, 0, -1):
                outward, before = np.sign(v[t]) == np.sign(x[t]), np.sign(v[t - 1]) == np.sign(x[t - 1])
                if outward and not before and abs(x[t]) < 0.10:
                    s = np.sign(x[t])
                    rows.append((s * (v[t + KICK_STEPS] - v[t]) / (KICK_STEPS * dt),
                                 s * G_RIGID * np.sin(th[t:t + KICK_STEPS + 1]).mean()))
                    break
    return np.asarray(rows).reshape(-1, 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frequencies", default="3,4", help="geodesic frequencies of the sponge's mesh")
    ap.add_argument("--settle", action="store_true", help="also the rocking on the level plate (plate and KUKA)")
    ap.add_argument("--runs", type=Path, help="a folder of stored sponge runs: the kick in their episodes")
    args = ap.parse_args()
    print(f"{'vertices':>8} {'breakaway deg':>13} {'kick m/s^2':>10} {'rigid m/s^2':>11} {'ratio':>5} {'cpu s':>5}")
    for f in (int(x) for x in args.frequencies.split(",")):
        t0 = time.process_time()
        b = breakaway_deg(f)
        a, ar = kick(f)
        print(f"{10 * f * f + 2:>8} {b:>13.2f} {a:>10.3f} {ar:>11.3f} {a / ar:>5.2f} {time.process_time() - t0:>5.0f}")
    if args.settle:
        print(f"{'vertices':>8} {'mount':>5} {'roll-in cm/s':>12} {'max |v| per second after stopping, cm/s':>40} {'at rest after s':>15}")
        for f in (int(x) for x in args.frequencies.split(",")):
            for name, mount in (("plate", {}), ("kuka", KUKA)):
                for roll_in in (0.09, 0.12):
                    windows, rest = settling(f, roll_in, mount)
                    print(f"{10 * f * f + 2:>8} {name:>5} {100 * roll_in:>12.0f} "
                          f"{' / '.join(f'{100 * w:.1f}' for w in windows):>40} {rest:>15.2f}", flush=True)
    if args.runs:
        k = stored_kicks(args.runs)
        q = np.percentile(k[:, 0], [10, 50, 90])
        print(f"{args.runs}: {len(k)} episodes turn within 10 cm of the centre; their outward acceleration "
              f"10/50/90 % {q[0]:.3f} / {q[1]:.3f} / {q[2]:.3f} m/s^2, the rigid ball's at their tilt "
              f"median {np.median(k[:, 1]):.3f}, ratio median {np.nanmedian(k[:, 0] / np.where(np.abs(k[:, 1]) > 1e-3, k[:, 1], np.nan)):.2f}")


if __name__ == "__main__":
    main()
