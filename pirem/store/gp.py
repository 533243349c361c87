"""Rebuild the GP of a stored iteration from its ``/gp`` snapshot and the stored rollouts.

The snapshot holds the hyperparameters, the pseudo-inputs of a sparse GP and the
training set's composition (:func:`pirem.dataset.training_record`: which train
rollouts and steps, how the rows were formed, the prior mean); the rollouts are in the
run's iteration files.  JSON keeps every float exactly, so the rebuilt predictor is the
one the run used.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..dataset import dataset_from_record
from ..gp import ExactGP, SparseGP
from .reader import RunReader, rollout_from_record
from .schemas import StoreError

__all__ = ["load_gp", "gp_snapshot_of"]


def gp_snapshot_of(run: Path | str, iteration: int) -> dict:
    """The ``/gp`` message of ``iteration`` (the last one, if several)."""
    reader = RunReader(run)
    if iteration not in reader.iterations():
        raise StoreError(f"{run}: no finished iteration {iteration} (it holds {reader.iterations()})")
    snaps = [m.data for m in reader.messages("/gp", iteration=iteration)]
    if not snaps:
        raise StoreError(f"{run}: iteration {iteration} stored no GP (a random or model-only iteration)")
    return snaps[-1]


def load_gp(run: Path | str, iteration: int):
    """The GP (:class:`~pirem.gp.ExactGP` or :class:`~pirem.gp.SparseGP`) that
    ``iteration`` of ``run`` fitted, rebuilt from the stored snapshot and rollouts."""
    snap = gp_snapshot_of(run, iteration)
    if "data" not in snap:
        raise StoreError(f"{run}: the GP snapshot of iteration {iteration} has no training-set record "
                         "(written by an older pirem)")
    rollouts = {r["iteration"]: rollout_from_record(r) for r in RunReader(run).rollouts(kind="train")}
    X, Y = dataset_from_record(snap["data"], rollouts)
    log_hyp = np.asarray(snap["log_hyp"], dtype=np.float64)
    if snap["kind"] == "exact":
        return ExactGP.from_log_hyp(X, Y, log_hyp)
    if snap["kind"] == "sparse":
        return SparseGP.from_log_hyp(X, Y, log_hyp, np.asarray(snap["inducing"], dtype=np.float64))
    raise StoreError(f"{run}: unknown GP kind {snap['kind']!r} in iteration {iteration}")
