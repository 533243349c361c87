"""Schema registry and JSON encoding shared by the run writer and reader.

Every message schema is a JSON Schema file in ``pirem/store/schemas/`` named after the
schema (``pirem.RolloutStep.json``, ``foxglove.SceneUpdate.json``); the file's bytes are
stored verbatim as the MCAP schema data.  Messages are encoded as strict JSON: numpy
arrays become nested lists and non-finite floats become ``null`` (counted, so that the
writer can say how many values were stored as null).
"""
from __future__ import annotations

import json
import math
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

#: Folder holding the schema files (package data).
SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"

ROLLOUT_STEP = "pirem.RolloutStep"
ROLLOUT_SUMMARY = "pirem.RolloutSummary"
PREDICTION = "pirem.Prediction"
ILQR_ITERATION = "pirem.IlqrIteration"
ILQR_TRAJECTORY = "pirem.IlqrTrajectory"
POLICY = "pirem.Policy"
GP_SNAPSHOT = "pirem.GpSnapshot"
ITERATION_SUMMARY = "pirem.IterationSummary"
SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_TRANSFORM = "foxglove.FrameTransform"


class StoreError(Exception):
    """A run folder or MCAP file is missing, malformed, or used inconsistently."""


def schema_names() -> list[str]:
    """Names of all known schemas, sorted."""
    return sorted(p.name[: -len(".json")] for p in SCHEMA_DIR.glob("*.json"))


@lru_cache(maxsize=None)
def schema_bytes(name: str) -> bytes:
    """The exact bytes of schema ``name`` (raises StoreError for an unknown name)."""
    path = SCHEMA_DIR / f"{name}.json"
    if not path.is_file():
        raise StoreError(f"unknown schema {name!r}; known: {', '.join(schema_names())}")
    return path.read_bytes()


def to_jsonable(obj: Any, nonfinite: list[int] | None = None) -> Any:
    """Convert ``obj`` to plain JSON types: arrays to nested lists, NaN/inf to None.

    Each NaN/inf replaced by None is counted in ``nonfinite[0]`` when a counter is given.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v, nonfinite) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, nonfinite) for v in obj]
    if isinstance(obj, np.ndarray):
        if nonfinite is not None and obj.dtype.kind in "fc":
            nonfinite[0] += int(obj.size - np.count_nonzero(np.isfinite(obj)))
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        if math.isfinite(value):
            return value
        if nonfinite is not None:
            nonfinite[0] += 1
        return None
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"cannot store a value of type {type(obj).__name__} as JSON")


def encode(message: Any, nonfinite: list[int] | None = None) -> bytes:
    """Compact strict-JSON bytes of ``message`` (see :func:`to_jsonable`)."""
    return json.dumps(to_jsonable(message, nonfinite), allow_nan=False, separators=(",", ":")).encode()
