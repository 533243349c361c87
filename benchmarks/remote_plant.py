"""Round-trip latency of one served plant step on loopback, against the embedded step.

Serves a spec's plant unpaced on a free 127.0.0.1 port (``pirem plant serve --no-realtime``
in a subprocess, so that server and client do not share one interpreter), connects a
``RemotePlant`` and times ``step`` over ``--steps`` steps (episodes of the spec's horizon, a
zero command), and the embedded plant's ``step`` the same way; prints the median,
90th and 99th percentiles and the protocol's share (served minus embedded median).
Run: ``python benchmarks/remote_plant.py [--spec experiments/pendulum/pilco.yaml] [--steps 1000]``.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.spec import load_spec  # noqa: E402
from pirem.systems import RemotePlant, make_system  # noqa: E402


def step_times(plant, steps: int, horizon: int) -> np.ndarray:
    """Wall time of each of ``steps`` zero-command steps [s], resetting every ``horizon`` steps."""
    times = []
    zero = np.zeros(plant.control_dim)
    episode = 0
    while len(times) < steps:
        plant.reset(np.random.default_rng([0, episode]))
        episode += 1
        for _ in range(min(horizon, steps - len(times))):
            start = time.perf_counter()
            plant.step(zero)
            times.append(time.perf_counter() - start)
    return np.asarray(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", default="experiments/pendulum/pilco.yaml")
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args()
    spec = load_spec(args.spec)
    embedded, _ = make_system(spec)
    local = step_times(embedded, args.steps, spec.horizon)
    embedded.close()
    root = Path(__file__).resolve().parents[1]
    server = subprocess.Popen([sys.executable, "-m", "cli.main", "plant", "serve", args.spec, "--no-realtime"],
                              cwd=root, stdout=subprocess.PIPE, text=True)
    try:
        address = server.stdout.readline().split()[-1]
        remote_plant = RemotePlant(address)
        remote = step_times(remote_plant, args.steps, spec.horizon)
        remote_plant.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(f"{args.spec}: {args.steps} steps, period {1e3 * spec.dt:.1f} ms")
    for name, t in (("embedded step", local), ("served step (round trip)", remote)):
        q = np.quantile(t, [0.5, 0.9, 0.99]) * 1e3
        print(f"{name:26s} median {q[0]:.3f} ms  p90 {q[1]:.3f} ms  p99 {q[2]:.3f} ms")
    print(f"protocol share of the median: {1e3 * (np.median(remote) - np.median(local)):.3f} ms")


if __name__ == "__main__":
    main()
