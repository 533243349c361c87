"""Experiment specifications: the Pydantic models of an experiment YAML.

``load_spec(path)`` reads and validates a YAML file and raises :class:`SpecError` with
one readable line per problem (``ilqr.max_iter: Input should be a valid integer (got
'ten')``).  Unknown keys are errors everywhere, so a misspelt key never silently falls
back to a default.

A spec may start from another: ``extends: _base.yaml`` (a path relative to the file; chains
allowed, cycles an error) and override its keys (:func:`spec_data`): mappings merge key by key,
lists and scalars replace, and a mapping whose ``kind`` changes replaces the base's whole.
Validation runs on the merged mapping; an error in a key written in a base file names that file.
Files whose name starts with ``_`` are base files, not runnable specs (:func:`spec_files`).
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, ValidationError, field_validator, model_validator

from . import registry

#: A run's name starts its folder name: letters, digits, ``._-``, starting with a letter or digit.
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
#: Largest seed (seeds are non-negative: numpy's SeedSequence takes no negative entropy).
MAX_SEED = 2**32 - 1


class SpecError(ValueError):
    """A spec that cannot be used; ``lines`` holds one message per problem."""

    def __init__(self, lines: list[str], source: str | None = None):
        self.lines = list(lines)
        self.source = source
        head = f"invalid spec {source}" if source else "invalid spec"
        super().__init__(head + ":\n" + "\n".join("  " + line for line in self.lines))


def _admits_bool(annotation: Any) -> bool:
    """Whether a field's type annotation names ``bool`` (directly or in a union)."""
    return annotation is bool or any(_admits_bool(a) for a in get_args(annotation))


def _admits_text(annotation: Any) -> bool:
    """Whether a field's type annotation takes text: ``str``, ``Any``, or a ``Literal`` with a text value."""
    if annotation is str or annotation is Any:
        return True
    if get_origin(annotation) is Literal:
        return any(isinstance(a, str) for a in get_args(annotation))
    return any(_admits_text(a) for a in get_args(annotation))


def _is_number_text(value: Any) -> bool:
    """Whether ``value`` is text that reads as a number (``"0.1"``, ``"1e3"``, ``"nan"``)."""
    if not isinstance(value, str):
        return False
    try:
        float(value)
    except ValueError:
        return False
    return True


class QuotedNumber:
    """A number written in quotes (``dt: "0.1"``) where the field takes no text: no
    validator accepts it, and the error shows the quoted value."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return f"the text {self.text!r}; write numbers without quotes"


class Strict(BaseModel):
    """Base model: unknown keys are errors, values are validated on assignment, and
    ``true``/``false`` or a quoted ``"0.1"`` is no number (Pydantic would read
    ``horizon: true`` as 1 and ``dt: "0.1"`` as 0.1)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    @model_validator(mode="before")
    @classmethod
    def _no_bool_or_text_numbers(cls, data: Any) -> Any:
        """``true``/``false`` where no bool is allowed becomes the text ``'true'``/``'false'``,
        and a number in quotes where no text is allowed a :class:`QuotedNumber`; the field's
        own validation then rejects either, naming the key and the value."""
        if not isinstance(data, dict):
            return data

        def checked(v: Any, bools: bool, texts: bool) -> Any:
            if isinstance(v, bool) and not bools:
                return str(v).lower()
            if not texts and _is_number_text(v):
                return QuotedNumber(v)
            return v

        out = dict(data)
        for key, value in data.items():
            field = cls.model_fields.get(key)
            if field is None:
                continue
            bools, texts = _admits_bool(field.annotation), _admits_text(field.annotation)
            if bools and texts:
                continue
            out[key] = ([checked(v, bools, texts) for v in value] if isinstance(value, list)
                        else checked(value, bools, texts))
        return out


# ---------------------------------------------------------------- systems
class PendulumParams(Strict):
    """Physical parameters of the pendulum (thesis eq. 3.1)."""

    friction: float = Field(0.7, ge=0.0, description="viscous friction b [N m s]")
    mass: float = Field(1.0, gt=0.0)
    length: float = Field(1.0, gt=0.0)
    gravity: float = Field(9.82, gt=0.0)
    substeps: int = Field(10, ge=1, description="RK4 substeps per control step (zero-order hold)")


class RemoteSpec(Strict):
    """A plant served over the network (``pirem plant serve``, docs/plant-protocol.md) instead of
    the embedded one; the approximate model stays local."""

    address: str = Field(pattern=r"^(tcp|udp|tls|quic)/[^\s\"]+:[0-9]{1,5}$",
                         description="Zenoh endpoint of the served plant, e.g. tcp/127.0.0.1:7447")
    token: str = Field("", description="shared token the plant requires off loopback (default: the "
                       "PIREM_PLANT_TOKEN environment variable; a token written here is stored with the run)")
    connect_timeout_s: float = Field(5.0, gt=0.0, description="how long to wait for the plant's first answer")
    reply_timeout_s: float = Field(2.0, gt=0.0, description="a step not answered within this ends the episode")
    reset_timeout_s: float = Field(60.0, gt=0.0, description="how long a reset (rebuilding the scene) may take")


