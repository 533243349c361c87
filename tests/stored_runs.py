"""Test helper: train an experiment into a run folder of the store."""
from __future__ import annotations

from pathlib import Path

from pirem.algorithms import run_experiment
from pirem.store import RunWriter


def trained(runs: Path, spec, name: str) -> Path:
    """Run ``spec`` (:func:`pirem.algorithms.run_experiment`) into ``runs/<name>``; returns the run folder."""
    writer = RunWriter.create(runs, spec.model_dump(mode="json"), spec.seed, name=name)
    run_experiment(spec, writer)
    return writer.run_dir
