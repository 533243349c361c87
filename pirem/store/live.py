"""Live view of a run: the messages the store writes, served to the Foxglove app while the run goes on.

A :class:`LiveView` is the Foxglove SDK's WebSocket server on its own SDK context.  It
is fed by the two callbacks a run already has: the store's observer
(:data:`pirem.store.writer.Observer`, every message of every written file, with the
same topic, log time and JSON bytes as in the file) and the loop's progress callback
(``/pirem/progress`` and a ``foxglove.Log`` line on ``/log`` per stage).  The 3D scene
and transforms go out as the SDK's typed ``foxglove.SceneUpdate`` / ``FrameTransform``
(protobuf), pirem's own messages as JSON with their JSON schemas.

A finished file is handed over at once; a publisher thread sends its messages at the
pace of their log times (real time, pauses capped at ``MAX_PAUSE_S``) and without
pauses while more than ``BACKLOG`` messages wait, so the view keeps up with the run.
Nothing here prints: failures to publish are counted per topic (:attr:`LiveView.failures`).
"""
from __future__ import annotations

import json
import queue
import threading
import time
from collections import Counter
from typing import Any

import foxglove
from foxglove import channels as fc
from foxglove import messages as fm

from ..network import is_loopback  # noqa: F401  (cli.live reads it here)
from . import schemas as S
from .writer import FILE_SPAN_NS

#: Default port of the Foxglove WebSocket protocol.
DEFAULT_PORT = 8765
#: Default bind address: this machine only.
DEFAULT_HOST = "127.0.0.1"
#: Longest pause between two published messages [s] (the gaps between rollouts and files).
MAX_PAUSE_S = 0.5
#: Waiting messages above which the publisher sends without pausing.
BACKLOG = 5000
PROGRESS_TOPIC = "/pirem/progress"
LOG_TOPIC = "/log"

#: JSON schema of the ``/pirem/progress`` messages (the loop's progress events).
PROGRESS_SCHEMA = {
    "title": "pirem.Progress",
    "description": "A stage of the learning loop: plan, rollout, evaluation or done (with the iteration summary)",
    "type": "object",
    "properties": {
        "stage": {"type": "string"},
        "iteration": {"type": "integer"},
        "max_iterations": {"type": "integer"},
        "success": {"type": ["boolean", "null"]},
        "real_rollouts": {"type": ["integer", "null"]},
        "final_cost": {"type": ["number", "null"]},
        "policy_search_s": {"type": ["number", "null"]},
    },
    "required": ["stage", "iteration"],
}

#: The topics a run writes, with their schemas: advertised from the start, so that a client
#: subscribes before the first message.
LIVE_TOPICS = {
    "/rollout/step": S.ROLLOUT_STEP, "/rollout/summary": S.ROLLOUT_SUMMARY, "/prediction": S.PREDICTION,
    "/gp": S.GP_SNAPSHOT, "/ilqr/iteration": S.ILQR_ITERATION, "/ilqr/trajectory": S.ILQR_TRAJECTORY,
    "/policy_search/iteration": "pirem.OptimizerIteration", "/policy": S.POLICY,
    "/iteration/summary": S.ITERATION_SUMMARY, "/scene": S.SCENE_UPDATE, "/tf": S.FRAME_TRANSFORM,
    PROGRESS_TOPIC: "pirem.Progress", LOG_TOPIC: "foxglove.Log",
}

_STOP = object()


def progress_message(event: dict[str, Any]) -> dict[str, Any]:
    """The ``/pirem/progress`` message of a progress event of :func:`pirem.algorithms.train`."""
    summary = event.get("summary") or {}
    return {"stage": event["stage"], "iteration": int(event["iteration"]),
            "max_iterations": event.get("max_iterations"), "success": summary.get("success"),
            "real_rollouts": summary.get("real_rollouts"), "final_cost": summary.get("final_cost"),
            "policy_search_s": summary.get("policy_search_s")}


def progress_line(event: dict[str, Any]) -> str:
    """One readable line of a progress event (the ``/log`` message)."""
    k, stage = event["iteration"], event["stage"]
    summary = event.get("summary")
    if stage == "done" and summary:
        return (f"iteration {k} done: success {summary['success']}, {summary['real_rollouts']} rollouts, "
                f"final cost {summary['final_cost']:.4g}, policy search {summary['policy_search_s']:.2f} s")
    return f"iteration {k}: {stage}"