class PendulumSystem(Strict):
    kind: Literal["pendulum"] = "pendulum"
    real: PendulumParams = PendulumParams(friction=0.7)
    approx: PendulumParams = PendulumParams(friction=0.1)
    measurement_noise_std: float | list[float] = Field(
        0.0, description="std of Gaussian noise on the measured states: a scalar, or one value per "
        "state [dtheta, theta]")
    remote: RemoteSpec | None = Field(None, description="serve the plant over the network (default: embedded)")

    @field_validator("measurement_noise_std")
    @classmethod
    def _noise(cls, v: float | list[float]) -> float | list[float]:
        values = v if isinstance(v, list) else [v]
        if isinstance(v, list) and len(v) != 2:
            raise ValueError(f"needs one value per state [dtheta, theta] (2), got {len(v)}")
        if not all(math.isfinite(x) and x >= 0.0 for x in values):
            raise ValueError("values must be finite and non-negative")
        return v

    def noise_vector(self) -> list[float]:
        """The measurement-noise std of each state ``[dtheta, theta]``."""
        v = self.measurement_noise_std
        return list(v) if isinstance(v, list) else [float(v)] * 2


class ActuatorSpec(Strict):
    """How the plate tilt follows the command: first-order lag and/or pure delay (thesis fig. 3.9)."""

    lag_s: float = Field(0.05, ge=0.0, description="time constant of the first-order lag [s]")
    delay_steps: int = Field(0, ge=0, description="pure delay in control steps")


class BallPlateSystem(Strict):
    """Ball on a tilting plate (thesis 3.2): approximate model and PyBullet plant."""

    kind: Literal["ball_plate"] = "ball_plate"
    dims: Literal[1, 2] = 2
    approx_model: Literal["rolling", "tanh_friction"] = "rolling"
    friction_threshold_deg: float = Field(3.0, ge=0.0, description="tilt below which the ball stays put (tanh model)")
    friction_kinetic_deg: float | None = Field(
        None, ge=0.0, allow_inf_nan=False, description="tilt equivalent of a moving ball's rolling resistance "
        "(tanh model; default: the threshold, as the thesis' model)")
    friction_velocity_scale: float = Field(0.02, gt=0.0, description="velocity scale v_s of the tanh friction [m/s]")
    rate_limit_deg_s: float = Field(6.0, gt=0.0, description="maximum tilt rate per axis [deg/s]")
    ball: Literal["rigid", "sponge", "water", "rice"] = "sponge"
    ball_radius: float = Field(0.10, gt=0.0)
    sponge_vertices: Literal[42, 92, 162] = Field(
        92, description="vertices of the sponge's geodesic mesh (10 f^2 + 2); its facets, ~21 deg apart at 92, "
        "make the shell rock at 8-13 cm/s for 1-2.5 s after it stops and spring back after a braking stop at 2.75 "
        "times the rigid ball's acceleration; at 162 it stays under 4 cm/s and springs back at 1.28 times, at twice "
        "the simulation time (benchmarks/sponge_mesh.py).  The shipped sponge specs set 162; the default 92 is the "
        "mesh of runs stored without the key")
    mount: Literal["plate", "kuka"] = "plate"
    plate_half_extent: float = Field(1.0, gt=0.0, description="half side length of the square plate [m]")
    fence_height: float = Field(0.05, ge=0.0)
    actuator: ActuatorSpec = ActuatorSpec()
    position_noise_std: float = Field(0.002, ge=0.0, description="std of the measured ball position [m]")
    physics_hz: int = Field(1000, ge=40, description="physics steps per second")
    velocity_estimate: Literal["difference", "kalman", "kalman_ca"] = Field(
        "difference", description="measured velocity: difference of consecutive measured positions over dt "
        "(thesis 3.2.2), a constant-velocity Kalman filter's estimate (kalman; it lags behind an "
        "acceleration) or a constant-acceleration Kalman filter's (kalman_ca; no lag behind a constant "
        "acceleration); the filters are not in the thesis.  A filter rings for several steps after a bounce off "
        "the fence: gp.contact_margin_steps: auto leaves that out of the GP")
    kalman_accel_std: float = Field(
        0.5, gt=0.0, allow_inf_nan=False, description="std of the white-noise acceleration of the Kalman "
        "filter's constant-velocity model [m/s^2] (default: the rolling ball's 5/7 g sin 4 deg)")
    kalman_jerk_std: float = Field(
        1.0, gt=0.0, allow_inf_nan=False, description="std of the white-noise jerk of the kalman_ca "
        "filter's constant-acceleration model [m/s^3] (the rolling ball's jerk at the 6 deg/s tilt "
        "rate limit is 0.73 m/s^3)")
    delay_compensation_steps: int = Field(
        0, ge=0, description="the learner's state is the measured state predicted this many control steps "
        "ahead through the approximate model and the commands in flight (a Smith predictor for the "
        "actuator's delay; not in the thesis; 0: the measured state)")
    remote: RemoteSpec | None = Field(None, description="serve the plant over the network (default: embedded)")

    @model_validator(mode="after")
    def _sponge_mesh(self) -> "BallPlateSystem":
        if self.sponge_vertices != 92 and self.ball != "sponge":
            raise ValueError(f"sponge_vertices: {self.sponge_vertices} is for ball: sponge, not {self.ball}")
        return self

    @model_validator(mode="after")
    def _kalman_needs_noise(self) -> "BallPlateSystem":
        if self.velocity_estimate != "difference" and self.position_noise_std <= 0.0:
            raise ValueError(f"velocity_estimate: {self.velocity_estimate} needs position_noise_std > 0 (the "
                             "filter's measurement noise); with exact positions use difference")
        return self


