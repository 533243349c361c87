"""Writing run folders: ``meta.mcap`` and crash-safe ``iter_XXX.mcap`` / ``rollouts_XXX.mcap``.

Every iteration file and ``meta.mcap`` is written as ``<name>.tmp`` and renamed into
place with ``os.replace`` only after its ``with`` block ends without an exception, so a
run killed at any moment keeps every finished iteration readable.  A ``rollouts_XXX.mcap``
is written in place and flushed after every rollout, so a killed ``pirem rollout`` keeps
every finished episode.

Log times: file ``k`` starts at ``k * FILE_SPAN_NS``; a rollout's steps are logged at
their time since the rollout start, rollouts follow each other with a one-second gap,
and messages without a time of their own take the next nanosecond.  A prediction
written with ``overlay=True`` shares the time axis of the rollout written after it, so
that Foxglove plots the two on top of each other.

Non-finite values are stored as ``null``; every writer counts them per topic
(:attr:`IterationWriter.nonfinite`) and the iteration summary carries the counts.

An ``observer`` (:data:`Observer`, e.g. the live view of :mod:`pirem.store.live`) is
handed every message right after it is written, with its encoded bytes; it changes
nothing in the files.
"""
from __future__ import annotations

import fcntl
import os
import platform
import signal
import subprocess
import threading
from collections import Counter
from contextlib import contextmanager, suppress
from datetime import datetime
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import IO, Any, Callable, Iterator

import numpy as np
from mcap.writer import CompressionType, Writer

import pirem
from . import schemas as S
from .foxglove import BallPlateScene, frame_transforms, scene_update
from .reader import (ITER_RE, META_FILE, ROLLOUTS_RE, TMP_SUFFIX, RunReader, damage_of, indexed_files,
                     iter_file_name, read_records, rollouts_file_name)
from .schemas import StoreError, encode, schema_bytes

#: Log-time offset between consecutive files (1000 s).
FILE_SPAN_NS = 1_000_000_000_000
#: Gap between consecutive rollouts of one file (1 s).
ROLLOUT_GAP_NS = 1_000_000_000
#: Uncompressed bytes per MCAP chunk: a damaged file loses at most the chunk it is cut in.
CHUNK_SIZE = 256 * 1024

_STATUS_OK = "ok"

#: Sees every written message: ``(topic, schema_name, message, encoded bytes, log_time_ns)``.
Observer = Callable[[str, str, dict, bytes, int], None]
_SOURCE_ROOT = Path(__file__).resolve().parents[2]


def _dist_version(name: str) -> str:
    try:
        return importlib_metadata.version(name)
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def _git_commit() -> str:
    """Commit of the repository holding pirem's source, or ``"unknown"``."""
    try:
        out = subprocess.run(["git", "rev-parse", "--show-toplevel", "HEAD"], cwd=_SOURCE_ROOT,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    lines = out.stdout.split()
    if out.returncode != 0 or len(lines) != 2 or Path(lines[0]).resolve() != _SOURCE_ROOT:
        return "unknown"
    return lines[1]


def pirem_version() -> str:
    """Version of the running pirem."""
    return getattr(pirem, "__version__", None) or _dist_version("pirem")


def run_info(seed: int, name: str, created: datetime) -> dict[str, str]:
    """The ``run`` metadata record: seed, name, creation time, versions, git commit."""
    return {
        "seed": str(int(seed)),
        "name": name,
        "created": created.isoformat(timespec="seconds"),
        "pirem_version": pirem_version(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": _dist_version("scipy"),
        "pybullet": _dist_version("pybullet"),
        "mcap": _dist_version("mcap"),
        "git_commit": _git_commit(),
    }


def _start_writer(stream: IO[bytes]) -> Writer:
    writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=CHUNK_SIZE)
    writer.start(profile="", library=f"pirem {pirem_version()}")
    return writer


def _commit(stream: IO[bytes], tmp: Path, path: Path) -> None:
    """Flush ``tmp`` to disk and rename it to ``path``; on failure (a full disk) ``tmp`` is removed."""
    try:
        stream.flush()
        os.fsync(stream.fileno())
        stream.close()
        os.replace(tmp, path)
    except OSError:
        stream.close()
        tmp.unlink(missing_ok=True)
        raise


#: The signals :func:`interrupts_held` holds: Ctrl-C and SIGTERM (sent by CI, Slurm and ``timeout``).
HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def interrupts_held() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT) or SIGTERM that arrives inside the block and hand it to its
    handler when the block has finished (``KeyboardInterrupt`` for Ctrl-C), so that a record
    is written whole.  Only signals with a Python handler are held (main thread only;
    elsewhere, or inside an outer such block, which then holds them, the block runs unchanged)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in HELD_SIGNALS}
    taken = {s: h for s, h in previous.items() if callable(h) and not getattr(h, "holds_interrupts", False)}
    if not taken:
        yield
        return
    held: list[int] = []

    def hold(signum, frame):
        held.append(signum)

    hold.holds_interrupts = True
    for s in taken:
        signal.signal(s, hold)
    try:
        yield
    finally:
        for s, h in taken.items():
            signal.signal(s, h)
    if held:
        taken[held[0]](held[0], None)


