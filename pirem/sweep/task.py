"""One sweep task: a (spec, seed) run in its own folder, exactly as ``pirem train`` runs it.

:func:`run_task` executes in a worker process (local pool or Ray).  It holds the run
folder's lock (:func:`pirem.store.claim.run_lock`), creates the folder or reopens it,
skips a finished run and otherwise continues it where it stopped with the learning
loop's resume logic: iteration ``k`` draws from ``default_rng([seed, k])``, so a run
continued after a crash stores the same rollouts as an uninterrupted one.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .. import BLAS_THREAD_VARS
from ..registry import learns
from ..store import RunReader, StoreError
from ..store.claim import claim_run, folder_state, run_lock

#: Environment of a worker process: single-threaded BLAS (the matrices are small and
#: several runs share the cores).  Must be set before numpy is imported.
SINGLE_THREAD_BLAS = {var: "1" for var in BLAS_THREAD_VARS}

#: Event callback of a task: ``{"event": "started" | "iteration", "run": name, ...}``.
Events = Callable[[dict[str, Any]], None]


@dataclass(frozen=True)
class Task:
    """What a worker needs to run one (spec, seed): no file of the manifest is read there."""

    name: str
    runs_dir: str
    spec: dict[str, Any]
    seed: int


@dataclass(frozen=True)
class TaskResult:
    name: str
    run_dir: str
    status: str          # "done" (trained now) or "reused" (already finished)
    success: bool
    iterations: int
    real_rollouts: int
    wall_s: float


def max_iterations(spec) -> int:
    """Iterations of a complete run: the loop's ``max_rollouts``, or 1 for an algorithm that learns
    nothing (plain iLQR; :attr:`pirem.registry.AlgorithmEntry.learns`)."""
    return spec.stop.max_rollouts if learns(spec.algorithm) else 1


def expected_length(spec) -> int:
    """A proxy of a run's length (simulated steps of a complete run): sweeps start the longest first,
    so that no long run is left alone at the end while the other workers idle."""
    return spec.horizon * max_iterations(spec)


def finished(spec, summaries: list[dict]) -> bool:
    """A run is complete when its last iteration succeeded or it used all its iterations."""
    return bool(summaries) and (bool(summaries[-1]["success"]) or summaries[-1]["iteration"] + 1 >= max_iterations(spec))


def stored_run(run_dir: Path, spec: dict[str, Any]) -> list[dict] | None:
    """The iteration summaries of the run in ``run_dir``, or None when there is no run yet.

    Raises StoreError when the folder is no run folder or holds a run of another spec.
    """
    from ..spec import parse_spec

    if folder_state(run_dir) == "new":
        return None
    reader = RunReader(run_dir)
    stored = parse_spec(reader.metadata().get("spec"), f"stored in {run_dir}").model_dump(mode="json")
    if stored != spec:
        changed = sorted(k for k in set(stored) | set(spec) if stored.get(k) != spec.get(k))
        raise StoreError(f"{run_dir} holds a run of another spec (differs in {', '.join(changed)}); "
                         "use another --out or move the folder away")
    return reader.summaries()


def run_task(task: Task, events: Events | None = None) -> TaskResult:
    """Run (or finish, or reuse) one sweep run, as ``pirem train``; exceptions of the run itself propagate."""
    from ..algorithms import run_experiment
    from ..spec import parse_spec

    notify = events or (lambda event: None)
    spec = parse_spec(task.spec, f"run {task.name}")
    t0 = time.perf_counter()
    with run_lock(Path(task.runs_dir), task.name):
        run_dir = Path(task.runs_dir) / task.name
        summaries = stored_run(run_dir, task.spec)
        status = "reused"
        if summaries is None or not finished(spec, summaries):
            writer = claim_run(Path(task.runs_dir), task.name, task.spec, task.seed)
            set_aside = [f"{old.name} is {reason}: kept as {new.name}; its iteration is redone"
                         for old, new, reason in writer.set_aside_damaged()]  # as pirem train --resume
            notify({"event": "started", "run": task.name, "pid": os.getpid(), "resumed": summaries is not None,
                    "set_aside": set_aside})

            def progress(event: dict) -> None:
                notify({"event": "iteration", "run": task.name, "iteration": event["iteration"],
                        "max_iterations": event["max_iterations"], "stage": event["stage"]})

            summaries = [s.to_dict() for s in run_experiment(spec, writer, progress)]
            status = "done"
    last = summaries[-1] if summaries else {}
    return TaskResult(task.name, str(run_dir), status, bool(last.get("success", False)), len(summaries),
                      int(last.get("real_rollouts", 0)), time.perf_counter() - t0)