def _typed_time(d: dict) -> fm.Timestamp:
    return fm.Timestamp(int(d["sec"]), int(d["nsec"]))


def _typed_pose(d: dict) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(**d["position"]), orientation=fm.Quaternion(**d["orientation"]))


def _typed_cube(d: dict) -> fm.CubePrimitive:
    return fm.CubePrimitive(pose=_typed_pose(d["pose"]), size=fm.Vector3(**d["size"]), color=fm.Color(**d["color"]))


def _typed_sphere(d: dict) -> fm.SpherePrimitive:
    return fm.SpherePrimitive(pose=_typed_pose(d["pose"]), size=fm.Vector3(**d["size"]), color=fm.Color(**d["color"]))


def _typed_cylinder(d: dict) -> fm.CylinderPrimitive:
    return fm.CylinderPrimitive(pose=_typed_pose(d["pose"]), size=fm.Vector3(**d["size"]),
                                bottom_scale=d["bottom_scale"], top_scale=d["top_scale"],
                                color=fm.Color(**d["color"]))


_DELETION_TYPES = {0: fm.SceneEntityDeletionType.MatchingId, 1: fm.SceneEntityDeletionType.All}


def _typed_entity(d: dict) -> fm.SceneEntity:
    other = [k for k in ("arrows", "lines", "triangles", "texts", "models") if d.get(k)]
    if other:
        raise ValueError(f"scene entity {d['id']!r} holds {', '.join(other)}, which pirem does not draw")
    return fm.SceneEntity(timestamp=_typed_time(d["timestamp"]), frame_id=d["frame_id"], id=d["id"],
                          lifetime=fm.Duration(int(d["lifetime"]["sec"]), int(d["lifetime"]["nsec"])),
                          frame_locked=d["frame_locked"],
                          metadata=[fm.KeyValuePair(key=kv["key"], value=kv["value"]) for kv in d["metadata"]],
                          cubes=[_typed_cube(c) for c in d["cubes"]],
                          spheres=[_typed_sphere(c) for c in d["spheres"]],
                          cylinders=[_typed_cylinder(c) for c in d["cylinders"]])


def typed_scene_update(d: dict) -> fm.SceneUpdate:
    """The SDK's ``foxglove.SceneUpdate`` of a scene dict as :func:`pirem.store.foxglove.scene_update`
    builds it (the primitives pirem draws: cubes, spheres, cylinders)."""
    deletions = [fm.SceneEntityDeletion(timestamp=_typed_time(x["timestamp"]),
                                        type=_DELETION_TYPES[int(x["type"])], id=x["id"])
                 for x in d["deletions"]]
    return fm.SceneUpdate(deletions=deletions, entities=[_typed_entity(e) for e in d["entities"]])


def typed_frame_transform(d: dict) -> fm.FrameTransform:
    """The SDK's ``foxglove.FrameTransform`` of a transform dict as
    :func:`pirem.store.foxglove.frame_transforms` builds it."""
    return fm.FrameTransform(timestamp=_typed_time(d["timestamp"]), parent_frame_id=d["parent_frame_id"],
                             child_frame_id=d["child_frame_id"], translation=fm.Vector3(**d["translation"]),
                             rotation=fm.Quaternion(**d["rotation"]))


