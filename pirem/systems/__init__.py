"""Systems: the real plant and the approximate model an experiment spec describes."""
from __future__ import annotations

import numpy as np

from ..spec import BallPlateSystem, ExperimentSpec, PendulumSystem
from .ball_plate import model_from_spec
from .base import Model, Plant, Rollout, run_episode
from .delay import DelayCompensatedPlant
from .pendulum import Pendulum, PendulumPlant
from .plant_protocol import served_system
from .remote_plant import RemotePlant
from .velocity import kalman_model, settling_steps

__all__ = ["Model", "Plant", "Rollout", "run_episode", "make_system", "control_limit", "angle_dims", "state_names",
           "contact_margin", "training_smoother", "RemotePlant", "DelayCompensatedPlant"]


def control_limit(spec: ExperimentSpec) -> np.ndarray:
    """Symmetric control limit ``u_max`` of an experiment (spec value or system default).

    Pendulum: 5 N m (docs/architecture.md, section 4).  Ball and plate: the tilt-rate limit times ``dt``
    (the control is the change of tilt per step, thesis 3.2), per tilt axis.
    """
    if spec.u_max is not None:
        return np.asarray(spec.u_max, dtype=float)
    system = spec.system
    if isinstance(system, PendulumSystem):
        return np.array([5.0])
    return np.full(system.dims, np.deg2rad(system.rate_limit_deg_s) * spec.dt)


def angle_dims(spec: ExperimentSpec) -> tuple[int, ...]:
    """State indices that are angles (wrapped when compared with a target)."""
    return (1,) if isinstance(spec.system, PendulumSystem) else ()


def contact_margin(spec: ExperimentSpec) -> int | None:
    """``gp.contact_margin_steps`` of ``spec`` with ``auto`` resolved: the transitions after a
    fence contact in which the measured velocity still carries the bounce.  The plain difference
    spans one step (1); a Kalman filter needs its settling time after a jump of the velocity
    (:func:`pirem.systems.velocity.settling_steps`); systems without a fence have none (0)."""
    margin = spec.gp.contact_margin_steps
    if margin != "auto":
        return margin
    system = spec.system
    if not isinstance(system, BallPlateSystem):
        return 0
    model = kalman_model(system)
    if model is None:
        return 1
    order, process_std, _ = model
    return settling_steps(spec.dt, process_std, system.position_noise_std, order)


def training_smoother(spec: ExperimentSpec) -> dict | None:
    """The smoother of the GP's training states (``gp.training_states: smoothed``, a
    :func:`pirem.dataset.training_record`'s ``smoother``): the ball's measured positions
    (states ``0..d-1``) re-estimated with their velocities (``d..2d-1``) by the
    constant-acceleration RTS smoother; None for the measured states."""
    if spec.gp.training_states != "smoothed":
        return None
    s = spec.system
    return {"positions": list(range(s.dims)), "velocities": list(range(s.dims, 2 * s.dims)), "order": 3,
            "dt": spec.dt, "process_std": s.kalman_jerk_std, "noise_std": s.position_noise_std}


def state_names(spec: ExperimentSpec) -> list[str]:
    """Names of the state components, in state order (for tables and plots)."""
    system = spec.system
    if isinstance(system, PendulumSystem):
        return ["dθ", "θ"]
    if system.dims == 1:
        return ["x", "vx", "θx"]
    return ["x", "y", "vx", "vy", "θx", "θy"]


def make_system(spec: ExperimentSpec, compensate_delay: bool = True) -> tuple[Plant, Model]:
    """The real plant and the approximate model of ``spec`` (``system.remote``: a served plant;
    ``system.delay_compensation_steps``: the plant seen through :class:`DelayCompensatedPlant`
    unless ``compensate_delay`` is false, as for the plant a server serves)."""
    plant, model = _plant_and_model(spec)
    steps = spec.system.delay_compensation_steps if isinstance(spec.system, BallPlateSystem) else 0
    return (DelayCompensatedPlant(plant, model, steps), model) if steps and compensate_delay else (plant, model)


def _plant_and_model(spec: ExperimentSpec) -> tuple[Plant, Model]:
    system = spec.system
    if system.remote is not None:
        r = system.remote
        plant = RemotePlant(r.address, r.token, r.connect_timeout_s, r.reply_timeout_s, r.reset_timeout_s,
                            expect={"system": served_system(spec), "state_dim": len(spec.target),
                                    "control_dim": control_limit(spec).size, "dt": spec.dt})
        approx = (Pendulum(**system.approx.model_dump(), dt=spec.dt) if isinstance(system, PendulumSystem)
                  else model_from_spec(spec))
        return plant, approx
    if isinstance(system, PendulumSystem):
        real = Pendulum(**system.real.model_dump(), dt=spec.dt)
        approx = Pendulum(**system.approx.model_dump(), dt=spec.dt)
        std = np.asarray(spec.start.std_vector(), dtype=float)
        plant = PendulumPlant(real, np.asarray(spec.start.mean, float), std,
                              np.asarray(system.noise_vector(), dtype=float))
        return plant, approx
    if isinstance(system, BallPlateSystem):
        from .ball_plate import make_ball_plate

        return make_ball_plate(spec)
    raise TypeError(f"unknown system kind {type(system).__name__}")
