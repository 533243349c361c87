"""Store encoding against the Foxglove SDK's typed messages, for the scene of one rollout.

Builds ``--steps`` ``foxglove.SceneUpdate`` messages of a ball-and-plate scene (plate,
fence, ball; random poses) and encodes them twice: as the store does (strict JSON,
``pirem.store.schemas.encode``) and as the SDK's typed message (protobuf,
``pirem.store.live.typed_scene_update(...).encode()``).  Prints the time of each
(best of ``--repeats``), the bytes and the bytes after zstd (the store's chunk compressor).
Run: ``python benchmarks/foxglove_encoding.py [--steps 161] [--repeats 5]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import zstandard

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pirem.store.foxglove import BallPlateScene, scene_update  # noqa: E402
from pirem.store.live import typed_scene_update  # noqa: E402
from pirem.store.schemas import encode  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=161)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    scene = BallPlateScene(0.05, (0.5, 0.5), 0.1, 0.1 * rng.standard_normal((args.steps, 3)),
                           0.05 * rng.standard_normal((args.steps, 2)))
    times = [s * 25_000_000 for s in range(args.steps)]
    encoders = {"JSON (store)": lambda d: encode(d), "SDK typed, protobuf": lambda d: typed_scene_update(d).encode()}
    compressor = zstandard.ZstdCompressor()
    for name, enc in encoders.items():
        best, data = float("inf"), []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            data = [enc(scene_update(scene, s, t)) for s, t in enumerate(times)]
            best = min(best, time.perf_counter() - t0)
        raw = b"".join(data)
        print(f"{name}: {args.steps} SceneUpdates in {best * 1e3:.1f} ms, {len(raw)} bytes, "
              f"{len(compressor.compress(raw))} bytes after zstd")


if __name__ == "__main__":
    main()
