"""``RemotePlant``: the Plant protocol (``pirem.systems.base``) of a plant served over Zenoh.

``reset(rng)`` sends the generator's state, so the served plant draws what an embedded one
would; ``step(u)`` sends the command and returns the observation with the plant's record
plus the protocol's marks (``late``, ``clipped``, ``sent_control``, ``applied_control``,
``stamp_s``).  A plant that does not answer a step within ``reply_timeout_s`` ends the
episode (status ``plant_unreachable``; the steps measured so far are the rollout), as does
a step the plant rejects (``plant_rejected``); a reset that fails raises
:class:`RemotePlantError`.  :meth:`RemotePlant.admit` refuses a policy that cannot be
evaluated within the plant's period.
"""
from __future__ import annotations

import os
import time
from typing import Any, Callable

import numpy as np
import zenoh

from . import plant_protocol as pr

#: Environment variable holding the token when the spec gives none.
TOKEN_ENV = "PIREM_PLANT_TOKEN"
#: Policy evaluations and round trips :meth:`RemotePlant.admit` times.
ADMIT_EVALUATIONS = 20
ADMIT_ROUND_TRIPS = 5
#: Quantile of the timed policy evaluations that must fit the period with a round trip.
ADMIT_QUANTILE = 0.9


class RemotePlantError(RuntimeError):
    """A served plant that cannot be reached, speaks another protocol or refuses a request."""


class PolicyTooSlow(RemotePlantError):
    """A policy whose evaluation plus a round trip does not fit the plant's period."""


