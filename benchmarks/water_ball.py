"""The water ball against its closed forms: rolling, breakaway, slosh after a stop, fence rebound, cost.

Prints (1 kHz physics, 40 Hz control, no sensor noise, the tilting plate):
  the fitted acceleration from rest on a fixed tilt of 2, 4, 6 deg against the rigid ball's
  5/7 g sin(theta) and the water ball's closed form (``balls.water_rolling_acceleration``);
  the breakaway tilt of a ball settled on a level plate that tilts at 3 deg/s (the tilt at which it
  has moved 1 cm), at the centre and at 0.6 m;
  the fence rebound at 0.6 m/s: the shell's speed 1 ms after its first contact over the speed 1 ms
  before it, and, from 0.5 m at 0.6 m/s, the fastest speed away within the next three control
  steps over the last one towards it; then the slosh (the period of the shell's velocity minima
  after the stop against ``balls.water_slosh_frequency``, and the ratio of successive minima);
  the roll on after the plate is levelled (from rest at -0.6 m: tilted to 5 deg and back to level
  at the 6 deg/s rate limit; the distance rolled in the 2.5 s after and the time to stop), for the
  water ball and the sponge;
  the CPU seconds per simulated second on the plate and the KUKA mount, and whether a second run
  of the same seed repeats the first bit for bit.
``--soft-core`` measures the design it replaces: the sponge's mass-spring shell (0.2 kg) carrying a
rigid 0.8 kg core by contact, on a level box under gravity tilted by 4 deg (the shell's centroid
over 1.5 s: its speed every 0.25 s, the fitted acceleration, CPU seconds per simulated second).
The sponge's cost, measured alongside, is printed for comparison.
Run: ``python benchmarks/water_ball.py [--soft-core]``.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pybullet as p

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.systems.bullet import balls  # noqa: E402
from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig  # noqa: E402

DT = 1.0 / 40.0


def run(ball: str, steps: int, control, **cfg) -> np.ndarray:
    """True states of ``steps`` controls ``control(k)`` from a noise-free start (seed 0)."""
    base = dict(dims=1, ball=ball, noise_std=0.0, lag_s=0.0)
    base.update(cfg)
    plant = BulletBallPlate(BulletConfig(**base))
    try:
        plant.reset(np.random.default_rng(0))
        xs = []
        for k in range(steps):
            _, info = plant.step(np.atleast_1d(control(k)))
            if info["status"] != "ok":
                raise RuntimeError(info["message"])
            xs.append(info["true_state"])
        return np.asarray(xs)
    finally:
        plant.close()


def rolling(ball: str, deg: float) -> float:
    """Fitted acceleration over 1 s from rest on a plate held at ``deg``."""
    xs = run(ball, 40, lambda k: 0.0, start_mean=(-0.5, 0.0, np.deg2rad(deg)))
    t = np.arange(1, len(xs) + 1) * DT
    return 2.0 * float(np.polyfit(t, xs[:, 0], 2)[0])


def breakaway(ball: str, x0: float, rate_deg_s: float = 3.0) -> float:
    """Tilt [deg] at which a ball settled at ``x0`` on a level plate tilting at ``rate_deg_s`` has moved 1 cm."""
    u = np.deg2rad(rate_deg_s) * DT
    xs = run(ball, 100, lambda k: u, start_mean=(x0, 0.0, 0.0), fence_height=0.2)
    moved = np.flatnonzero(np.abs(xs[:, 0] - xs[0, 0]) > 0.01)
    return float(np.rad2deg(xs[moved[0], 2])) if len(moved) else float("nan")


def fence_stop(ball: str) -> tuple[float, float, float]:
    """Rebound ratio, slosh period [s] and ratio of successive velocity minima after a fence stop."""
    xs = run(ball, 100, lambda k: 0.0, start_mean=(0.5, 0.6, 0.0), fence_height=0.1)
    v = xs[:, 1]
    hit = int(np.flatnonzero(v < 0.0)[0])
    rebound = float(-v[hit:hit + 3].min() / v[hit - 1])
    after = v[hit:]
    minima = [i for i in range(1, len(after) - 1) if after[i] < after[i - 1] and after[i] <= after[i + 1]
              and after[i] < -0.01]
    if len(minima) < 2:
        return rebound, float("nan"), float("nan")
    period = float(np.mean(np.diff(minima))) * DT
    ratio = float(np.mean(after[minima[1:]] / after[minima[:-1]]))
    return rebound, period, ratio


def roll_on_after_levelling(ball: str, deg: float = 5.0) -> tuple[float, float]:
    """Distance [m] rolled in the 2.5 s after the plate is back to level, and the time [s] to the
    first step below 1 mm/s (``nan``: still moving)."""
    lim = np.deg2rad(6.0) * DT
    n = int(round(np.deg2rad(deg) / lim))
    xs = run(ball, 2 * n + 100, lambda k: lim if k < n else (-lim if k < 2 * n else 0.0), start_mean=(-0.6, 0.0, 0.0))
    after = xs[2 * n - 1:]
    still = np.flatnonzero(np.abs(after[1:, 1]) < 1e-3)
    return float(np.sum(np.abs(np.diff(after[:, 0])))), float((still[0] + 1) * DT) if len(still) else float("nan")


def rebound_at_contact(ball: str) -> float:
    """The shell's speed 1 ms after its first fence contact over the speed 1 ms before it (level
    plate, 0.6 m/s towards the fence from 0.6 m; physics steps read one by one)."""
    plant = BulletBallPlate(BulletConfig(dims=1, ball=ball, noise_std=0.0, lag_s=0.0, start_mean=(0.6, 0.6, 0.0),
                                         fence_height=0.1))
    try:
        plant.reset(np.random.default_rng(0))
        before = plant._observe()["world"]
        speeds = []
        for _ in range(1500):
            plant._physics_step(plant.actuator.tilt)
            now = plant._observe()["world"]
            speeds.append((now[0] - before[0]) / plant.h)
            before = now
    finally:
        plant.close()
    speeds = np.asarray(speeds)
    hit = int(np.flatnonzero(speeds < 0.0)[0])
    return float(-speeds[hit + 1] / speeds[hit - 1])


def cost(ball: str, mount: str) -> float:
    """CPU seconds per simulated second over 2.5 s of a slow 2D tilt ramp."""
    cfg = BulletConfig(dims=2, ball=ball, mount=mount, lag_s=0.1, start_mean=(0.3, 0.3, 0.0, 0.0, 0.0, 0.0))
    plant = BulletBallPlate(cfg)
    try:
        plant.reset(np.random.default_rng(0))
        lim = cfg.rate_limit * cfg.dt
        c0 = time.process_time()
        for k in range(100):
            plant.step(np.array([-lim, lim]) if k < 50 else np.array([lim, -lim]))
        return (time.process_time() - c0) / (100 * cfg.dt)
    finally:
        plant.close()


def repeats(ball: str) -> bool:
    """Two runs of one seed under one control sequence give identical true states."""
    u = np.deg2rad(6.0) * DT
    a, b = (run(ball, 60, lambda k: u if k < 20 else -u, start_mean=(0.0, 0.0, 0.0)) for _ in range(2))
    return bool(np.array_equal(a, b))


def soft_core(deg: float = 4.0, core_radius: float = 0.085, core_mass: float = 0.8,
              seconds: float = 1.5) -> tuple[np.ndarray, float, float]:
    """The sponge's shell around a rigid core on a level box, gravity tilted by ``deg``: the shell
    centroid's speed every 0.25 s, its fitted acceleration and the CPU seconds per simulated second."""
    client = p.connect(p.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            p.resetSimulation(p.RESET_USE_DEFORMABLE_WORLD, physicsClientId=client)
            th = np.deg2rad(deg)
            p.setGravity(9.81 * np.sin(th), 0.0, -9.81 * np.cos(th), physicsClientId=client)
            p.setPhysicsEngineParameter(fixedTimeStep=1e-3, numSubSteps=0, deterministicOverlappingPairs=1,
                                        physicsClientId=client)
            box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[2.0, 2.0, 0.05], physicsClientId=client)
            ground = p.createMultiBody(0.0, box, basePosition=[0.0, 0.0, -0.05], physicsClientId=client)
            p.changeDynamics(ground, -1, lateralFriction=1.0, physicsClientId=client)
            r = 0.10
            ball = balls.Ball(client, balls.create_soft_ball(client, "sponge", r, np.array([0.0, 0.0, r + 0.002]),
                                                             Path(tmp)), True)
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=core_radius, physicsClientId=client)
            core = p.createMultiBody(core_mass, shape, basePosition=[0.0, 0.0, r + 0.002], physicsClientId=client)
            p.changeDynamics(core, -1, lateralFriction=0.1, linearDamping=0.0, angularDamping=0.0,
                             physicsClientId=client)
            for _ in range(200):
                p.stepSimulation(physicsClientId=client)
            xs = []
            c0 = time.process_time()
            for _ in range(int(round(seconds / DT))):
                for _ in range(25):
                    p.stepSimulation(physicsClientId=client)
                xs.append(ball.centre()[0][0])
            cpu = (time.process_time() - c0) / seconds
    finally:
        p.disconnect(physicsClientId=client)
    xs = np.asarray(xs)
    t = np.arange(1, len(xs) + 1) * DT
    return np.diff(xs[::10]) / (10 * DT), 2.0 * float(np.polyfit(t, xs, 2)[0]), cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--soft-core", action="store_true", help="also measure the mass-spring shell around a rigid core")
    args = ap.parse_args()
    ball, params, r = "water", balls.WATER_BALL, 0.10
    print(f"{'tilt':>5} {'fitted':>8} {'5/7 g sin':>9} {'ratio':>6} {'closed':>8} {'ratio':>6}")
    for deg in (2.0, 4.0, 6.0):
        th = np.deg2rad(deg)
        a, rigid, closed = rolling(ball, deg), 5.0 / 7.0 * 9.81 * np.sin(th), balls.water_rolling_acceleration(params, r, th)
        print(f"{deg:5.1f} {a:8.4f} {rigid:9.4f} {a / rigid:6.3f} {closed:8.4f} {a / closed:6.3f}")
    print("breakaway at 3 deg/s [deg]: centre {:.2f}, 0.6 m {:.2f}".format(breakaway(ball, 0.0), breakaway(ball, 0.6)))
    print(f"fence rebound 1 ms after contact from 0.6 m/s: {rebound_at_contact(ball):.2f}")
    rebound, period, ratio = fence_stop(ball)
    w, zeta = balls.water_slosh_frequency(params)
    print(f"fence stop from 0.6 m/s: rebound at the next control step {rebound:.2f}, slosh period {period:.3f} s "
          f"(closed form {2 * np.pi / w:.3f} s, damping ratio {zeta:.3f}), successive minima ratio {ratio:.2f}")
    for kind in (ball, "sponge"):
        dist, stop = roll_on_after_levelling(kind)
        rest = "still moving at 2.5 s" if np.isnan(stop) else f"at rest after {stop:.2f} s"
        print(f"levelled from 5 deg, {kind}: rolls on {dist:.3f} m in 2.5 s, {rest}")
    print("cpu s per simulated s: plate {:.3f}, kuka {:.3f} (the sponge: plate {:.3f})".format(
        cost(ball, "plate"), cost(ball, "kuka"), cost("sponge", "plate")))
    print(f"same seed, same episode bit for bit: {repeats(ball)}")
    if args.soft_core:
        speeds, a, cpu = soft_core()
        print(f"soft shell around a rigid core at 4 deg: speed every 0.25 s {np.round(speeds, 3).tolist()} m/s, "
              f"fitted acceleration {a:.3f} m/s^2 (5/7 g sin: {5 / 7 * 9.81 * np.sin(np.deg2rad(4.0)):.3f}), "
              f"{cpu:.2f} cpu s per simulated s")


if __name__ == "__main__":
    main()
