"""Why a stored closed-loop policy's evaluation episodes miss: re-execute it under variants.

Loads the policy of iteration ``K`` of a stored run and executes it ``--episodes`` times from
fresh start draws (``default_rng([seed, K, DIAGNOSTIC_STREAM, j])``, apart from the run's own
training and evaluation streams), judged by the spec's ``stop.success`` on the simulator's true
state, once per variant:

- ``--set key=value`` (repeatable; one variant per ``--set``, value parsed as YAML): the
  episodes on a plant built from the stored spec with that key changed, e.g.
  ``system.position_noise_std=0.0002`` (a camera 10x more precise) or
  ``system.velocity_estimate=kalman_ca``; the policy is the stored one, unchanged.
- ``--gain-scale S`` (repeatable) with ``--from T0``: a superposed PIREM-iLQR policy with the
  model's feedback gains ``K^a_t`` scaled by ``S`` for ``t >= T0``, its residual feed-forward
  compensated by ``(1 - S) K^a_t (m_t - x^a_t)`` at the plan's predicted mean ``m_t`` (the
  run's ``/prediction``), so that the predicted mean path is the stored one and only the
  feedback around it changes.

The stored spec itself is always the first line (the baseline in the same process).  Prints per
variant the hold count and each episode's final true position / velocity [cm, cm/s].

Run: ``python benchmarks/hold_diagnostics.py RUN K [--set key=value ...] [--gain-scale S ... --from T0]
[--episodes 7]``.
"""
from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from pilco_tasks import set_key  # noqa: E402
from pirem.algorithms import build_experiment  # noqa: E402
from pirem.algorithms.loop import execute, is_success, policy_from_message  # noqa: E402
from pirem.control.policies import SuperposedPolicy  # noqa: E402
from pirem.spec import parse_spec  # noqa: E402
from pirem.store import RunReader  # noqa: E402

#: Stream of the diagnostic episodes' start draws, apart from ``[seed, k]`` and the evaluation stream.
DIAGNOSTIC_STREAM = 7919


def with_key(spec_data: dict, assignment: str) -> dict:
    """A copy of the spec's data with the dotted ``key=value`` set (value parsed as YAML)."""
    key, _, text = assignment.partition("=")
    data = copy.deepcopy(spec_data)
    set_key(data, key, yaml.safe_load(text))
    return data


def scaled_gains(policy: SuperposedPolicy, mean: np.ndarray, scale: float, t0: int) -> SuperposedPolicy:
    """``policy`` with ``K^a_t`` scaled by ``scale`` for ``t >= t0`` and the residual's
    feed-forward compensated at the predicted mean ``mean (T+1, n)`` (the module docstring)."""
    out = copy.deepcopy(policy)
    base, residual = out.base, out.residual
    for t in range(t0, base.K.shape[0]):
        residual.u_ref[t] = residual.u_ref[t] + (1.0 - scale) * base.K[t] @ (mean[t] - base.x_ref[t])
        base.K[t] = scale * base.K[t]
    return out


def episodes(spec_data: dict, policy, k: int, n: int) -> tuple[int, list[str]]:
    """Hold count and final true (x, v) of ``n`` fresh episodes of ``policy`` on the spec's plant."""
    spec = parse_spec(spec_data, "diagnostic variant")
    exp = build_experiment(spec)
    held, finals = 0, []
    try:
        for j in range(n):
            r = execute(exp, policy, np.random.default_rng([spec.seed, k, DIAGNOSTIC_STREAM, j]))
            held += is_success(r, spec)
            ts = r.extras["true_state"]
            finals.append(f"{100 * ts[-1, 0]:+.1f}/{100 * ts[-1, 1]:+.1f}")
    finally:
        exp.plant.close()
    return held, finals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("iteration", type=int)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--gain-scale", action="append", default=[], type=float, metavar="S")
    ap.add_argument("--from", dest="t0", type=int, default=0, metavar="T0")
    ap.add_argument("--episodes", type=int, default=7)
    args = ap.parse_args()
    reader = RunReader(args.run)
    spec_data = reader.metadata()["spec"]
    stored = [m.data for m in reader.messages("/policy", iteration=args.iteration)]
    if not stored:
        sys.exit(f"iteration {args.iteration} of {args.run} stored no policy")
    policy = policy_from_message(stored[-1])
    variants = [("stored", spec_data, policy)]
    variants += [(f"--set {a}", with_key(spec_data, a), policy) for a in args.set]
    if args.gain_scale:
        if not isinstance(policy, SuperposedPolicy):
            sys.exit("--gain-scale needs a superposed (PIREM-iLQR) policy")
        mean = np.array([m.data["mean"] for m in reader.messages("/prediction", iteration=args.iteration)])
        variants += [(f"K^a x {s} from step {args.t0}", spec_data, scaled_gains(policy, mean, s, args.t0))
                     for s in args.gain_scale]
    for name, data, pol in variants:
        held, finals = episodes(data, pol, args.iteration, args.episodes)
        print(f"{name}: holds {held}/{args.episodes}   final x/v [cm, cm/s]: {' '.join(finals)}", flush=True)


if __name__ == "__main__":
    main()
