"""Reading run folders and single MCAP files written by :mod:`pirem.store.writer`.

A damaged data file (truncated, or a chunk whose CRC does not match) is read up to the
damage: every intact chunk before it is decoded.  Such a file does not count as a
finished iteration (:meth:`RunReader.iterations`); :meth:`RunReader.damaged_files`
names it and says how many messages were recovered.
"""
from __future__ import annotations

import json
import re
import struct
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import McapReader, NonSeekingReader, make_reader

from ..systems import Rollout
from .schemas import StoreError

META_FILE = "meta.mcap"
TMP_SUFFIX = ".tmp"
ITER_RE = re.compile(r"^iter_(\d+)\.mcap$")
ROLLOUTS_RE = re.compile(r"^rollouts_(\d+)\.mcap$")


def iter_file_name(k: int) -> str:
    """File name of iteration ``k``: ``iter_000.mcap``."""
    return f"iter_{k:03d}.mcap"


def rollouts_file_name(k: int) -> str:
    """File name of the ``k``-th set of extra rollouts: ``rollouts_000.mcap``."""
    return f"rollouts_{k:03d}.mcap"


def indexed_files(run_dir: Path, pattern: re.Pattern) -> dict[int, Path]:
    """Complete files of ``run_dir`` whose name matches ``pattern``, by index."""
    found = {}
    for path in run_dir.iterdir():
        match = pattern.match(path.name)
        if match and path.is_file():
            found[int(match.group(1))] = path
    return dict(sorted(found.items()))


