"""Sweeps: many (spec, seed) runs in parallel, locally or on a Ray cluster, idempotent and resumable."""
from .manifest import Manifest, ManifestError, PlannedRun, load_manifest, plan_runs
from .task import Task, TaskResult, finished, run_task, stored_run

__all__ = ["Manifest", "ManifestError", "PlannedRun", "Task", "TaskResult", "finished", "load_manifest",
           "plan_runs", "run_task", "stored_run"]
