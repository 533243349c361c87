"""How well the dynamics GP of the ball and plate predicts a held-out rollout (issue 8).

Collects ``--train`` random rollouts (PILCO's random policy: tilt changes held 0.5 s) and
one held-out rollout of another seed on the rigid-ball plant, in 1D and in 2D, fits the
PILCO transition GP (fence-contact transitions left out) and prints, per output, the
one-step RMSE of the predicted change of state on the held-out rollout against the change
of the TRUE state, and the fraction of true changes within the predicted mean +- 2 sigma
(sigma including the learned noise).  1D is fitted with every input and with the
physical inputs per output (the specs' ``gp.input_groups``: dx <- v, dv <- v, theta, u,
dtheta <- theta, u); 2D with every input (8), with one group per plate axis and with
the physical inputs per axis.  The 2D structured models should predict each axis as
well as the 1D ones do.  The velocity of the state is the
plant's measurement: ``--velocity difference`` or ``kalman`` (accel std ``--accel``).

Run: ``python benchmarks/plate_model.py [--train 3] [--seeds 0,1,2] [--velocity kalman]``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.algorithms.dataset import active_inputs, training_set  # noqa: E402
from pirem.gp import fit_gp  # noqa: E402
from pirem.spec import InputGroup  # noqa: E402
from pirem.systems.base import Rollout, run_episode  # noqa: E402
from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig  # noqa: E402

HORIZON = 160
DT = 0.025


def random_rollout(dims: int, seed: int, velocity: str, accel: float) -> Rollout:
    cfg = BulletConfig(dims=dims, ball="rigid", start_mean=(0.6, 0.7, 0.0, 0.0, 0.0, 0.0)[:3 * dims]
                       if dims == 2 else (0.6, 0.0, 0.0), velocity_estimate=velocity, kalman_accel_std=accel)
    rng = np.random.default_rng([seed, 99])
    lim = cfg.rate_limit * cfg.dt
    hold = int(round(0.5 / DT))
    levels = rng.uniform(-1.0, 1.0, size=(-(-HORIZON // hold), dims)) * lim
    u = np.repeat(levels, hold, axis=0)[:HORIZON]
    plant = BulletBallPlate(cfg)
    try:
        return run_episode(plant, lambda x, t: u[t], HORIZON, np.random.default_rng(seed), -np.full(dims, lim),
                           np.full(dims, lim))
    finally:
        plant.close()


def held_out_scores(gp, test: Rollout, angle_idx=()) -> tuple[np.ndarray, np.ndarray]:
    """Per output: one-step RMSE against the true change and the 2-sigma coverage."""
    X, _, _ = training_set([test], "transition", 2, angle_idx=angle_idx)
    keep = np.ones(test.steps, bool)
    for e in training_set([test], "transition", 2, angle_idx=angle_idx)[2]["excluded"]:
        keep[e["steps"]] = False
    true = np.asarray(test.extras["true_state"])
    true_prev = np.vstack([test.x[:1] * np.nan, true[:-1]])     # the true start state is not recorded
    dtrue = (true - true_prev)[keep]
    mean, var = gp.predict(X)
    noise = np.exp(2 * np.asarray(gp.log_hyp)[:, -1])
    ok = np.all(np.isfinite(dtrue), axis=1)
    err = mean[ok] - dtrue[ok]
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    inside = np.mean(np.abs(err) <= 2 * np.sqrt(var[ok] + noise), axis=0)
    return rmse, inside


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=int, default=3)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--velocity", default="kalman")
    ap.add_argument("--accel", type=float, default=0.5)
    args = ap.parse_args()
    groups = [InputGroup(states=[0, 2, 4], controls=[0]), InputGroup(states=[1, 3, 5], controls=[1])]
    physical_1d = [InputGroup(states=[0], inputs=[1]), InputGroup(states=[1], inputs=[1, 2], controls=[0]),
                   InputGroup(states=[2], inputs=[2], controls=[0])]
    physical_2d = [InputGroup(states=[0], inputs=[2]), InputGroup(states=[1], inputs=[3]),
                   InputGroup(states=[2], inputs=[2, 4], controls=[0]), InputGroup(states=[3], inputs=[3, 5], controls=[1]),
                   InputGroup(states=[4], inputs=[4], controls=[0]), InputGroup(states=[5], inputs=[5], controls=[1])]
    rows = {}
    for seed in [int(s) for s in args.seeds.split(",")]:
        for dims in (1, 2):
            rolls = [random_rollout(dims, 10 * seed + i, args.velocity, args.accel) for i in range(args.train + 1)]
            train, test = rolls[:-1], rolls[-1]
            X, Y, rec = training_set(train, "transition", 2)
            variants = ({"1d": None, "1d physical": physical_1d} if dims == 1 else
                        {"2d full": None, "2d per-axis": groups, "2d physical": physical_2d})
            for name, grp in variants.items():
                active = active_inputs(rec["columns"], grp, Y.shape[1])
                gp = fit_gp(X, Y, np.random.default_rng(seed), sparse_above=400, n_inducing=100, restarts=0,
                            max_iter=200, active=active)
                rmse, inside = held_out_scores(gp, test)
                rows.setdefault(name, []).append((rmse, inside, X.shape[0]))
    names = {"1d": ["x", "vx", "theta_x"], "2d full": ["x", "y", "vx", "vy", "theta_x", "theta_y"]}
    names["2d per-axis"] = names["2d physical"] = names["2d full"]
    names["1d physical"] = names["1d"]
    print(f"held-out one-step prediction, {args.train} random training rollouts, velocity {args.velocity}"
          f" (accel std {args.accel}), seeds {args.seeds}; medians over seeds")
    print(f"{'model':<13} {'N':>5}  one-step RMSE of the change of each state / fraction within 2 sigma")
    for name, rs in rows.items():
        rmse = np.median([r[0] for r in rs], axis=0)
        inside = np.median([r[1] for r in rs], axis=0)
        cells = "  ".join(f"{label} {rm:.2e}/{ins:.2f}" for label, rm, ins in zip(names[name], rmse, inside))
        print(f"{name:<13} {int(np.median([r[2] for r in rs])):>5}  {cells}")

if __name__ == "__main__":
    main()
