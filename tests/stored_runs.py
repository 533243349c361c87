"""Test helper: train an experiment into a run folder of the store."""
from __future__ import annotations

from pathlib import Path

from pirem.algorithms import build_experiment, train
from pirem.store import RunWriter


def trained(runs: Path, spec, name: str) -> Path:
    """Run ``pirem.algorithms.train`` on ``spec`` into ``runs/<name>``; returns the run folder."""
    exp = build_experiment(spec)
    writer = RunWriter.create(runs, spec.model_dump(mode="json"), spec.seed, name=name)
    try:
        train(exp, writer)
    finally:
        exp.plant.close()
    return writer.run_dir