@contextmanager
def _atomic_file(path: Path) -> Iterator[IO[bytes]]:
    """A binary stream on ``path.tmp`` renamed to ``path`` on clean exit, deleted otherwise."""
    tmp = path.with_name(path.name + TMP_SUFFIX)
    stream = open(tmp, "wb")
    try:
        yield stream
    except BaseException:
        stream.close()
        tmp.unlink(missing_ok=True)
        raise
    _commit(stream, tmp, path)


def _require(message: dict, keys: tuple[str, ...], what: str) -> None:
    missing = [k for k in keys if k not in message]
    if missing:
        raise ValueError(f"{what} lacks {', '.join(missing)}")


def _flat(prefix: str, values: np.ndarray) -> dict[str, Any]:
    """Plot-friendly scalar fields ``prefix_0, prefix_1, ...``."""
    return {f"{prefix}_{i}": v for i, v in enumerate(values)}


class IterationWriter:
    """Writes the messages of one MCAP data file (one iteration, or extra rollouts)."""

    def __init__(self, stream: IO[bytes], iteration: int | None, time_offset_ns: int,
                 observer: Observer | None = None, flush_each_rollout: bool = False):
        self.iteration = iteration
        self._observer = observer
        #: end the chunk and flush the stream after every rollout (a killed process keeps them all)
        self.flush_each_rollout = flush_each_rollout
        self._writer = _start_writer(stream)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._sequence: dict[int, int] = {}
        self._next_time = time_offset_ns
        self._last_time: dict[str, int] = {}
        self._rollouts = 0
        self.closed = False
        #: NaN/inf values stored as null, per topic.
        self.nonfinite: Counter = Counter()

    def close(self, finish: bool = True) -> None:
        """Write the summary section (``finish``) and refuse further messages."""
        if finish and not self.closed:
            self._writer.finish()
        self.closed = True

    def _channel(self, topic: str, schema_name: str) -> int:
        if topic in self._channels:
            channel_id, bound = self._channels[topic]
            if bound != schema_name:
                raise StoreError(f"topic {topic} already carries {bound}, not {schema_name}")
            return channel_id
        if schema_name not in self._schemas:
            self._schemas[schema_name] = self._writer.register_schema(
                schema_name, S.SCHEMA_ENCODING, schema_bytes(schema_name))
        channel_id = self._writer.register_channel(topic, S.MESSAGE_ENCODING, self._schemas[schema_name])
        self._channels[topic] = (channel_id, schema_name)
        self._sequence[channel_id] = 0
        return channel_id

    def write(self, topic: str, schema_name: str, message: dict, log_time_ns: int | None = None) -> None:
        """Write ``message`` on ``topic`` with the known schema ``schema_name``.

        ``log_time_ns`` must not precede the previous message's on the same topic;
        default: the next nanosecond.
        """
        if self.closed:
            raise StoreError("this iteration file is already closed")
        if log_time_ns is None:
            log_time_ns = self._next_time
        elif log_time_ns < self._last_time.get(topic, 0):
            raise StoreError(f"log time {log_time_ns} ns precedes the previous message on {topic} "
                             f"({self._last_time[topic]} ns)")
        channel_id = self._channel(topic, schema_name)
        nonfinite = [0]
        data = encode(message, nonfinite)
        self._writer.add_message(channel_id, log_time=int(log_time_ns), data=data,
                                 publish_time=int(log_time_ns), sequence=self._sequence[channel_id])
        if self._observer is not None:
            self._observer(topic, schema_name, message, data, int(log_time_ns))
        if nonfinite[0]:
            self.nonfinite[topic] += nonfinite[0]
        self._sequence[channel_id] += 1
        self._last_time[topic] = int(log_time_ns)
        self._next_time = max(self._next_time, int(log_time_ns) + 1)

    def _times(self, t: np.ndarray) -> np.ndarray:
        """Log times of a time series starting at the next free time."""
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            raise ValueError("times must be finite and non-decreasing")
        return self._next_time + np.round((t - t[0]) * 1e9).astype(np.int64)

    def write_rollout(self, rollout, kind: str = "train", episode: int = 0,
                      cost: np.ndarray | None = None, scene: BallPlateScene | None = None,
                      policy_iteration: int | None = None) -> None:
        """Write ``/rollout/step`` per time step and one ``/rollout/summary``.

        ``cost`` is an optional per-step cost ``(T+1,)``; ``scene`` adds ``/tf`` and
        ``/scene`` messages per step; ``policy_iteration`` records whose policy ran.
        """
        x = np.asarray(rollout.x, dtype=np.float64)
        u = np.asarray(rollout.u, dtype=np.float64)
        t = np.asarray(rollout.t, dtype=np.float64)
        if x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0] + 1 or t.shape != (x.shape[0],):
            raise ValueError(f"rollout shapes x {x.shape}, u {u.shape}, t {t.shape} are not (T+1,n), (T,m), (T+1,)")
        steps = u.shape[0]
        if cost is not None:
            cost = np.asarray(cost, dtype=np.float64).reshape(-1)
            if cost.shape != (steps + 1,):
                raise ValueError(f"cost has shape {cost.shape}, expected ({steps + 1},)")
        extras = {k: np.asarray(v) for k, v in rollout.extras.items()}
        for key, value in extras.items():
            if value.shape[:1] != (steps,):
                raise ValueError(f"extras[{key!r}] has {value.shape[:1]} entries, expected {steps}")
        if scene is not None and (scene.steps != steps + 1 or np.shape(scene.plate_tilt)[0] != steps + 1):
            raise ValueError(f"scene poses do not match the rollout's {steps + 1} states")
        with interrupts_held():   # a Ctrl-C lands between rollouts: each one is stored whole or not at all
            index = self._rollouts
            self._rollouts += 1
            times = self._times(t)
            for s in range(steps + 1):
                last = s == steps
                msg = {"iteration": self.iteration, "rollout": index, "episode": episode, "kind": kind,
                       "step": s, "t": t[s], "x": x[s], "u": None if last else u[s],
                       "status": rollout.status if last else _STATUS_OK}
                if cost is not None:
                    msg["cost"] = cost[s]
                if not last and extras:
                    msg["extras"] = {k: v[s] for k, v in extras.items()}
                msg.update(_flat("x", x[s]))
                if not last:
                    msg.update(_flat("u", u[s]))
                time = int(times[s])
                self.write("/rollout/step", S.ROLLOUT_STEP, msg, time)
                if scene is not None:
                    for transform in frame_transforms(scene, s, time):
                        self.write("/tf", S.FRAME_TRANSFORM, transform, time)
                    self.write("/scene", S.SCENE_UPDATE, scene_update(scene, s, time), time)
            summary = {"iteration": self.iteration, "rollout": index, "episode": episode, "kind": kind,
                       "status": rollout.status, "message": rollout.message, "steps": steps,
                       "state_dim": x.shape[1], "control_dim": u.shape[1], "final_state": x[-1],
                       "total_cost": None if cost is None else float(np.sum(cost)),
                       "policy_iteration": policy_iteration}
            self.write("/rollout/summary", S.ROLLOUT_SUMMARY, summary, int(times[-1]))
            self._next_time = int(times[-1]) + ROLLOUT_GAP_NS
            if self.flush_each_rollout:
                self._writer.flush()

    def write_prediction(self, mean: np.ndarray, cov: np.ndarray, episode: int = 0,
                         t: np.ndarray | None = None, overlay: bool = False) -> None:
        """Write ``/prediction`` per step: mean, std (sqrt of the diagonal clipped at 0), cov row-major.

        With times ``t`` (T+1,) the messages are logged like rollout steps; ``overlay``:
        on the time axis of the next rollout (the prediction of that rollout).
        """
        mean = np.asarray(mean, dtype=np.float64)
        cov = np.asarray(cov, dtype=np.float64)
        if mean.ndim != 2 or cov.shape != mean.shape + mean.shape[1:]:
            raise ValueError(f"prediction shapes mean {mean.shape}, cov {cov.shape} are not (T+1,n), (T+1,n,n)")
        times = None
        if t is not None:
            t = np.asarray(t, dtype=np.float64)
            if t.shape != mean.shape[:1]:
                raise ValueError(f"t has shape {t.shape}, expected {mean.shape[:1]}")
            times = self._times(t)
        std = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))
        for s in range(mean.shape[0]):
            msg = {"iteration": self.iteration, "episode": episode, "step": s,
                   "t": None if t is None else t[s], "mean": mean[s], "std": std[s],
                   "cov": cov[s].reshape(-1), **_flat("mean", mean[s]), **_flat("std", std[s])}
            self.write("/prediction", S.PREDICTION, msg, None if times is None else int(times[s]))
        if times is not None:
            self._next_time = int(times[0]) if overlay else int(times[-1]) + ROLLOUT_GAP_NS

    def write_ilqr_trace(self, trace: list[dict]) -> None:
        """Write one ``/ilqr/iteration`` message per entry of an iLQR trace."""
        for entry in trace:
            self.write("/ilqr/iteration", S.ILQR_ITERATION, dict(entry))

    def write_ilqr_trajectory(self, x: np.ndarray, u: np.ndarray, k: np.ndarray, K: np.ndarray,
                              name: str = "plan") -> None:
        """Write one ``/ilqr/trajectory`` message: x (T+1,n), u (T,m), k (T,m), K (T,m,n)."""
        x, u, k, K = (np.asarray(a, dtype=np.float64) for a in (x, u, k, K))
        if (x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0] + 1 or k.shape != u.shape
                or K.shape != u.shape + x.shape[1:]):
            raise ValueError(f"trajectory shapes x {x.shape}, u {u.shape}, k {k.shape}, K {K.shape} "
                             "are not (T+1,n), (T,m), (T,m), (T,m,n)")
        self.write("/ilqr/trajectory", S.ILQR_TRAJECTORY,
                   {"iteration": self.iteration, "name": name, "x": x, "u": u, "k": k, "K": K})

    def write_policy(self, policy: dict) -> None:
        """Write the ``/policy`` message ``{"kind", "params", ...}``."""
        _require(policy, ("kind", "params"), "policy")
        self.write("/policy", S.POLICY, policy)

    def write_gp_snapshot(self, snapshot: dict) -> None:
        """Write the ``/gp`` message (at least kind, n_data, log_hyp, nlml)."""
        _require(snapshot, ("kind", "n_data", "log_hyp", "nlml"), "GP snapshot")
        self.write("/gp", S.GP_SNAPSHOT, snapshot)

    def write_summary(self, summary: dict) -> None:
        """Write the ``/iteration/summary`` message, with ``nonfinite_stored_as_null``: the
        NaN/inf values of this file stored as null so far, per topic."""
        _require(summary, ("iteration", "success", "real_rollouts", "policy_search_s", "final_state",
                           "final_cost"), "iteration summary")
        self.write("/iteration/summary", S.ITERATION_SUMMARY,
                   {**summary, "nonfinite_stored_as_null": dict(self.nonfinite)})