SystemSpec = Annotated[Union[PendulumSystem, BallPlateSystem], Field(discriminator="kind")]


# ---------------------------------------------------------------- task
class StartSpec(Strict):
    """Gaussian start-state distribution; ``std`` is a scalar or one value per state."""

    mean: list[float]
    std: float | list[float] = 0.0

    def std_vector(self) -> list[float]:
        return list(self.std) if isinstance(self.std, list) else [float(self.std)] * len(self.mean)

    @model_validator(mode="after")
    def _lengths(self) -> "StartSpec":
        if isinstance(self.std, list) and len(self.std) != len(self.mean):
            raise ValueError(f"std has {len(self.std)} entries but mean has {len(self.mean)}")
        if any(v < 0 for v in self.std_vector()):
            raise ValueError("std must be non-negative")
        return self


class QuadraticCostSpec(Strict):
    """``½(x-z)^T Q (x-z) + ½u^T R u`` per step and ``½(x_T-z)^T Qf (x_T-z)`` at the end (diagonals)."""

    kind: Literal["quadratic"] = "quadratic"
    Q: list[float]
    R: list[float]
    Qf: list[float]


class SaturatingCostSpec(Strict):
    """``1 - exp(-(x-z)^T W (x-z)/2)`` with ``W = diag(weights)/width^2`` (eq. 2.48)."""

    kind: Literal["saturating"] = "saturating"
    width: float | list[float] = Field(
        0.25, description="sigma_c of eq. 2.48; a list: the mean of the saturating costs of each width, a scale "
        "mixture as in the reference PILCO code's losses (not in the thesis)")
    weights: list[float] | None = Field(None, description="diagonal of W before division by width^2")
    final_weight: float = Field(
        1.0, gt=0.0, description="weight of the final state's cost in the sum over the horizon (1: the "
        "thesis' plain sum, eq. 2.15; larger asks for the target at the end, e.g. a ball at rest)")
    final_steps: int = Field(
        1, ge=1, description="belief-space iLQR: how many of the last states weigh final_weight (e.g. "
        "stop.success.last_steps, the window the success test judges; not in the thesis)")
    variance_weight: float = Field(0.0, ge=0.0, description="weight of the trace of the state covariance (belief iLQR)")
    control_weight: float = Field(0.0, ge=0.0, description="quadratic control penalty (iLQR)")
    variance_weights: list[float] | None = Field(
        None, description="per-state weights of the covariance trace (belief iLQR; default ones)")

    @field_validator("width")
    @classmethod
    def _positive_widths(cls, v):
        widths = v if isinstance(v, list) else [v]
        if not widths or any(w <= 0 for w in widths):
            raise ValueError("cost.width must be positive (a number or a non-empty list of numbers)")
        return v


CostSpec = Annotated[Union[QuadraticCostSpec, SaturatingCostSpec], Field(discriminator="kind")]


class IlqrSpec(Strict):
    """Settings of control-limited iLQR (thesis 2.5)."""

    max_iter: int = Field(100, ge=1)
    tol: float = Field(1e-7, gt=0.0, description="relative cost change that stops the iteration")
    grad_tol: float = Field(1e-4, gt=0.0)
    reg_init: float = Field(1.0, gt=0.0)
    reg_factor: float = Field(1.6, gt=1.0)
    reg_min: float = Field(1e-6, gt=0.0)
    reg_max: float = Field(1e10, gt=0.0)
    init_control: float | list[float] = Field(0.0, description="initial control sequence value(s)")
    model_cost: QuadraticCostSpec | None = Field(
        None, description="cost of the approximate-model plan (PIREM-iLQR init); default: spec cost")
    belief_max_iter: int | None = Field(None, ge=1, description="iterations of belief-space iLQR (default max_iter)")
    belief_tol: float | None = Field(None, gt=0.0, description="tol of belief-space iLQR (default tol)")
    belief_feedback: bool = Field(
        False, description="propagate the belief with the previous policy search's feedback on x - mu "
        "(closed-loop covariance); False: deterministic control as in thesis 2.6")
    belief_feedback_init: Literal["none", "model"] = Field(
        "none", description="with belief_feedback, the feedback of the first residual search, which has "
        "no previous one: none (deterministic control) or model (the approximate-model plan's gains K^a; "
        "not in the thesis)")
    belief_restarts: int = Field(
        0, ge=0, description="extra belief-iLQR runs from perturbed controls when the warm-started run "
        "stalls (<= 2 iterations) after a failed rollout; the lowest predicted cost wins")
    belief_restart_centre: Literal["warm", "zero"] = Field(
        "warm", description="centre of the restarts' perturbed controls: the warm start (warm) or zero "
        "controls (zero: away from a plan stuck where the expected cost saturates, e.g. a ball held at the fence)")
    belief_proximal_weight: float = Field(
        0.0, ge=0.0, description="trust region of belief-space iLQR: + w |u_t - u_prev,t|^2 / 2 per step "
        "around the previous plan's controls (PIREM-iLQR: the model plan at first), so that a plan stays "
        "near the data its GP was trained on (not in the thesis)")
    belief_alphas: list[float] | None = Field(
        None, description="line-search parameters of belief-space iLQR (default 11 values 1 .. 1e-3)")
    model_feedback: Literal["state", "deviation", "learned"] = Field(
        "state", description="closed-loop PIREM-iLQR: the approximate model's gains K^a act on the whole "
        "residual, u = w + K^a (x - x^a) + K^r (x - x^a - mu) (state, Algorithm 4), or on the deviation from "
        "the predicted mean, u = c + (K^a + K^r) (x - x^a - mu) (deviation: the planned control c is the mean "
        "total control, so the box |c| <= u_max keeps it executable; not in the thesis), or not at all once a "
        "residual GP is learned, u = c + K^r (x - x^a - mu) (learned: the gains come from the learned belief "
        "dynamics alone; the model plan of iteration 0 runs with K^a; not in the thesis)")


