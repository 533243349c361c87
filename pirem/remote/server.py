"""The served plant: any :class:`~pirem.systems.Plant` behind the plant protocol.

:class:`PlantService` is the protocol's state machine around one plant (no networking):
``handle(verb, payload, arrival)`` validates a request, enforces the token, the sequence
and the limits, steps the plant and returns the reply with the time it may be released.
:class:`PlantServer` carries it over Zenoh: queries are queued by Zenoh's callback and
answered in order by one thread, which sleeps until a paced reply's release time.

Pacing (``realtime``): the observation of step ``k`` is released at ``r_k``; the command of
step ``k`` is due by ``r_k + dt``.  A command in time is applied and the next observation is
released at ``r_k + dt``; a late one is not applied: the step runs with the held command
(``hold``: no change of the tilt for a rate command, the previous torque otherwise), is marked
``late`` and counted, and its observation is released at once.  The simulated world waits
for a late command (a real plant's would not).  A command later than
``silence_timeout_s`` ends the episode.  Unpaced, nothing is ever late.
"""
from __future__ import annotations

import hmac
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import zenoh

from ..network import is_loopback
from ..spec import BallPlateSystem, ExperimentSpec
from ..store.schemas import StoreError
from ..systems import Plant, control_limit
from ..systems import plant_protocol as pr

#: Bit generators a reset may name (numpy's).
BIT_GENERATORS = ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937")
#: A rate command whose integral is within this of zero is level [rad].
LEVEL_TOL = 1e-12


@dataclass(frozen=True)
class Limits:
    """What the plant enforces whatever the client sends: the command box ``|u| <= u_max``
    and, for a rate command (the plate's change of tilt per step), the box ``|tilt| <= tilt_max``
    on the commanded tilt it integrates to (``None``: the command is no rate)."""

    u_max: np.ndarray
    tilt_max: np.ndarray | None = None
    tilt_dims: slice | None = None

    @property
    def rate_control(self) -> bool:
        return self.tilt_max is not None


def limits_for(spec: ExperimentSpec, tilt_max_deg: float) -> Limits:
    """The served limits of ``spec``: its control box (``systems.control_limit``: the tilt-rate
    limit times ``dt`` for the plate) and, for the plate, ``|tilt| <= tilt_max_deg`` per axis."""
    u_max = control_limit(spec)
    if isinstance(spec.system, BallPlateSystem):
        d = spec.system.dims
        return Limits(u_max, np.full(d, np.deg2rad(tilt_max_deg)), slice(2 * d, 3 * d))
    return Limits(u_max)


def clip_command(u: np.ndarray, command: np.ndarray | None, limits: Limits) -> np.ndarray:
    """``u`` clipped to the command box and, for a rate command, so that the commanded tilt
    ``command + u`` stays within ``tilt_max``."""
    v = np.clip(u, -limits.u_max, limits.u_max)
    if limits.rate_control:
        v = np.clip(v, -limits.tilt_max - command, limits.tilt_max - command)
    return v