class RunWriter:
    """A run folder being written: ``meta.mcap`` plus one MCAP file per finished iteration."""

    def __init__(self, run_dir: Path, spec: dict, seed: int, observer: Observer | None = None):
        self.run_dir = run_dir
        self.spec = spec
        self.seed = seed
        self.observer = observer
        #: ``(file, rollouts kept)`` of the killed rollout files :meth:`open` finished
        self.finished_rollout_files: list[tuple[Path, int]] = []

    @classmethod
    def create(cls, runs_dir: Path, spec: dict, seed: int, name: str | None = None,
               observer: Observer | None = None) -> RunWriter:
        """Make a new run folder under ``runs_dir`` (a suffix avoids clashes) and write ``meta.mcap``."""
        runs_dir = Path(runs_dir)
        created = datetime.now().astimezone()
        base = name or f"{spec.get('name', 'run')}-s{seed}-{created:%Y%m%d-%H%M%S}"
        if Path(base).name != base or base in (".", ".."):
            raise StoreError(f"run name {base!r} must be a plain folder name")
        runs_dir.mkdir(parents=True, exist_ok=True)
        run_dir, suffix = runs_dir / base, 0
        while True:
            try:
                run_dir.mkdir()
                break
            except FileExistsError:
                suffix += 1
                run_dir = runs_dir / f"{base}-{suffix}"
        try:
            with _atomic_file(run_dir / META_FILE) as stream:
                writer = _start_writer(stream)
                writer.add_metadata("spec", {"json": encode(spec).decode()})
                writer.add_metadata("run", run_info(seed, run_dir.name, created))
                writer.finish()
        except BaseException:
            with suppress(OSError):
                run_dir.rmdir()   # empty again: _atomic_file removed the unfinished meta.mcap.tmp
            raise
        return cls.open(run_dir, observer)

    @classmethod
    def open(cls, run_dir: Path, observer: Observer | None = None) -> RunWriter:
        """Reopen an existing run (for ``--resume``): removes leftover ``*.tmp`` files and
        finishes the ``rollouts_XXX.mcap`` files of killed ``pirem rollout`` processes
        (:func:`finish_killed_rollouts`); ``observer`` sees every message written (the live view)."""
        run_dir = Path(run_dir)
        meta = RunReader(run_dir).metadata()
        if "spec" not in meta or "seed" not in meta.get("run", {}):
            raise StoreError(f"{run_dir / META_FILE} lacks the spec or run metadata")
        for tmp in run_dir.glob("*" + TMP_SUFFIX):
            tmp.unlink(missing_ok=True)
        writer = cls(run_dir, meta["spec"], meta["run"]["seed"], observer)
        writer.finished_rollout_files = finish_killed_rollouts(run_dir)
        return writer

    def finished_iterations(self) -> list[int]:
        """Sorted indices of the intact iteration files."""
        return RunReader(self.run_dir).iterations()

    def set_aside_damaged(self) -> list[tuple[Path, Path, str]]:
        """Before ``--resume``: rename each damaged iteration file to ``<name>.damaged``
        and every later iteration file (which was learned from it) to ``<name>.superseded``,
        so those iterations are redone; nothing is deleted.  Returns ``(old, new, reason)``."""
        reader = RunReader(self.run_dir)
        damaged = {p for p in reader.damaged_files() if ITER_RE.match(p.name)}
        if not damaged:
            return []
        first = min(int(ITER_RE.match(p.name).group(1)) for p in damaged)
        moved = []
        for k, path in indexed_files(self.run_dir, ITER_RE).items():
            if k < first:
                continue
            reason = "damaged" if path in damaged else "superseded"
            new = path.with_name(f"{path.name}.{reason}")
            os.replace(path, new)
            moved.append((path, new, reason))
        return moved

    @contextmanager
    def _data_file(self, path: Path, iteration: int | None, index: int) -> Iterator[IterationWriter]:
        with _atomic_file(path) as stream:
            writer = IterationWriter(stream, iteration, index * FILE_SPAN_NS, self.observer)
            try:
                yield writer
            except BaseException:
                writer.close(finish=False)
                raise
            writer.close()

    @contextmanager
    def iteration(self, k: int, overwrite: bool = False) -> Iterator[IterationWriter]:
        """Writer of ``iter_k.mcap``; the file appears only when the block exits cleanly."""
        if k < 0:
            raise ValueError(f"iteration index must be >= 0, got {k}")
        path = self.run_dir / iter_file_name(k)
        if path.exists() and not overwrite:
            raise StoreError(f"{path} already exists")
        with self._data_file(path, k, k) as writer:
            yield writer

    def next_rollouts_index(self) -> int:
        """Index of the next free ``rollouts_XXX.mcap`` (also counting unfinished ``.tmp`` files)."""
        taken = set(indexed_files(self.run_dir, ROLLOUTS_RE))
        taken |= {int(m.group(1)) for p in self.run_dir.glob("rollouts_*.mcap" + TMP_SUFFIX)
                  if (m := ROLLOUTS_RE.match(p.name[: -len(TMP_SUFFIX)]))}
        return max(taken, default=-1) + 1

    @contextmanager
    def extra_rollouts(self, index: int | None = None) -> Iterator[IterationWriter]:
        """Writer of ``rollouts_<index>.mcap`` (default: the next free one), the re-executions
        of a stored policy.  The file is written in place under an exclusive ``flock`` and
        flushed after every rollout, so a process killed even by SIGKILL leaves every finished
        rollout readable (:func:`finish_killed_rollouts` completes the file); Ctrl-C, SIGTERM
        or an error inside the block finishes the file with the rollouts written so far."""
        index = self.next_rollouts_index() if index is None else index
        path = self.run_dir / rollouts_file_name(index)
        try:
            stream = open(path, "xb")
        except FileExistsError:
            raise StoreError(f"{path} already exists") from None
        with stream:
            fcntl.flock(stream.fileno(), fcntl.LOCK_EX)
            writer = IterationWriter(stream, None, index * FILE_SPAN_NS, self.observer, flush_each_rollout=True)
            try:
                yield writer
            finally:
                writer.close()
                stream.flush()
                os.fsync(stream.fileno())


