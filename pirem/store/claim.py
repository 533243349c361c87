"""Claiming a named run folder for one writer at a time (sweeps).

A sweep gives every (spec, seed) a fixed folder ``<out>/<name>/`` so that running the
same sweep again finds its earlier work.  :func:`claim_run` takes an exclusive
``flock`` on ``<out>/.locks/<name>.lock`` (released by the kernel when its holder dies,
even by SIGKILL; the file records the holder's pid and host) and then creates the run
folder, or reopens it for ``--resume``-style continuation.  A folder left behind by a
writer killed while creating it (no ``meta.mcap``, at most ``meta.mcap.tmp``) is made
anew; a folder holding anything else is refused untouched.
"""
from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .reader import META_FILE, TMP_SUFFIX
from .schemas import StoreError
from .writer import RunWriter

LOCK_DIR = ".locks"


class RunBusy(StoreError):
    """The run folder is being written by another live process."""


def folder_state(run_dir: Path) -> str:
    """``"new"`` (absent, or half-created: no ``meta.mcap`` and nothing but ``meta.mcap.tmp``) or ``"run"``.

    Raises StoreError for anything else, which must not be touched.
    """
    run_dir = Path(run_dir)
    if not run_dir.exists():
        return "new"
    if not run_dir.is_dir():
        raise StoreError(f"{run_dir} exists and is not a folder")
    if (run_dir / META_FILE).is_file():
        return "run"
    other = sorted(p.name for p in run_dir.iterdir() if p.name != META_FILE + TMP_SUFFIX)
    if other:
        raise StoreError(f"{run_dir} is not a run folder (holds {', '.join(other[:3])}); move it away")
    return "new"


@contextmanager
def run_lock(runs_dir: Path, name: str, wait_s: float = 30.0) -> Iterator[None]:
    """Hold the exclusive lock of run ``name`` under ``runs_dir``; RunBusy after ``wait_s``."""
    lock_dir = Path(runs_dir) / LOCK_DIR
    lock_dir.mkdir(parents=True, exist_ok=True)
    path = lock_dir / f"{name}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    holder = os.pread(fd, 256, 0).decode(errors="replace").strip() or "unknown"
                    raise RunBusy(f"{Path(runs_dir) / name} is being written by another process ({holder}); "
                                  "not touched") from None
                time.sleep(0.2)
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname()}).encode(), 0)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def claim_run(runs_dir: Path, name: str, spec: dict, seed: int) -> RunWriter:
    """Create run folder ``runs_dir/name`` for ``spec``, or reopen it; hold :func:`run_lock` around this.

    Reopening removes leftover ``*.tmp`` files, as ``pirem train --resume`` does; the
    caller checks that a reopened run holds the spec it expects.
    """
    run_dir = Path(runs_dir) / name
    if folder_state(run_dir) == "run":
        return RunWriter.open(run_dir)
    if run_dir.exists():
        (run_dir / (META_FILE + TMP_SUFFIX)).unlink(missing_ok=True)
        run_dir.rmdir()
    writer = RunWriter.create(runs_dir, spec, seed, name=name)
    if writer.run_dir != run_dir:
        raise StoreError(f"{run_dir} appeared while being created; the run went to {writer.run_dir}")
    return writer