def levelling_controls(command: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """The rate commands ``(S, m)`` that bring a commanded tilt to zero at the rate limit."""
    steps = int(np.max(np.ceil(np.abs(command) / u_max - 1e-12))) if np.any(np.abs(command) > LEVEL_TOL) else 0
    out, c = [], command.copy()
    for _ in range(steps):
        du = np.clip(-c, -u_max, u_max)
        out.append(du)
        c = c + du
    return np.asarray(out, dtype=float).reshape(steps, command.size)


def endpoint_is_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint ``proto/host:port`` binds a loopback address only."""
    return is_loopback(endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]"))


def generator_from(request: pr.ResetRequest) -> np.random.Generator:
    """The generator a reset asks for: the sent bit generator state, a seed, or fresh entropy."""
    if request.rng is None:
        return np.random.default_rng(request.seed)
    name = request.rng.get("bit_generator")
    if name not in BIT_GENERATORS:
        raise ValueError(f"rng.bit_generator must be one of {', '.join(BIT_GENERATORS)} (got {name!r})")
    bit_generator = getattr(np.random, name)()
    bit_generator.state = request.rng
    return np.random.Generator(bit_generator)


@dataclass
class Reply:
    """A reply: its payload, whether it is an error reply, and when it may be sent."""

    payload: bytes
    error: bool = False
    release_at: float = 0.0


@dataclass
class Episode:
    """The running episode: its index, the next step, the release time of the last observation,
    the commanded tilt (rate commands: from the measured tilt at the reset, integrated, or the
    plant's ``info["command"]`` where it reports one) and the last applied control."""

    index: int
    step: int
    started: float
    released: float
    command: np.ndarray | None
    previous: np.ndarray
    ended: str = ""
    late: int = 0
    clipped: int = 0


@dataclass
class PlantService:
    """The protocol around ``plant`` (see the module docstring); ``clock`` is monotonic seconds."""

    plant: Plant
    system: str
    limits: Limits
    realtime: bool = True
    token: str = ""
    silence_timeout_s: float = 1.0
    on_episode_end: Callable[[dict[str, Any]], None] | None = None
    clock: Callable[[], float] = time.monotonic
    counts: pr.Counts = field(default_factory=pr.Counts)
    episode: Episode | None = None

    def info(self) -> pr.PlantInfo:
        lim = self.limits
        return pr.PlantInfo(system=self.system, state_dim=self.plant.state_dim, control_dim=self.plant.control_dim,
                            dt=self.plant.dt, realtime=self.realtime, u_max=lim.u_max.tolist(),
                            tilt_max=None if lim.tilt_max is None else lim.tilt_max.tolist(),
                            hold="zero" if lim.rate_control else "previous",
                            silence_timeout_s=self.silence_timeout_s, counts=self.counts.model_copy())

    def handle(self, verb: str, payload: bytes, arrival: float) -> Reply:
        """The reply to one request; a rejected request is counted and answered with an error."""
        model = pr.REQUESTS.get(verb)
        if model is None:
            return self.reject("malformed", f"unknown request {verb!r}; known: {', '.join(pr.VERBS)}")
        try:
            request = pr.decode(model, payload)
        except pr.MalformedMessage as err:
            return self.reject("malformed", f"{verb}: {err}")
        if self.token and not hmac.compare_digest(request.token.encode(), self.token.encode()):
            return self.reject("token", f"{verb}: wrong or missing token")
        if verb == "info":
            return Reply(pr.encode(self.info()))
        if verb == "reset":
            return self._reset(request)
        if verb == "stop":
            return self._stop()
        return self._step(request, arrival)

    def close(self) -> None:
        """End the running episode (reported) and close the plant."""
        self._end_episode("server closed")
        self.plant.close()

    # ------------------------------------------------------------ requests
    def reject(self, code: str, message: str) -> Reply:
        """An error reply with ``code``, counted as rejected."""
        self.counts.rejected += 1
        return Reply(pr.encode(pr.ErrorReply(code=code, message=message)), error=True)

    def _observation(self, ep: Episode, x: np.ndarray, stamp: float, **fields: Any) -> pr.Observation:
        return pr.Observation(episode=ep.index, step=ep.step, t=ep.step * self.plant.dt, stamp_s=stamp - ep.started,
                              x=pr.plain(np.asarray(x, dtype=float)), **fields)

    def _reset(self, request: pr.ResetRequest) -> Reply:
        try:
            rng = generator_from(request)
        except (ValueError, TypeError, KeyError) as err:
            return self.reject("range", f"reset: {err}")
        self._end_episode("ran until the next reset")
        x = np.asarray(self.plant.reset(rng), dtype=float)
        now = self.clock()
        lim = self.limits
        command = x[lim.tilt_dims].copy() if lim.rate_control else None
        self.episode = ep = Episode(self.counts.episodes, 0, now, now, command, np.zeros(self.plant.control_dim))
        self.counts.episodes += 1
        return Reply(pr.encode(self._observation(ep, x, now)), release_at=now)

    def _step(self, request: pr.StepRequest, arrival: float) -> Reply:
        ep, dt = self.episode, self.plant.dt
        if ep is None:
            return self.reject("no_episode", "step: no episode is running; send reset first")
        if ep.ended:
            return self.reject("ended", f"step: episode {ep.index} has ended ({ep.ended}); send reset")
        if (request.episode, request.step) != (ep.index, ep.step):
            return self.reject("sequence", f"step: expected episode {ep.index} step {ep.step}, got episode "
                                f"{request.episode} step {request.step}")
        if len(request.u) != self.plant.control_dim:
            return self.reject("range", f"step: u needs {self.plant.control_dim} values, got {len(request.u)}")
        deadline = ep.released + dt
        late = self.realtime and arrival > deadline
        if late and arrival - ep.released > self.silence_timeout_s:
            ep.ended = f"no command for {arrival - ep.released:.3f} s (silence timeout {self.silence_timeout_s} s)"
            return self.reject("ended", f"step: episode {ep.index} has ended ({ep.ended}); send reset")
        sent = np.asarray(request.u, dtype=float)
        if late:
            applied = np.zeros_like(sent) if self.limits.rate_control else ep.previous.copy()
            clipped = False
        else:
            applied = clip_command(sent, ep.command, self.limits)
            clipped = bool(np.any(applied != sent))
        x, info = self._apply(ep, applied)
        ep.late += late
        ep.clipped += clipped
        self.counts.late += late
        self.counts.clipped += clipped
        now = self.clock()
        release = now if late or not self.realtime else deadline
        if self.realtime and now > deadline and not late:
            self.counts.overruns += 1
            release = now
        ep.released = release
        status = str(info.get("status", "ok"))
        if status != "ok" or not np.all(np.isfinite(x)):
            ep.ended = f"plant reported {status!r} at step {ep.step - 1}"
        extras = {k: pr.plain(v) for k, v in info.items() if k not in ("status", "message")}
        obs = self._observation(ep, x, release, status=status, message=str(info.get("message", "")), late=late,
                                clipped=clipped, applied=applied.tolist(), info=extras)
        return Reply(pr.encode(obs), release_at=release)

    def _apply(self, ep: Episode, applied: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        x, info = self.plant.step(applied)
        ep.step += 1
        ep.previous = applied
        if ep.command is not None:       # the plant's own commanded tilt where it reports one
            reported = info.get("command")
            ep.command = (ep.command + applied if reported is None
                          else np.asarray(reported, dtype=float)[: self.plant.control_dim].copy())
        self.counts.steps += 1
        return np.asarray(x, dtype=float), info

    def _stop(self) -> Reply:
        """Level the commanded tilt at the rate limit (paced), or hold zero torque, and end the episode."""
        ep = self.episode
        if ep is None or ep.ended:
            idle = pr.Observation(episode=-1 if ep is None else ep.index, step=0 if ep is None else ep.step,
                                  t=0.0, stamp_s=0.0, x=[None] * self.plant.state_dim, status="stopped",
                                  message="no episode was running")
            return Reply(pr.encode(idle))
        if ep.command is not None:
            controls = levelling_controls(ep.command, self.limits.u_max)
        else:
            controls = np.zeros((1, self.plant.control_dim))
        x, info, released = np.full(self.plant.state_dim, np.nan), {}, ep.released
        for u in controls:
            if self.realtime:
                time.sleep(max(0.0, released + self.plant.dt - self.clock()))
            x, info = self._apply(ep, u)
            released = self.clock()
            if info.get("status", "ok") != "ok":
                break
        ep.released = released
        ep.ended = (f"stopped by request: levelled in {len(controls)} steps at the rate limit"
                    if ep.command is not None else "stopped by request: one step of zero torque")
        extras = {k: pr.plain(v) for k, v in info.items() if k not in ("status", "message")}
        obs = self._observation(ep, x, released, status="stopped", message=ep.ended,
                                applied=None if not len(controls) else controls[-1].tolist(), info=extras)
        return Reply(pr.encode(obs), release_at=released)

    def _end_episode(self, why: str) -> None:
        ep = self.episode
        if ep is None:
            return
        if self.on_episode_end is not None:
            self.on_episode_end({"episode": ep.index, "steps": ep.step, "late": ep.late, "clipped": ep.clipped,
                                 "ended": ep.ended or why})
        self.episode = None


class PlantServer:
    """``service`` served over Zenoh at ``listen`` (``tcp/HOST:PORT``), answered in order by one thread.

    ``record(verb, request, reply, error)`` is called with every handled request and its reply
    (``pirem.store.plant_log.PlantLog.record``).  A bind other than loopback needs the service
    to have a token.  ``start()`` opens the session and returns; ``stop()`` (or leaving the
    ``with`` block) closes it and the service.
    """

    def __init__(self, service: PlantService, listen: str,
                 record: Callable[[str, bytes, bytes, bool], None] | None = None):
        if not endpoint_is_loopback(listen) and not service.token:
            raise ValueError(f"listening on {listen} (not loopback) needs a token (--token)")
        self.service = service
        self.listen = listen
        self.record = record
        #: why the serving thread ended early (a log that could not be written), else None
        self.failure: Exception | None = None
        self._queue: queue.Queue = queue.Queue()
        self._session = None
        self._thread: threading.Thread | None = None

    def start(self) -> "PlantServer":
        self._session = zenoh.open(pr.zenoh_config(listen=self.listen))
        self._queryable = self._session.declare_queryable(
            f"{pr.KEY_PREFIX}/*", lambda query: self._queue.put((query, self.service.clock())))
        self._thread = threading.Thread(target=self._serve, name="pirem-plant", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            query, arrival = item
            verb = str(query.key_expr).rsplit("/", 1)[-1]
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = self.service.handle(verb, payload, arrival)
            except Exception as err:  # a plant that raises: answered, counted, the server keeps serving
                reply = self.service._reject("plant", f"{verb}: the plant raised {type(err).__name__}: {err}")
            wait = reply.release_at - self.service.clock()
            if wait > 0:
                time.sleep(wait)
            if reply.error:
                query.reply_err(reply.payload)
            else:
                query.reply(query.key_expr, reply.payload)
            query.drop()
            if self.record is not None:
                try:
                    self.record(verb, payload, reply.payload, reply.error)
                except (StoreError, OSError) as err:  # the log cannot be written: stop serving, say why
                    self.failure = err
                    return

    def wait(self) -> None:
        """Block until the serving thread ends (``stop`` from another thread, or Ctrl-C)."""
        while self._thread is not None and self._thread.is_alive():
            self._thread.join(0.2)

    def stop(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if self._session is not None:
            self._queryable.undeclare()
            self._session.close()
            self._session = None
        self.service.close()

    def __enter__(self) -> "PlantServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