def has_unfinished_meta(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a ``meta.mcap.tmp`` and no ``meta.mcap``: a run folder whose
    creation never finished (killed, or the disk filled, while ``meta.mcap`` was written)."""
    return (run_dir / (META_FILE + TMP_SUFFIX)).is_file() and not (run_dir / META_FILE).is_file()


def unfinished_meta_message(run_dir: Path) -> str:
    """What a folder of :func:`has_unfinished_meta` is and how to recover."""
    data = sorted(p.name for p in run_dir.iterdir() if ITER_RE.match(p.name) or ROLLOUTS_RE.match(p.name))
    held = f"it holds {', '.join(data[:3])}{' ...' if len(data) > 3 else ''}" if data else "it holds no iteration"
    return (f"{run_dir}: {META_FILE} was never finished (only {META_FILE}{TMP_SUFFIX}: the run was killed or the disk "
            f"filled while it was created); {held}; delete the folder and train the run anew")


#: What decoding a damaged MCAP file can raise (record framing, CRC, zstd, JSON of a cut record).
DECODE_ERRORS = (McapError, zstandard.ZstdError, struct.error, EOFError, ValueError)


def _iteration_of(path: Path) -> int | None:
    """Iteration index of an ``iter_XXX.mcap`` path, else None."""
    match = ITER_RE.match(path.name)
    return int(match.group(1)) if match else None


@dataclass
class Message:
    """One decoded message and where it came from."""

    topic: str
    schema_name: str
    data: dict[str, Any]
    log_time_ns: int
    file: Path
    iteration: int | None


def _float_array(values: list) -> np.ndarray:
    """Nested lists with ``None`` for non-finite values -> float64 array (None -> NaN)."""
    return np.asarray(values, dtype=np.float64)


def _stack(values: list) -> np.ndarray:
    """Stack per-step JSON values; numbers with nulls become float64 with NaN."""
    arr = np.asarray(values)
    if arr.dtype == object:
        try:
            return _float_array(values)
        except (TypeError, ValueError):
            return arr
    return arr


class RunReader:
    """Read a run folder (``meta.mcap``, ``iter_*.mcap``, ``rollouts_*.mcap``) or one MCAP file.

    Only complete files count: leftover ``*.mcap.tmp`` files are ignored.
    """

    def __init__(self, path: Path | str):
        self.path = Path(path)
        if self.path.is_dir():
            if not (self.path / META_FILE).is_file():
                raise StoreError(unfinished_meta_message(self.path) if has_unfinished_meta(self.path)
                                 else f"{self.path} is not a pirem run folder (no {META_FILE})")
        elif not self.path.is_file():
            raise StoreError(f"{self.path}: no such run folder or MCAP file")
        elif self.path.suffix != ".mcap":
            raise StoreError(f"{self.path} is not an MCAP file (expected a .mcap suffix)")
        else:
            with open(self.path, "rb") as stream:
                if (problem := _magic_problem(stream)) is not None:
                    raise StoreError(f"{self.path}: {problem}")

    def files(self) -> list[Path]:
        """The data files, intact or damaged: meta first, then ``iter_*`` and ``rollouts_*`` by index."""
        if self.path.is_file():
            return [self.path]
        return ([self.path / META_FILE] + list(indexed_files(self.path, ITER_RE).values())
                + list(indexed_files(self.path, ROLLOUTS_RE).values()))

    @cached_property
    def _damage(self) -> dict[Path, str]:
        return {path: reason for path in self.files() if (reason := damage_of(path)) is not None}

    def damaged_files(self) -> dict[Path, str]:
        """Damaged data files and what is wrong with them (empty for an intact run)."""
        return {path: f"{reason}; {sum(1 for _ in read_records(path, None))} messages before the damage were read"
                for path, reason in self._damage.items()}

    def iterations(self) -> list[int]:
        """Indices of the intact (finished) iteration files."""
        return [k for path in self.files() if (k := _iteration_of(path)) is not None and path not in self._damage]

    def metadata(self) -> dict[str, dict]:
        """``{"spec": {...}, "run": {...}}`` from ``meta.mcap`` (empty for a single data file).

        A metadata record holding only a ``"json"`` key is returned parsed.
        """
        if self.path.is_file() and self.path.name != META_FILE:
            return {}
        meta_path = self.path if self.path.is_file() else self.path / META_FILE
        out: dict[str, dict] = {}
        try:
            with _open_mcap(meta_path) as reader:
                for record in reader.iter_metadata():
                    out[record.name] = (json.loads(record.metadata["json"])
                                        if set(record.metadata) == {"json"} else dict(record.metadata))
        except StoreError as exc:
            raise StoreError(f"{exc}; the run's spec and seed are lost, so it cannot be continued: "
                             "train it anew") from None
        if "seed" in out.get("run", {}):
            out["run"]["seed"] = int(out["run"]["seed"])
        return out

    def _selected_files(self, iteration: int | None, damaged: bool) -> list[Path]:
        return [f for f in self.files() if (iteration is None or _iteration_of(f) == iteration)
                and (damaged or f not in self._damage)]

    def messages(self, topic: str | None = None, iteration: int | None = None,
                 damaged: bool = True) -> Iterator[Message]:
        """Decoded messages, file by file in :meth:`files` order, by log time within a file;
        with ``damaged``, also those read from damaged files up to the damage."""
        for path in self._selected_files(iteration, damaged):
            file_iteration = _iteration_of(path)
            for schema, channel, message in read_records(path, topic):
                try:
                    data = json.loads(message.data)
                except ValueError as exc:
                    raise StoreError(f"{path}: message on {channel.topic} is not JSON: {exc}") from exc
                yield Message(channel.topic, schema.name if schema else "", data,
                              message.log_time, path, file_iteration)

    def channel_summary(self) -> list[dict]:
        """One row per channel and file: ``{"file", "topic", "schema", "count", "damaged"}``
        (a damaged file's counts are those of the messages read before the damage)."""
        rows = []
        for path in self.files():
            summary = None
            if path not in self._damage:
                with _open_mcap(path) as reader:
                    summary = reader.get_summary()
            if summary is None:
                counts: Counter = Counter()
                channels = {}
                for schema, channel, _ in read_records(path, None):
                    counts[channel.id] += 1
                    channels[channel.id] = (channel, schema)
            else:
                stats = summary.statistics
                counts = Counter(stats.channel_message_counts if stats else {})
                channels = {cid: (ch, summary.schemas.get(ch.schema_id)) for cid, ch in summary.channels.items()}
            for cid, (channel, schema) in sorted(channels.items()):
                rows.append({"file": path, "topic": channel.topic, "schema": schema.name if schema else "",
                             "count": counts[cid], "damaged": path in self._damage})
        return rows

    def rollouts(self, iteration: int | None = None, kind: str | None = None, damaged: bool = True) -> list[dict]:
        """Rollouts reassembled from ``/rollout/step`` and ``/rollout/summary``, in file order.

        Each is ``{"iteration", "episode", "kind", "status", "message", "t", "x", "u",
        "cost", "extras", "policy_iteration", "file"}``; null values come back as NaN.
        ``damaged``: include the complete rollouts read from damaged files.
        """
        steps: dict[tuple[Path, int], list[dict]] = {}
        summaries = []
        for msg in self.messages(iteration=iteration, damaged=damaged):
            if msg.topic == "/rollout/step":
                steps.setdefault((msg.file, msg.data["rollout"]), []).append(msg.data)
            elif msg.topic == "/rollout/summary" and (kind is None or msg.data["kind"] == kind):
                summaries.append(msg)
        return [_assemble(msg, steps.get((msg.file, msg.data["rollout"]), [])) for msg in summaries]

    def summaries(self) -> list[dict]:
        """The ``/iteration/summary`` messages of the finished (intact) iterations, in order."""
        return [msg.data for msg in self.messages("/iteration/summary", damaged=False)]


def _assemble(summary: Message, steps: list[dict]) -> dict:
    """One rollout dict from its summary message and its step messages."""
    info = summary.data
    steps = sorted(steps, key=lambda s: s["step"])
    n_steps, n, m = info["steps"], info["state_dim"], info["control_dim"]
    if len(steps) != n_steps + 1:
        raise StoreError(f"{summary.file}: rollout {info['rollout']} has {len(steps)} step messages, "
                         f"expected {n_steps + 1}")
    extras_keys = list(dict.fromkeys(k for s in steps[:n_steps] for k in s.get("extras", {})))
    has_cost = any("cost" in s for s in steps)
    return {
        "iteration": summary.iteration,
        "episode": info["episode"],
        "kind": info["kind"],
        "status": info["status"],
        "message": info["message"],
        "t": _float_array([s["t"] for s in steps]),
        "x": _float_array([s["x"] for s in steps]).reshape(n_steps + 1, n),
        "u": _float_array([s["u"] for s in steps[:n_steps]]).reshape(n_steps, m),
        "cost": _float_array([s.get("cost") for s in steps]) if has_cost else None,
        "extras": {k: _stack([s["extras"].get(k) for s in steps[:n_steps]]) for k in extras_keys},
        "policy_iteration": info.get("policy_iteration"),
        "file": summary.file,
    }


@contextmanager
def _open_mcap(path: Path) -> Iterator[McapReader]:
    """An MCAP reader on ``path``; MCAP decoding errors become StoreError naming the file."""
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise StoreError(f"{path}: cannot open: {exc.strerror}") from exc
    with stream:
        try:
            yield make_reader(stream)
        except DECODE_ERRORS:
            raise StoreError(f"{path} is damaged (truncated or corrupt MCAP file)") from None


#: The first bytes of every MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _magic_problem(stream) -> str | None:
    """Why the stream does not start as an MCAP file (``"empty file"``, ``"not an MCAP file"``), or None."""
    head = stream.read(len(MCAP_MAGIC))
    stream.seek(0)
    if not head:
        return "empty file (0 bytes)"
    return None if head == MCAP_MAGIC else "not an MCAP file"


def damage_of(path: Path) -> str | None:
    """Why ``path`` is not a complete MCAP file with an index, or None if it is."""
    try:
        with open(path, "rb") as stream:
            if (problem := _magic_problem(stream)) is not None:
                return problem
            if make_reader(stream).get_summary() is None:
                return "truncated or corrupt MCAP file (no summary section)"
    except OSError as exc:
        raise StoreError(f"{path}: cannot open: {exc.strerror}") from exc
    except DECODE_ERRORS:
        return "truncated or corrupt MCAP file"
    return None


def read_records(path: Path, topic: str | None) -> list[tuple]:
    """``(schema, channel, message)`` of ``path`` by log time; a damaged file is read record
    by record (chunk CRCs checked) up to the first record that cannot be decoded."""
    try:
        with _open_mcap(path) as reader:
            return list(reader.iter_messages(topics=topic))
    except StoreError:
        if not path.is_file():
            raise
    records = []
    with open(path, "rb") as stream:
        if _magic_problem(stream) is not None:
            return []
        try:
            reader = NonSeekingReader(stream, validate_crcs=True)
            for record in reader.iter_messages(topics=topic, log_time_order=False):
                records.append(record)
        except DECODE_ERRORS:
            pass
    return sorted(records, key=lambda r: r[2].log_time)


def rollout_from_record(rec: dict) -> Rollout:
    """The :class:`~pirem.systems.Rollout` of a stored rollout record (``RunReader.rollouts``)."""
    return Rollout(x=np.asarray(rec["x"], float), u=np.asarray(rec["u"], float).reshape(len(rec["x"]) - 1, -1),
                   t=np.asarray(rec["t"], float), status=rec.get("status", "ok"), message=rec.get("message", ""),
                   extras={k: np.asarray(v) for k, v in (rec.get("extras") or {}).items()})