class InputGroup(Strict):
    """GP outputs (the changes of ``states``) that see only the inputs of the states
    ``inputs`` (default: ``states`` themselves) and of ``controls``: one plate axis, say,
    or one output with its physical inputs (the position change sees the velocity only)."""

    states: list[int] = Field(min_length=1)
    inputs: list[int] | None = Field(None, description="state indices whose inputs the outputs see (default: states)")
    controls: list[int] = Field(default_factory=list)


class GPSpec(Strict):
    """Gaussian-process settings: evidence maximisation, the switch to FITC, structure."""

    restarts: int = Field(2, ge=0)
    max_iter: int = Field(300, ge=1)
    sparse_above: int = Field(400, ge=1, description="use FITC with pseudo-inputs above this many data points")
    n_inducing: int = Field(100, ge=1)
    fit_points: int | None = Field(
        None, ge=1, description="optimise FITC's hyperparameters and pseudo-inputs on at most this many data "
        "points drawn at random (the predictor conditions on all of them), so that the fit's cost stops "
        "growing with the data (not in the thesis); none: on all of them")
    warm_start: bool = Field(
        True, description="start each iteration's hyperparameter fit from the previous iteration's "
        "hyperparameters (the reference PILCO code); false: from the data initialisation every time")
    residual_prior: Literal["zero", "model"] = Field(
        "zero", description="prior mean of the residual GP (PIREM and PIREM-iLQR): zero (thesis) or the "
        "approximate model's linearisation [A_t - I, B_t] [dx; du] along its plan")
    residual_inputs: Literal["nominal", "state"] = Field(
        "nominal", description="what the residual GP (PIREM and PIREM-iLQR) reads: the nominal state and control with the "
        "deviation from them, [x^a, u^a, dx, du] (thesis eq. 2.61), or the real state and control "
        "[x^a + dx, u^a + du] (not in the thesis; needs residual_prior: model): with the model's "
        "linearisation as prior mean the GP then learns the model's mismatch f^r(x, u) - f^a(x, u), a "
        "function of the real state that one rollout's data describe beyond its own path")
    input_groups: list[InputGroup] | None = Field(
        None, description="per-output input subsets: the GP of the change of a state listed in a group "
        "sees only the inputs derived from that group's states and controls (every state in exactly one "
        "group); none: every output sees every input")
    noise: Literal["process", "measurement"] = Field(
        "process", description="what the GP's learned noise is when a belief is propagated: process noise, "
        "added to the state covariance every step (PILCO, thesis 2.3), or measurement noise of the "
        "recorded states, which does not accumulate along a trajectory (a noisy camera)")
    training_states: Literal["measured", "smoothed"] = Field(
        "measured", description="the states the GP learns from: as measured during the episode (the thesis), or "
        "smoothed: each finished episode's measured ball positions re-estimated by a Rauch-Tung-Striebel "
        "smoother (constant-acceleration model, jerk std system.kalman_jerk_std) into the positions and "
        "velocities the GP sees -- the filter's velocity lags and the camera's noise dominate one-step "
        "changes, the smoother uses the whole episode (ball and plate; not in the thesis).  For plans without "
        "feedback: a feedback acts on the filter's estimate, which the smoothed states do not describe")
    contact_margin_steps: Annotated[int, Field(ge=0)] | Literal["auto"] | None = Field(
        2, description="leave transitions in fence contact, and this many after one, out of the GP's "
        "training data (plants that report contact); auto: as many as the velocity estimate needs to "
        "settle after a bounce (1 for the plain difference, 7 for the constant-velocity Kalman filter "
        "and 24 for the constant-acceleration one at their default settings); null: keep them")


class PolicyInputGroup(Strict):
    """RBF-policy controls that read only the states ``states`` (one plate axis, say)."""

    controls: list[int] = Field(min_length=1)
    states: list[int] = Field(min_length=1)


