"""Independent policy searches run at once in forked worker processes (``policy.search_workers``).

PILCO's warm-started search and its ``policy.restarts`` searches from fresh random policies
share nothing but their inputs: each is a deterministic function of the GP, the start
distribution and its initial parameters (every random draw is made before they start).  So
they can run in parallel processes and give bit for bit the results of running them one
after another; only the wall time changes.  The searches are closures over the GP and the
cost: the workers are *forked* (they inherit them, nothing is pickled but the results), so
this needs a platform with ``fork`` (Linux, macOS); elsewhere the searches run in turn.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Sequence

__all__ = ["run_searches", "parallel_available"]

#: the searches of the pool being run; forked workers read them from here (inherited memory)
_TASKS: Sequence[Callable[[], Any]] = ()


def parallel_available() -> bool:
    """Whether worker processes can be forked on this platform."""
    return "fork" in multiprocessing.get_all_start_methods()


def _run(index: int) -> Any:
    return _TASKS[index]()


def run_searches(tasks: Sequence[Callable[[], Any]], workers: int = 1) -> list[Any]:
    """``[task() for task in tasks]``, computed by up to ``workers`` forked processes at once.

    The results come back in order (they must be picklable); an exception of a task is raised
    here, as in the sequential loop, and a worker that dies (killed, out of memory) raises
    :class:`concurrent.futures.process.BrokenProcessPool` instead of hanging.  ``workers <= 1``,
    a single task, or no ``fork``: the tasks run in this process, one after another."""
    global _TASKS
    n = min(int(workers), len(tasks))
    if n <= 1 or not parallel_available():
        return [task() for task in tasks]
    _TASKS = tasks
    try:
        with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_run, range(len(tasks))))
    finally:
        _TASKS = ()