def finish_killed_rollouts(run_dir: Path) -> list[tuple[Path, int]]:
    """Complete every ``rollouts_XXX.mcap`` left unfinished by a killed writer (no summary
    section, no writer holding its ``flock``): its whole rollouts are written again into a
    finished file of the same name, the steps of a rollout cut off by the kill are dropped;
    a file without a whole rollout is removed.  Returns ``(file, rollouts kept)``."""
    done = []
    for path in indexed_files(Path(run_dir), ROLLOUTS_RE).values():
        if damage_of(path) is None:
            continue
        with open(path, "rb") as held:
            try:
                fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue          # a live `pirem rollout` is writing it
            records = read_records(path, None)
            summaries = [m.log_time for _, ch, m in records if ch.topic == "/rollout/summary"]
            if not summaries:
                path.unlink()
                done.append((path, 0))
                continue
            kept = [r for r in records if r[2].log_time <= max(summaries)]
            with _atomic_file(path) as stream:
                _copy_records(stream, kept)
        done.append((path, len(summaries)))
    return done


def _copy_records(stream: IO[bytes], records: list[tuple]) -> None:
    """Write ``(schema, channel, message)`` records as a finished MCAP file (same topics,
    schemas, times and sequence numbers)."""
    writer = _start_writer(stream)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    for schema, channel, message in records:
        if channel.id not in channel_ids:
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                              schema_ids[schema.id], channel.metadata)
        writer.add_message(channel_ids[channel.id], log_time=message.log_time, data=message.data,
                           publish_time=message.publish_time, sequence=message.sequence)
    writer.finish()
