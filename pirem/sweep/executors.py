"""Running sweep tasks in parallel: a local process pool or a Ray cluster.

Both executors run :func:`pirem.sweep.task.run_task` on every task and yield the same
events to the caller (who draws the live view):

- ``{"event": "started", "run", "pid", "resumed", "set_aside"}`` when a worker begins
  training a run (``set_aside``: damaged iteration files renamed before resuming),
- ``{"event": "iteration", "run", "iteration", "max_iterations", "stage"}`` from the loop,
- ``{"event": "finished", "run", "result": TaskResult}``,
- ``{"event": "failed", "run", "message", "detail"}`` when the run raised or its worker died.

One failing run does not stop the others.  Workers run with single-threaded BLAS.
Workers exit as soon as the sweep's process is gone (even after a SIGKILL of it), so
no orphan keeps writing a run folder that a re-run of the sweep will claim; the
run-folder lock guards the rest.
"""
from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import signal
import socket
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from .task import SINGLE_THREAD_BLAS, Task, TaskResult, run_task

#: How often the parent looks at its workers and their events [s].
POLL_S = 0.2

#: How often a run whose worker process died is started again (it resumes from its folder).
MAX_RETRIES = 3

_events: Any = None  # the worker's event queue, set by _init_worker


def _failure(exc: BaseException) -> tuple[str, str]:
    """One line and the full traceback of a run's exception (the worker's, where it came through)."""
    if isinstance(exc, RunError):
        return exc.args[0], exc.args[1]
    detail = "".join(traceback.format_exception(exc))
    return f"{type(exc).__name__}: {exc}".splitlines()[0], detail


class RunError(Exception):
    """A run's exception as ``(one line, traceback)``: it crosses to the parent process intact,
    whatever the original exception's constructor (not every exception survives pickling)."""


def _run_reporting_errors(task: Task, events) -> TaskResult:
    try:
        return run_task(task, events)
    except Exception as exc:
        raise RunError(*_failure(exc)) from None


@contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` updated with ``values`` (inherited by processes spawned meanwhile), then restored."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _exit_when(gone: Callable[[], bool]) -> None:
    """Exit the process at once when ``gone()`` (checked every POLL_S seconds) says the sweep is over.

    The run in progress loses only its unfinished iteration (files appear by rename
    when complete) and resumes from its folder when the sweep is run again.
    """
    while not gone():
        time.sleep(POLL_S)
    os._exit(1)


def _watch(gone: Callable[[], bool]) -> None:
    threading.Thread(target=_exit_when, args=(gone,), daemon=True).start()


def _init_worker(parent_pid: int, events, stop) -> None:
    global _events
    _events = events
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
    _watch(lambda: stop.is_set() or os.getppid() != parent_pid)


def _pool_task(task: Task):
    return _run_reporting_errors(task, _events.put)


def _drain(events) -> Iterator[dict]:
    while True:
        try:
            yield events.get_nowait()
        except queue_module.Empty:
            return


def run_local(tasks: list[Task], workers: int) -> Iterator[dict]:
    """Run ``tasks`` in a pool of ``workers`` spawned processes; yield events as they come.

    If a worker process dies (killed, crashed), the pool breaks; its runs go to a fresh
    pool and resume from their folders, at most MAX_RETRIES times each (as Ray retries
    a task whose worker died), then they are reported failed.  When the
    caller stops iterating (Ctrl-C), the workers exit at once.
    """
    ctx = multiprocessing.get_context("spawn")
    pending = list(tasks)
    retries: dict[str, int] = {}
    with _environment(SINGLE_THREAD_BLAS):
        while pending:
            events, stop = ctx.Queue(), ctx.Event()
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                       initargs=(os.getpid(), events, stop))
            try:
                futures: dict[Future, Task] = {pool.submit(_pool_task, t): t for t in pending}
                pending = []
                while futures:
                    done, _ = wait(futures, timeout=POLL_S, return_when=FIRST_COMPLETED)
                    yield from _drain(events)
                    for future in done:
                        task = futures.pop(future)
                        exc = future.exception()
                        if exc is None:
                            yield {"event": "finished", "run": task.name, "result": future.result()}
                        elif isinstance(exc, BrokenProcessPool) and retries.get(task.name, 0) < MAX_RETRIES:
                            retries[task.name] = retries.get(task.name, 0) + 1
                            pending.append(task)
                        elif isinstance(exc, BrokenProcessPool):
                            yield {"event": "failed", "run": task.name, "detail": _failure(exc)[1],
                                   "message": f"worker processes died {MAX_RETRIES + 1} times while this run was in "
                                              "flight (killed or crashed); finished iterations are kept"}
                        else:
                            message, detail = _failure(exc)
                            yield {"event": "failed", "run": task.name, "message": message, "detail": detail}
            except BaseException:  # Ctrl-C or the caller stopped listening: end the workers now
                stop.set()
                raise
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
                events.close()


def run_ray(tasks: list[Task], address: str | None, num_cpus: int | None) -> Iterator[dict]:
    """Run ``tasks`` as Ray tasks (one CPU each); yield events as they come.

    ``address`` joins a running cluster (its nodes need pirem installed and a shared
    ``--out`` folder); without it a local Ray instance with ``num_cpus`` CPUs is started,
    without the dashboard.  Ray retries a task whose worker or node died; the retry
    resumes the run from its folder.
    """
    import ray

    options: dict[str, Any] = {"runtime_env": {"env_vars": dict(SINGLE_THREAD_BLAS)}, "log_to_driver": False,
                               "configure_logging": False}
    if address is None:
        options.update(num_cpus=num_cpus, include_dashboard=False)
    ray.init(address=address, **options)
    refs: dict = {}
    try:
        events = ray.remote(num_cpus=0)(_EventLog).remote()
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(_ray_task)
        driver = (socket.gethostname(), os.getpid())
        refs = {remote.remote(t, events, driver): t for t in tasks}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1, timeout=POLL_S)
            yield from ray.get(events.take.remote())
            for ref in done:
                task = refs.pop(ref)
                try:
                    yield {"event": "finished", "run": task.name, "result": ray.get(ref)}
                except ray.exceptions.RayTaskError as exc:
                    message, detail = _failure(exc.cause if exc.cause is not None else exc)
                    yield {"event": "failed", "run": task.name, "message": message, "detail": detail}
                except ray.exceptions.RayError as exc:
                    message, detail = _failure(exc)
                    yield {"event": "failed", "run": task.name, "message": message, "detail": detail}
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        ray.shutdown()


class _EventLog:
    """Ray actor collecting task events; tasks send without waiting (a task blocked on a
    remote call would lend its CPU to another task and overcommit the node)."""

    def __init__(self):
        self.events: list[dict] = []

    def put(self, event: dict) -> None:
        self.events.append(event)

    def take(self) -> list[dict]:
        taken, self.events = self.events, []
        return taken


_watched_driver: int | None = None  # the driver a Ray worker watches (set once per worker process)


def _ray_task(task: Task, events, driver: tuple[str, int]):
    """``run_task`` in a Ray worker; on the driver's host the worker exits when the driver is gone.

    A local Ray instance dies with a SIGKILLed driver, but its workers notice only
    after tens of seconds; on other hosts Ray ends the tasks of a dead driver itself.
    """
    global _watched_driver
    host, pid = driver
    if _watched_driver is None and host == socket.gethostname():
        _watched_driver = pid
        _watch(lambda: not _process_exists(pid))
    return _run_reporting_errors(task, events.put.remote)


def _process_exists(pid: int) -> bool:
    """Whether process ``pid`` still runs; on Linux a zombie (killed, not yet reaped) counts as gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        if os.path.isdir("/proc/self"):
            return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