class RemotePlant:
    """A served plant at ``address`` (a Zenoh endpoint ``tcp/HOST:PORT``).

    Connecting asks the plant for its info (retried for ``connect_timeout_s``); ``expect``
    (``system``, ``state_dim``, ``control_dim``, ``dt``) must match what it serves.
    """

    def __init__(self, address: str, token: str = "", connect_timeout_s: float = 5.0, reply_timeout_s: float = 2.0,
                 reset_timeout_s: float = 60.0, expect: dict[str, Any] | None = None):
        self.address = address
        self.token = token or os.environ.get(TOKEN_ENV, "")
        self.reply_timeout_s = reply_timeout_s
        self.reset_timeout_s = reset_timeout_s
        self._session = zenoh.open(pr.zenoh_config(connect=address))
        self._episode: int | None = None
        self._step = 0
        self.info = self._connect(connect_timeout_s)
        for name, value in (expect or {}).items():
            served = getattr(self.info, name)
            if served != value:
                self.close()
                raise RemotePlantError(f"the plant at {address} serves {name} {served!r}, the spec needs {value!r}")

    def _connect(self, timeout_s: float) -> pr.PlantInfo:
        end = time.monotonic() + timeout_s
        while True:
            reply = self._request("info", pr.InfoRequest(token=self.token), min(1.0, timeout_s))
            if isinstance(reply, pr.ErrorReply):
                self.close()
                raise RemotePlantError(f"the plant at {self.address} refused the connection: {reply.message}")
            if reply is not None:
                info = pr.PlantInfo.model_validate_json(reply)
                if info.protocol != pr.PROTOCOL_VERSION:
                    self.close()
                    raise RemotePlantError(f"the plant at {self.address} speaks protocol {info.protocol}, "
                                           f"this client {pr.PROTOCOL_VERSION}")
                return info
            if time.monotonic() > end:
                self.close()
                raise RemotePlantError(f"no plant answers at {self.address} within {timeout_s} s "
                                       "(start one with: pirem plant serve SPEC --listen ADDRESS)")
            time.sleep(0.05)

    def _request(self, verb: str, message: pr.Message, timeout_s: float) -> bytes | pr.ErrorReply | None:
        """The reply payload, the plant's error reply, or None when nothing answered in time
        (Zenoh's own error reply on a timeout is no plant error: None too)."""
        for reply in self._session.get(pr.key(verb), payload=pr.encode(message), timeout=timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            try:
                return pr.decode(pr.ErrorReply, reply.err.payload.to_bytes())
            except pr.MalformedMessage:
                return None
        return None

    # ------------------------------------------------------------ Plant protocol
    @property
    def state_dim(self) -> int:
        return self.info.state_dim

    @property
    def control_dim(self) -> int:
        return self.info.control_dim

    @property
    def dt(self) -> float:
        return self.info.dt

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        state = pr.plain(rng.bit_generator.state)
        reply = self._request("reset", pr.ResetRequest(token=self.token, rng=state), self.reset_timeout_s)
        if reply is None:
            raise RemotePlantError(f"the plant at {self.address} did not answer the reset within "
                                   f"{self.reset_timeout_s} s")
        if isinstance(reply, pr.ErrorReply):
            raise RemotePlantError(f"the plant at {self.address} refused the reset ({reply.code}): {reply.message}")
        obs = pr.Observation.model_validate_json(reply)
        self._episode, self._step = obs.episode, 0
        return pr.as_array(obs.x)

    def step(self, u: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        if self._episode is None:
            raise RemotePlantError("RemotePlant.step called before reset")
        sent = np.asarray(u, dtype=float).reshape(-1)
        request = pr.StepRequest(token=self.token, episode=self._episode, step=self._step, u=sent.tolist())
        reply = self._request("step", request, self.reply_timeout_s)
        lost = np.full(self.state_dim, np.nan)
        if reply is None:
            return lost, {"status": "plant_unreachable",
                          "message": f"the plant at {self.address} did not answer step {self._step} within "
                                     f"{self.reply_timeout_s} s; the {self._step} measured steps are kept"}
        if isinstance(reply, pr.ErrorReply):
            return lost, {"status": "plant_rejected",
                          "message": f"the plant rejected step {self._step} ({reply.code}): {reply.message}"}
        obs = pr.Observation.model_validate_json(reply)
        self._step += 1
        info: dict[str, Any] = {"status": obs.status, "message": obs.message}
        for name, value in obs.info.items():
            info[name] = np.asarray([np.nan if v is None else v for v in value], dtype=float) \
                if isinstance(value, list) else value
        info.update(late=obs.late, clipped=obs.clipped, sent_control=sent, applied_control=pr.as_array(obs.applied),
                    stamp_s=obs.stamp_s)
        return pr.as_array(obs.x), info

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None

    # ------------------------------------------------------------ beyond the Plant protocol
    def stop(self) -> pr.Observation:
        """Ask the plant to level the plate at the rate limit (torque: hold zero) and end the episode."""
        reply = self._request("stop", pr.StopRequest(token=self.token), self.reset_timeout_s)
        if reply is None or isinstance(reply, pr.ErrorReply):
            why = "no answer" if reply is None else reply.message
            raise RemotePlantError(f"the plant at {self.address} did not stop: {why}")
        return pr.Observation.model_validate_json(reply)

    def round_trip_s(self) -> float:
        """Wall time of one info request and its reply [s]."""
        start = time.perf_counter()
        if self._request("info", pr.InfoRequest(token=self.token), self.reply_timeout_s) is None:
            raise RemotePlantError(f"the plant at {self.address} did not answer within {self.reply_timeout_s} s")
        return time.perf_counter() - start

    def admit(self, policy: Callable[[np.ndarray, int], np.ndarray], x: np.ndarray, horizon: int) -> float:
        """Time ``policy`` at ``x`` over its first steps; raise :class:`PolicyTooSlow` when the
        ``ADMIT_QUANTILE`` quantile of its evaluation time plus the median round trip exceeds the
        period of a paced plant.  Returns that sum [s] (0 for an unpaced plant: no period to keep)."""
        if not self.info.realtime:
            return 0.0
        times = []
        for t in range(min(horizon, ADMIT_EVALUATIONS)):
            start = time.perf_counter()
            policy(x, t)
            times.append(time.perf_counter() - start)
        trip = float(np.median([self.round_trip_s() for _ in range(ADMIT_ROUND_TRIPS)]))
        need = float(np.quantile(times, ADMIT_QUANTILE)) + trip
        if need > self.dt:
            raise PolicyTooSlow(f"the policy takes {1e3 * (need - trip):.1f} ms per evaluation "
                                f"({ADMIT_QUANTILE:.0%} of {len(times)}) and a round trip {1e3 * trip:.2f} ms: "
                                f"{1e3 * need:.1f} ms exceeds the plant's period of {1e3 * self.dt:.1f} ms")
        return need