class PolicySpec(Strict):
    kind: Literal["rbf"] = Field("rbf", description="the squashed RBF network of thesis eq. 2.64 (the only policy the RBF algorithms search)")
    n_basis: int = Field(50, ge=1)
    max_iter: int = Field(100, ge=1, description="L-BFGS iterations per policy improvement")
    approx_max_iter: int = Field(100, ge=1, description="L-BFGS iterations of PIREM's approximate-model policy (init)")
    init_ell_factor: float = Field(
        1.0, gt=0.0, description="PILCO: initial RBF length-scales as this fraction of the std of the "
        "visited states (1: the data's std)")
    restarts: int = Field(
        0, ge=0, description="PILCO and PIREM: extra policy searches per iteration from fresh random policies "
        "(besides the warm start; PIREM also refines its approximate-model policy from this many more draws "
        "of centres); the lowest cost wins (not in the thesis)")
    search_workers: int = Field(
        1, ge=1, description="PILCO and PIREM: processes running the warm-started search and the restarts at once "
        "(forked; the results are the same for any value, only the wall time changes; 1: one after another)")
    approx_start_std: float | list[float] | None = Field(
        None, description="PIREM: std (scalar or one per state) of the start distribution whose 2n+1 sigma "
        "points train the approximate-model policy (default: start.std; not in the thesis: from one "
        "deterministic start the RBF feedback is trained on one trajectory and is brittle on the plant)")
    residual_proximal_weight: float = Field(
        0.0, ge=0.0, description="PIREM: w of a trust region w/2 |E[u_t] - u^a_t|^2 per step around the nominal "
        "controls in the residual policy search (0: none, the thesis; not in the thesis)")
    inputs: Literal["state", "trig"] = Field(
        "state", description="PILCO: what the RBF policy reads; state: the state (the thesis); trig: the "
        "angles through their sin and cos, as the reference PILCO code's pendulum policy (periodic in the "
        "angle; needs a system with angles and a start std > 0)")
    input_groups: list[PolicyInputGroup] | None = Field(
        None, description="PILCO/PIREM: per control the states the RBF policy's output reads, e.g. one plate "
        "axis per tilt (each control in at most one group; controls not listed read every state; not in the "
        "thesis); none: every control reads every state")


class SuccessSpec(Strict):
    """Success: over the last ``last_steps`` steps of the real rollout the states ``dims`` within
    ``tolerance`` of the target, and at the last step the states ``final_dims`` within
    ``final_tolerance`` (e.g. the ball at rest: its velocities).  Judged on the plant's true
    state where the plant reports one (``true_state``; the simulators do), otherwise on the
    measured state."""

    last_steps: int = Field(5, ge=1)
    dims: list[int] = Field(default_factory=list, description="state indices checked (empty: all)")
    tolerance: PositiveFloat | list[PositiveFloat] = 0.2
    final_dims: list[int] = Field(
        default_factory=list, description="state indices checked at the last step only (e.g. velocities: at rest)")
    final_tolerance: PositiveFloat | list[PositiveFloat] = 0.05
    judged_on: Literal["true", "measured"] = Field(
        "true", description="true: the simulator's true state when the plant reports it (measured otherwise); "
        "measured: the noisy measured state")
    judged_by: Literal["rollout", "evaluation_mean", "hold"] = Field(
        "rollout", description="rollout: the iteration's training rollout (the thesis' tables); evaluation_mean: "
        "the mean over the stop.evaluation_episodes evaluation episodes of the states' distances from the target "
        "(a ball whose single rollouts scatter, thesis fig. 3.8); hold: at least hold_successes of the "
        "evaluation episodes succeed one by one (the policy holds)")
    hold_successes: int = Field(
        6, ge=1, description="judged_by: hold: how many evaluation episodes must succeed (6 of the thesis' 7)")

    @model_validator(mode="after")
    def _tolerance_lengths(self) -> "SuccessSpec":
        for dims, tol, name in ((self.dims, self.tolerance, "tolerance"),
                                (self.final_dims, self.final_tolerance, "final_tolerance")):
            if isinstance(tol, list) and dims and len(tol) != len(dims):
                raise ValueError(f"{name} has {len(tol)} entries for {len(dims)} state indices")
        return self


class StopSpec(Strict):
    max_rollouts: int = Field(10, ge=1)
    initial_random_rollouts: int = Field(1, ge=0)
    random_levels: Literal["uniform", "extremes"] = Field(
        "uniform", description="PILCO's random rollouts: torque levels drawn U(-u_max, u_max) (uniform) "
        "or +-u_max with random signs (extremes, a random telegraph signal; not in the thesis)")
    random_hold_s: float | None = Field(
        None, gt=0.0, description="random rollouts (PILCO, PILCO-iLQR): seconds each level is held; unset: "
        "PILCO 0.5 s, PILCO-iLQR one control step (thesis Algorithm 3: i.i.d. per step)")
    evaluation_episodes: int = Field(
        0, ge=0, description="after each iteration's rollout the same policy runs this many more times on the "
        "plant from fresh start draws (thesis fig. 3.8: 7); stored as kind eval, never training data")
    evaluation_workers: int = Field(
        1, ge=1, description="evaluation episodes run at once in this many forked processes (one simulator "
        "each); the stored episodes are bit for bit those run in turn")
    success: SuccessSpec = SuccessSpec()

    @model_validator(mode="after")
    def _evaluation_for_mean(self) -> "StopSpec":
        if self.success.judged_by == "evaluation_mean" and self.evaluation_episodes < 1:
            raise ValueError("success.judged_by: evaluation_mean needs evaluation_episodes >= 1")
        if self.success.judged_by == "hold" and self.evaluation_episodes < self.success.hold_successes:
            raise ValueError(f"success.judged_by: hold needs evaluation_episodes >= success.hold_successes "
                             f"({self.success.hold_successes}), got {self.evaluation_episodes}")
        return self