class LiveView:
    """A Foxglove WebSocket server publishing one run (``observe`` and ``progress`` feed it).

    ``pace``: log-time seconds per wall-clock second (1: real time; 0: no pauses).
    Raises ``RuntimeError`` from the SDK when the server cannot bind ``host:port``.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "pirem",
                 pace: float = 1.0):
        self.host = host
        self.pace = float(pace)
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context)
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._queue: queue.Queue = queue.Queue()
        self._pending = 0
        self._closing = threading.Event()
        #: Messages that could not be published, per topic.
        self.failures: Counter = Counter()
        #: The first error per topic that failed.
        self.errors: dict[str, str] = {}
        self.published = 0
        for topic, schema_name in LIVE_TOPICS.items():
            self._channel(topic, schema_name)
        self._thread = threading.Thread(target=self._publish_loop, name="pirem-live", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The port the server listens on (the given one, or the free one picked for port 0)."""
        return self.server.port

    @property
    def url(self) -> str:
        """``ws://host:port`` to open in Foxglove."""
        return f"ws://{self.host}:{self.port}"

    def observe(self, topic: str, schema_name: str, message: dict, data: bytes, log_time_ns: int) -> None:
        """Store observer: queue a written message for publishing."""
        with self._lock:
            self._pending += 1
        self._queue.put((topic, schema_name, message, data, log_time_ns))

    def progress(self, event: dict[str, Any]) -> None:
        """Progress callback: publish the stage at once on ``/pirem/progress`` and ``/log``."""
        log_time = int(event["iteration"]) * FILE_SPAN_NS
        message = progress_message(event)
        self._send(PROGRESS_TOPIC, "pirem.Progress", message, S.encode(message), log_time)
        line = fm.Log(timestamp=fm.Timestamp(*divmod(log_time, 1_000_000_000)), level=fm.LogLevel.Info,
                      message=progress_line(event), name="pirem")
        self._send(LOG_TOPIC, "foxglove.Log", line, b"", log_time)

    def drain(self, timeout_s: float | None = None) -> bool:
        """Wait until every queued message is published; False if ``timeout_s`` ran out first."""
        end = None if timeout_s is None else time.monotonic() + timeout_s
        while self._pending:
            if end is not None and time.monotonic() > end:
                return False
            time.sleep(0.01)
        return True

    @property
    def pending(self) -> int:
        """Messages queued and not yet published."""
        return self._pending

    def close(self) -> None:
        """Stop publishing (messages still queued are dropped) and stop the server."""
        self._closing.set()
        self._queue.put(_STOP)
        self._thread.join(timeout=5.0)
        self.server.stop()

    def _channel(self, topic: str, schema_name: str):
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                if schema_name == S.SCENE_UPDATE:
                    channel = fc.SceneUpdateChannel(topic, context=self.context)
                elif schema_name == S.FRAME_TRANSFORM:
                    channel = fc.FrameTransformChannel(topic, context=self.context)
                elif schema_name == "foxglove.Log":
                    channel = fc.LogChannel(topic, context=self.context)
                else:
                    data = (json.dumps(PROGRESS_SCHEMA).encode() if topic == PROGRESS_TOPIC
                            else S.schema_bytes(schema_name))
                    channel = foxglove.Channel(topic, message_encoding=S.MESSAGE_ENCODING, context=self.context,
                                               schema=foxglove.Schema(name=schema_name, encoding=S.SCHEMA_ENCODING,
                                                                      data=data))
                self._channels[topic] = channel
            return channel

    def _send(self, topic: str, schema_name: str, message: Any, data: bytes, log_time_ns: int) -> None:
        try:
            channel = self._channel(topic, schema_name)
            if schema_name == S.SCENE_UPDATE:
                channel.log(typed_scene_update(message), log_time=log_time_ns)
            elif schema_name == S.FRAME_TRANSFORM:
                channel.log(typed_frame_transform(message), log_time=log_time_ns)
            elif schema_name == "foxglove.Log":
                channel.log(message, log_time=log_time_ns)
            else:
                channel.log(data, log_time=log_time_ns)
        except (ValueError, TypeError, KeyError, RuntimeError) as e:  # a message the SDK refuses
            with self._lock:
                self.failures[topic] += 1
                self.errors.setdefault(topic, f"{type(e).__name__}: {e}")
            return
        with self._lock:
            self.published += 1

    def _publish_loop(self) -> None:
        previous: int | None = None
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            topic, schema_name, message, data, log_time = item
            if self.pace > 0 and previous is not None and self._queue.qsize() < BACKLOG:
                pause = min(max(log_time - previous, 0) / 1e9 / self.pace, MAX_PAUSE_S)
                if pause > 0:
                    self._closing.wait(pause)
            previous = log_time
            if not self._closing.is_set():
                self._send(topic, schema_name, message, data, log_time)
            with self._lock:
                self._pending -= 1
