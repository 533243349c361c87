"""Messages of the plant protocol (docs/plant-protocol.md): JSON objects, one schema each.

A learner and a served plant exchange Zenoh queries on ``pirem/plant/<verb>``; every
request and reply is one JSON object validated by the Pydantic model of its kind.  The
models' JSON schemas are the files ``pirem/store/schemas/pirem.Plant*.json`` (the store
writes the messages into MCAP files unchanged under those schemas).  Non-finite numbers
travel as ``null``.
"""
from __future__ import annotations

import json
from typing import Any, Literal

import numpy as np
import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..spec import BallPlateSystem, ExperimentSpec

#: Version of the protocol; a client refuses a plant that speaks another one.
PROTOCOL_VERSION = 1
#: Key expression prefix of the queryables: ``pirem/plant/info``, ``/reset``, ``/step``, ``/stop``.
KEY_PREFIX = "pirem/plant"
VERBS = ("info", "reset", "step", "stop")


def key(verb: str) -> str:
    """The key expression of a request kind."""
    return f"{KEY_PREFIX}/{verb}"


def served_system(spec: ExperimentSpec) -> str:
    """What a plant serves, as its info names it (``pendulum``, ``ball_plate/kuka/sponge/1d``)."""
    s = spec.system
    return f"ball_plate/{s.mount}/{s.ball}/{s.dims}d" if isinstance(s, BallPlateSystem) else s.kind


def zenoh_config(listen: str | None = None, connect: str | None = None) -> zenoh.Config:
    """A peer configuration that talks only to the named endpoint (no multicast scouting)."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        config.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps([connect]))
    return config


class Message(BaseModel):
    """Base of every message: unknown keys are errors, NaN/inf are serialised as null."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null")


class InfoRequest(Message):
    """Ask the plant what it is (``pirem/plant/info``)."""

    token: str = ""


class ResetRequest(Message):
    """Start an episode (``pirem/plant/reset``).  ``rng`` is a numpy bit generator's state
    (``Generator.bit_generator.state``); the plant draws the start state and all measurement
    noise of the episode from a generator in that state, so a served plant repeats an embedded
    one draw for draw.  ``seed`` (used when ``rng`` is absent) seeds a fresh PCG64 generator."""

    token: str = ""
    rng: dict[str, Any] | None = None
    seed: int | None = Field(None, ge=0)


class StepRequest(Message):
    """The command for step ``step`` of episode ``episode`` (``pirem/plant/step``)."""

    token: str = ""
    episode: int = Field(ge=0)
    step: int = Field(ge=0)
    u: list[float] = Field(min_length=1)
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="null", allow_inf_nan=False)


class StopRequest(Message):
    """Bring the plant to its safe state and end the episode (``pirem/plant/stop``)."""

    token: str = ""


class Counts(Message):
    """What the plant counted since it started serving."""

    episodes: int = 0
    steps: int = 0
    late: int = 0
    clipped: int = 0
    rejected: int = 0
    overruns: int = 0


class PlantInfo(Message):
    """Reply to ``info``: the plant's shape, period, pacing and limits."""

    protocol: int = PROTOCOL_VERSION
    system: str
    state_dim: int
    control_dim: int
    dt: float
    realtime: bool
    u_max: list[float]
    tilt_max: list[float] | None = None
    hold: Literal["zero", "previous"]
    silence_timeout_s: float
    counts: Counts


class Observation(Message):
    """Reply to ``reset`` (``step`` 0) and ``step`` (the state after the command), and to
    ``stop`` (status ``stopped``).  ``t`` is the simulated time, ``stamp_s`` the plant's clock
    since the episode began; ``late`` marks a step that ran with the held command because the
    command missed its period, ``clipped`` one whose command the limits changed, ``applied``
    the control the plant applied; ``info`` the plant's own per-step record."""

    episode: int
    step: int
    t: float
    stamp_s: float
    x: list[float | None]
    status: str = "ok"
    message: str = ""
    late: bool = False
    clipped: bool = False
    applied: list[float | None] | None = None
    info: dict[str, Any] = Field(default_factory=dict)


ERROR_CODES = ("malformed", "token", "range", "sequence", "ended", "no_episode", "plant")


class ErrorReply(Message):
    """A request the plant rejected (sent as a Zenoh error reply); the plant keeps serving."""

    code: Literal[ERROR_CODES]  # type: ignore[valid-type]
    message: str


#: Schema name (``pirem.<Name>``) of each message model, as stored in MCAP files.
SCHEMAS: dict[str, type[Message]] = {
    "pirem.PlantInfoRequest": InfoRequest,
    "pirem.PlantReset": ResetRequest,
    "pirem.PlantCommand": StepRequest,
    "pirem.PlantStop": StopRequest,
    "pirem.PlantInfo": PlantInfo,
    "pirem.PlantObservation": Observation,
    "pirem.PlantError": ErrorReply,
}

#: Schema name of each message model.
SCHEMA_OF: dict[type[Message], str] = {model: name for name, model in SCHEMAS.items()}

#: Request model of each verb.
REQUESTS: dict[str, type[Message]] = {"info": InfoRequest, "reset": ResetRequest, "step": StepRequest,
                                      "stop": StopRequest}


def schema_text(name: str) -> str:
    """The JSON schema of message kind ``name`` as the text of its schema file."""
    return json.dumps(SCHEMAS[name].model_json_schema(), indent=2, sort_keys=True) + "\n"


def encode(message: Message) -> bytes:
    """The message as JSON bytes."""
    return message.model_dump_json().encode()


class MalformedMessage(ValueError):
    """A payload that is no valid message of the expected kind (one readable line)."""


def decode(model: type[Message], payload: bytes) -> Message:
    """Parse and validate ``payload`` as a ``model`` message or raise :class:`MalformedMessage`."""
    try:
        return model.model_validate_json(payload)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "<message>"
        raise MalformedMessage(f"{where}: {first['msg']} ({err.error_count()} problem(s))") from None


def plain(value: Any) -> Any:
    """numpy values as JSON-ready Python values (arrays to lists, numpy scalars to Python)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def as_array(values: list[float | None] | None) -> np.ndarray:
    """A float64 array of a message's numbers, ``null`` as NaN."""
    return np.asarray([np.nan if v is None else v for v in (values or [])], dtype=np.float64)