class ExperimentSpec(Strict):
    """One experiment: system, task, algorithm and its settings."""

    name: str = "experiment"
    seed: int = Field(0, ge=0, le=MAX_SEED, description="seed of every random draw of the run (numpy SeedSequence)")
    algorithm: str = Field("ilqr", description="the algorithm, by its name in the registry (pirem.registry): "
                           + ", ".join(registry.ALGORITHMS))
    system: SystemSpec
    dt: float = Field(gt=0.0)
    horizon: int = Field(ge=1)
    start: StartSpec
    target: list[float]
    u_max: list[float] | None = Field(None, description="symmetric control limits; default from the system")
    cost: CostSpec
    ilqr: IlqrSpec = IlqrSpec()
    gp: GPSpec = GPSpec()
    policy: PolicySpec = PolicySpec()
    stop: StopSpec = StopSpec()

    @field_validator("name")
    @classmethod
    def _safe_name(cls, v: str) -> str:
        if not SAFE_NAME.fullmatch(v):
            raise ValueError("must be a plain folder name: 1-100 letters, digits, '.', '_' or '-', "
                             "starting with a letter or digit")
        return v

    @field_validator("algorithm")
    @classmethod
    def _registered(cls, v: str) -> str:
        if registry.algorithm_entry(v) is None:
            raise ValueError(f"unknown algorithm; one of {', '.join(registry.ALGORITHMS)}")
        return v

    @field_validator("target", "u_max")
    @classmethod
    def _finite(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and not all(math.isfinite(x) for x in v):
            raise ValueError("values must be finite numbers")
        return v

    @field_validator("u_max")
    @classmethod
    def _positive_limits(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and not all(x > 0 for x in v):
            raise ValueError("control limits must be positive (the box is [-u_max, u_max])")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "ExperimentSpec":
        """Keys that must agree with each other: lengths, indices, and keys only some algorithms read."""
        _check_lengths(self)
        _check_gp_input_groups(self)
        _check_algorithm_keys(self)
        _check_policy_inputs(self)
        return self


def _dimensions(spec: ExperimentSpec) -> tuple[int, int]:
    """The numbers of states and of controls of ``spec``."""
    return len(spec.target), spec.system.dims if isinstance(spec.system, BallPlateSystem) else 1


def _check_lengths(spec: ExperimentSpec) -> None:
    """One entry per state in the start, the cost and the success test; one per control in the limits and R."""
    n, m = _dimensions(spec)
    if len(spec.start.mean) != n:
        raise ValueError(f"start.mean has {len(spec.start.mean)} entries but target has {n}")
    if isinstance(spec.cost, QuadraticCostSpec):
        for key in ("Q", "Qf"):
            if len(getattr(spec.cost, key)) != n:
                raise ValueError(f"cost.{key} needs {n} entries (one per state)")
    if isinstance(spec.cost, SaturatingCostSpec) and spec.cost.weights is not None and len(spec.cost.weights) != n:
        raise ValueError(f"cost.weights needs {n} entries (one per state)")
    for key in ("dims", "final_dims"):
        if any(d < 0 or d >= n for d in getattr(spec.stop.success, key)):
            raise ValueError(f"stop.success.{key} must be state indices in [0, {n})")
    if spec.stop.success.last_steps > spec.horizon:
        raise ValueError(f"stop.success.last_steps ({spec.stop.success.last_steps}) exceeds the horizon "
                         f"({spec.horizon} steps)")
    if spec.u_max is not None and len(spec.u_max) != m:
        raise ValueError(f"u_max needs {m} entries (one per control)")
    if isinstance(spec.cost, QuadraticCostSpec) and len(spec.cost.R) != m:
        raise ValueError(f"cost.R needs {m} entries (one per control)")


def _check_gp_input_groups(spec: ExperimentSpec) -> None:
    """``gp.input_groups``: every state in exactly one group, indices in range."""
    n, m = _dimensions(spec)
    groups = spec.gp.input_groups
    if not groups:
        return
    listed = sorted(i for g in groups for i in g.states)
    if listed != list(range(n)):
        raise ValueError(f"gp.input_groups must list every state index 0..{n - 1} exactly once, got {listed}")
    if any(j < 0 or j >= m for g in groups for j in g.controls):
        raise ValueError(f"gp.input_groups controls must be control indices in [0, {m})")
    if any(i < 0 or i >= n for g in groups for i in (g.inputs or ())):
        raise ValueError(f"gp.input_groups inputs must be state indices in [0, {n})")
    if any(g.inputs == [] and not g.controls for g in groups):
        raise ValueError("a gp.input_groups entry with empty inputs needs controls")


def _check_algorithm_keys(spec: ExperimentSpec) -> None:
    """Keys that only one algorithm or family reads are errors for the others (they would be ignored)."""
    p, algorithm = spec.policy, spec.algorithm
    for key, used, owner in (("policy.residual_proximal_weight", bool(p.residual_proximal_weight), "pirem"),
                             ("policy.approx_start_std", p.approx_start_std is not None, "pirem"),
                             ("policy.inputs: trig", p.inputs == "trig", "pilco")):
        if used and algorithm != owner:
            raise ValueError(f"{key} is {owner.upper()}'s (algorithm: {owner}), not {algorithm}'s")
    family = registry.ALGORITHMS[algorithm].family
    if isinstance(spec.cost, SaturatingCostSpec) and spec.cost.final_steps > 1:
        if family != "belief-ilqr":
            raise ValueError(f"cost.final_steps weighs the states of belief-space iLQR, not {algorithm}'s")
        if spec.cost.final_steps > spec.horizon:
            raise ValueError(f"cost.final_steps ({spec.cost.final_steps}) exceeds the horizon ({spec.horizon})")
    if spec.ilqr.model_feedback != "state" and algorithm != "pirem-ilqr-closed":
        raise ValueError(f"ilqr.model_feedback: {spec.ilqr.model_feedback} is closed-loop PIREM-iLQR's, "
                         f"not {algorithm}'s")
    if spec.gp.training_states == "smoothed" and not (isinstance(spec.system, BallPlateSystem)
                                                      and spec.system.position_noise_std > 0.0):
        raise ValueError("gp.training_states: smoothed re-estimates the measured ball positions: it needs "
                         "system.kind: ball_plate with position_noise_std > 0")
    if spec.gp.residual_prior != "zero" and not algorithm.startswith("pirem"):
        raise ValueError(f"gp.residual_prior: {spec.gp.residual_prior} is the PIREM residual GP's prior, "
                         f"not {algorithm}'s")
    if spec.gp.residual_inputs != "nominal":
        if not algorithm.startswith("pirem"):
            raise ValueError(f"gp.residual_inputs: {spec.gp.residual_inputs} is the PIREM residual GP's, "
                             f"not {algorithm}'s")
        if spec.gp.residual_prior != "model":
            raise ValueError("gp.residual_inputs: state needs gp.residual_prior: model (the GP learns the "
                             "model's mismatch; the model's response to the deviation is its linearisation)")
    if p.input_groups and family != "rbf":
        raise ValueError(f"policy.input_groups shapes the RBF policy of pilco and pirem, not {algorithm}'s")


def _check_policy_inputs(spec: ExperimentSpec) -> None:
    """What the RBF policy reads: ``policy.input_groups``, ``approx_start_std`` and ``inputs: trig``."""
    n, m = _dimensions(spec)
    p = spec.policy
    if p.input_groups:
        if p.inputs != "state":
            raise ValueError("policy.input_groups needs policy.inputs: state (it names state indices)")
        listed = [j for g in p.input_groups for j in g.controls]
        if any(j < 0 or j >= m for j in listed) or len(set(listed)) != len(listed):
            raise ValueError(f"policy.input_groups controls must be distinct control indices in [0, {m}), "
                             f"got {listed}")
        if any(i < 0 or i >= n for g in p.input_groups for i in g.states):
            raise ValueError(f"policy.input_groups states must be state indices in [0, {n})")
    a = p.approx_start_std
    if a is not None:
        if isinstance(a, list) and len(a) != n:
            raise ValueError(f"policy.approx_start_std needs {n} entries (one per state), got {len(a)}")
        if any(v < 0 or not math.isfinite(v) for v in (a if isinstance(a, list) else [a])):
            raise ValueError("policy.approx_start_std must be finite and non-negative")
    if p.inputs == "trig":
        if not isinstance(spec.system, PendulumSystem):
            raise ValueError("policy.inputs: trig needs a system with angles (the pendulum)")
        if min(spec.start.std_vector()) <= 0.0:
            raise ValueError("policy.inputs: trig needs start.std > 0 in every state (the policy's input "
                             "covariance is factorised)")


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _format_errors(err: ValidationError) -> list[str]:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not (isinstance(p, str) and p in ("pendulum", "ball_plate", "quadratic", "saturating")))
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key (misspelt?)"
        elif e["type"] != "missing" and "input" in e and not isinstance(e["input"], (dict, list)):
            msg += f" (got {_describe(e['input'])})"
        lines.append(f"{loc or '<root>'}: {msg}")
    return lines


def parse_spec(data: Any, source: str | None = None) -> ExperimentSpec:
    """Validate an already-parsed mapping; raise :class:`SpecError` on problems."""
    if not isinstance(data, dict):
        raise SpecError([f"the spec must be a mapping of keys to values, got {type(data).__name__}"], source)
    try:
        return ExperimentSpec.model_validate(data)
    except ValidationError as err:
        raise SpecError(_format_errors(err), source) from None


def settings_of(spec: ExperimentSpec) -> dict[str, Any]:
    """The validated settings of ``spec`` (every default filled in) without the seed: two runs
    with equal settings differ only by their seed."""
    return spec.model_dump(mode="json", exclude={"seed"})


def flat_settings(settings: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested settings as dotted keys: ``{"stop": {"max_rollouts": 3}}`` -> ``{"stop.max_rollouts": 3}``."""
    flat: dict[str, Any] = {}
    for key, value in settings.items():
        if isinstance(value, dict) and value:
            flat.update(flat_settings(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def settings_hash(flat: dict[str, Any]) -> str:
    """A short hash of flat settings (:func:`flat_settings`), the same on every machine."""
    text = json.dumps(flat, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


#: The key naming the spec a file extends.
EXTENDS = "extends"


@dataclass(frozen=True)
class SpecData:
    """A spec file's merged mapping and, per dotted key written in it, the file it was written in."""

    data: dict[str, Any]
    origins: dict[str, str]


def merged(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` over ``base``: mappings merge key by key, lists and scalars replace, and a
    mapping whose ``kind`` differs from the base's replaces it whole (another alternative of a union)."""
    out = dict(base)
    for key, value in override.items():
        old = out.get(key)
        out[key] = merged(old, value) if _merges(old, value) else value
    return out


def _merges(old: Any, new: Any) -> bool:
    """Whether ``new`` merges into ``old`` (two mappings of the same ``kind``) rather than replacing it."""
    return (isinstance(old, dict) and isinstance(new, dict)
            and ("kind" not in old or "kind" not in new or old["kind"] == new["kind"]))


def _origins(data: Any, source: str, prefix: str = "") -> dict[str, str]:
    """Every dotted key of ``data`` mapped to ``source``."""
    if not isinstance(data, dict):
        return {}
    found: dict[str, str] = {}
    for key, value in data.items():
        found[f"{prefix}{key}"] = source
        found.update(_origins(value, source, f"{prefix}{key}."))
    return found


def _replaced_origins(origins: dict[str, str], base: dict[str, Any], override: dict[str, Any],
                      source: str, prefix: str = "") -> dict[str, str]:
    """``origins`` of ``base`` updated by ``override`` from ``source``: a key that ``override``
    replaces (rather than merges into) forgets the origins of the base's keys below it."""
    out = dict(origins)
    for key, value in override.items():
        path, old = f"{prefix}{key}", base.get(key)
        if _merges(old, value):
            out[path] = source
            out = _replaced_origins(out, old, value, source, path + ".")
        else:
            out = {k: v for k, v in out.items() if not k.startswith(path + ".")}
            out[path] = source
            out.update(_origins(value, source, path + "."))
    return out


def _read_yaml(path: Path, source: str) -> Any:
    """The parsed YAML of ``path``; unreadable text or YAML syntax is a :class:`SpecError`."""
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "unknown position"
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        prefix = "" if str(path) == source else f"{path}: "
        raise SpecError([f"{prefix}YAML syntax error at {where}: {problem}"], source) from None
    except UnicodeDecodeError:
        raise SpecError([f"not a text file: {path}"], source) from None


def _extends_chain(path: Path) -> list[tuple[Path, dict[str, Any]]]:
    """The mappings of ``path`` and of the base files it extends, the file itself first."""
    source = str(path)
    chain: list[tuple[Path, dict[str, Any]]] = []
    current: Path | None = path
    while current is not None:
        data = _read_yaml(current, source)
        if not isinstance(data, dict):
            where = "" if current == path else f"{current}: "
            raise SpecError([f"{where}the spec must be a mapping of keys to values, got {type(data).__name__}"],
                            source)
        chain.append((current, data))
        current = _base_of(current, data.get(EXTENDS), chain, source) if EXTENDS in data else None
    return chain


def _base_of(current: Path, base: Any, chain: list[tuple[Path, dict[str, Any]]], source: str) -> Path:
    """The base file that ``current`` names in its ``extends``, checked: a path to a file not yet in ``chain``."""
    if not isinstance(base, str) or not base.strip():
        raise SpecError([f"{current}: {EXTENDS}: expected the path of a base spec file "
                         f"(relative to {current.parent}), got {_describe(base)}"], source)
    found = current.parent / base
    if any(found.resolve() == p.resolve() for p, _ in chain):
        cycle = " -> ".join(str(p) for p, _ in chain) + f" -> {found}"
        raise SpecError([f"{EXTENDS}: the chain of base files is a cycle: {cycle}"], source)
    if not found.is_file():
        raise SpecError([f"{current}: {EXTENDS}: base spec file not found: {found} "
                         f"(a path relative to {current.parent})"], source)
    return found


def spec_data(path: str | Path) -> SpecData:
    """The merged mapping of a spec file and its ``extends`` chain (not yet validated)."""
    path = Path(path)
    if path.is_dir():
        raise SpecError([f"{path} is a folder; expected an experiment YAML file (see experiments/)"], str(path))
    if not path.is_file():
        raise SpecError([f"spec file not found: {path} (expected an experiment YAML file)"], str(path))
    data: dict[str, Any] = {}
    origins: dict[str, str] = {}
    for file, written in reversed(_extends_chain(path)):
        own = {k: v for k, v in written.items() if k != EXTENDS}
        origins = _replaced_origins(origins, data, own, str(file))
        data = merged(data, own)
    return SpecData(data, origins)


def _origin_of(line_loc: str, origins: dict[str, str]) -> str | None:
    """The file where the longest written prefix of a dotted error location was written."""
    parts = line_loc.split(".")
    for n in range(len(parts), 0, -1):
        found = origins.get(".".join(parts[:n]))
        if found is not None:
            return found
    return None


def load_spec(path: str | Path, overrides: dict[str, Any] | None = None) -> ExperimentSpec:
    """Read, merge (``extends``), validate and resolve an experiment YAML (``overrides`` replace
    top-level keys); an error in a key written in a base file names that file."""
    found = spec_data(path)
    data = {**found.data, **overrides} if overrides else found.data
    try:
        return parse_spec(data, str(path))
    except SpecError as err:
        lines = []
        for line in err.lines:
            origin = _origin_of(line.split(":", 1)[0], found.origins)
            lines.append(line if origin in (None, str(path)) else f"{origin}: {line}")
        raise SpecError(lines, str(path)) from None


def is_base_file(path: str | Path) -> bool:
    """Whether ``path`` names a base file (``_base.yaml``): a spec's ``extends`` target, not a runnable spec."""
    return Path(path).name.startswith("_")


def spec_files(folder: str | Path) -> list[Path]:
    """The runnable spec files under ``folder`` (every ``*.yaml`` but base files), sorted."""
    return sorted(p for p in Path(folder).rglob("*.yaml") if not is_base_file(p))


def spec_yaml(spec: ExperimentSpec) -> str:
    """The validated spec (every default filled in) as YAML text that loads back to the same spec."""
    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False, allow_unicode=True, default_flow_style=None)
