"""Where one policy-search evaluation of a PILCO pendulum task spends its time (issue 30).

Usage: python benchmarks/pilco_eval_cost.py [--task reference|gym|thesis] [--rollouts 1] [--runs 20]

Setting: the task's spec (``experiments/pendulum/pilco-<task>.yaml``, ``thesis``: ``pilco.yaml``)
with the dynamics GP fitted to ``--rollouts`` random rollouts of its own exploration (seed 0,
the GP of a run's first policy search for ``--rollouts 1``) and a fresh random policy.  Prints
the GP's size, the CPU time of one evaluation of the expected cost and its gradient (the median
of ``--runs``) and its split over the belief step's blocks: the policy (on the sin/cos
features for ``policy.inputs: trig``), the trig block, the GP moment matching, the next
state and the cost (the blocks of :mod:`pirem.belief` as the chain calls them),
each measured as the CPU time inside that block's function over the same evaluations.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import pirem.algorithms.policy_search as policy_search  # noqa: E402
import pirem.belief.chain as chain  # noqa: E402
from pirem.algorithms import build_experiment  # noqa: E402
from pirem.algorithms.dataset import training_set  # noqa: E402
from pirem.algorithms.loop import execute  # noqa: E402
from pirem.algorithms.pilco import fit_dynamics_gp, init_policy, random_policy, start_distribution  # noqa: E402
from pirem.spec import load_spec  # noqa: E402
from pirem.systems import contact_margin  # noqa: E402

#: the belief step's blocks: name -> the modules and the function names they call them by
BLOCKS = {"policy": ((chain, "policy_moments"),),
          "trig features": ((chain, "trig_features"), (policy_search, "trig_features")),
          "GP moment matching": ((policy_search, "gp_moments"),),
          "next state": ((policy_search, "next_state"),),
          "cost": ((policy_search, "expected_state_cost"),)}


def timed(table: dict, key: str, fn):
    """``fn`` adding its CPU time to ``table[key]``."""
    def wrapper(*args, **kwargs):
        c0 = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            table[key] = table.get(key, 0.0) + time.process_time() - c0
    return wrapper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="reference")
    ap.add_argument("--rollouts", type=int, default=1)
    ap.add_argument("--runs", type=int, default=20)
    args = ap.parse_args()
    path = ROOT / "experiments" / "pendulum" / ("pilco.yaml" if args.task == "thesis" else f"pilco-{args.task}.yaml")
    spec = load_spec(path)
    exp = build_experiment(spec)
    alg = exp.algorithm
    rngs = [np.random.default_rng([0, k]) for k in range(args.rollouts)]
    history = [execute(exp, random_policy(spec, alg.u_max, rng), rng) for rng in rngs]
    exp.plant.close()
    X, Y, data = training_set(history, "transition", contact_margin(spec), angle_idx=alg.angle_idx)
    gp = fit_dynamics_gp(spec, X, Y, np.random.default_rng([0, args.rollouts]), columns=data["columns"])
    g = policy_search.prepare_gp(gp, process_noise=spec.gp.noise == "process")
    policy = init_policy(spec, np.concatenate([r.x for r in history]), alg.u_max, np.random.default_rng(1))
    m0, s0 = start_distribution(spec)

    def evaluate():
        return policy_search.expected_cost(policy, g, m0, s0, spec.horizon, alg.cost, alg.angle_idx)

    evaluate()
    total = []
    for _ in range(args.runs):
        c0 = time.process_time()
        evaluate()
        total.append(time.process_time() - c0)
    blocks: dict[str, float] = {}
    for name, places in BLOCKS.items():
        for module, fn in places:
            setattr(module, fn, timed(blocks, name, getattr(module, fn)))
    c0 = time.process_time()
    for _ in range(args.runs):
        evaluate()
    timed_total = time.process_time() - c0
    print(f"{args.task}: GP on {X.shape[0]} transitions, inputs {X.shape[1]}, outputs {Y.shape[1]}; "
          f"policy {type(policy).__name__}, {policy.get_params().size} parameters; horizon {spec.horizon}")
    print(f"one evaluation (J and dJ/dtheta): median {np.median(total) * 1e3:.1f} ms CPU over {args.runs}")
    for name, sec in sorted(blocks.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<20} {sec / args.runs * 1e3:7.1f} ms  {sec / timed_total:6.1%}")


if __name__ == "__main__":
    main()
