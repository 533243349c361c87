"""PyBullet ball-and-plate plant: fenced tilting plate (or KUKA-carried plate) and a ball.

The stand-in for the real robot of thesis 3.2.2.  One ``p.connect(p.DIRECT)`` client per
plant; ``reset(rng)`` rebuilds the whole simulation, so a seed gives one rollout.  The plant
composes four parts: the mount that carries the plate (:mod:`.mount`: the tilting plate or the
KUKA arm), the actuator (:mod:`.actuator`: delay and lag of the commanded tilt), the sensor
(:mod:`.sensor`: the noisy position and the velocity estimate) and the ball
(:class:`.balls.Ball`); it keeps the episode: reset and settling, the control step, the
checks that end an episode and the fence-contact rule.

Sensing: the state's tilt is the MEASURED plate tilt (joint sensors), the position the
sensor's noisy ball position and the velocity its estimate; the state's position stays the raw
measurement, so the position noise model is the thesis' whichever estimate gives the velocity.
``info["true_state"]`` is the noise-free state either way.
"""
from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

from ..base import STATUS_OK
from .actuator import Actuator
from .balls import BALL_KINDS, SOFT_BALLS, Ball, place_ball
from .mesh import geodesic_frequency
from .mount import FENCE_THICKNESS, PLATE_THICKNESS, make_mount, tilt_from_rotation, tilt_rotation
from .sensor import Sensor

__all__ = ["BulletBallPlate", "BulletConfig", "plant_from_spec", "tilt_from_rotation", "tilt_rotation",
           "FENCE_MARGIN", "FENCE_THICKNESS", "PLATE_THICKNESS", "SETTLE_S"]

#: Time the ball settles on the plate during reset before the episode starts [s].
SETTLE_S = 0.2
#: Fence contact, judged from the measured position and velocity: the ball's centre is closer to
#: a fence than the reach of the fence's top edge plus this plus the distance its measured speed
#: covers in one control step [m].
FENCE_MARGIN = 0.01


@dataclass
class BulletConfig:
    """Everything the PyBullet plant needs (built from a ``BallPlateSystem`` by :func:`plant_from_spec`)."""

    dims: int = 2
    dt: float = 1.0 / 40.0
    ball: str = "sponge"
    radius: float = 0.10
    mount: str = "plate"
    half_extent: float = 1.0
    fence_height: float = 0.05
    lag_s: float = 0.05
    delay_steps: int = 0
    noise_std: float = 0.002
    #: "difference" of measured positions, "kalman" (constant-velocity filter) or "kalman_ca"
    #: (constant-acceleration filter)
    velocity_estimate: str = "difference"
    #: white-noise acceleration std of the constant-velocity filter [m/s^2]
    kalman_accel_std: float = 0.5
    #: white-noise jerk std of the constant-acceleration filter [m/s^3]
    kalman_jerk_std: float = 1.0
    physics_hz: int = 1000
    rate_limit: float = float(np.deg2rad(6.0))
    start_mean: tuple[float, ...] = (0.6, 0.7, 0.0, 0.0, 0.0, 0.0)
    #: start-state std per state (empty: deterministic start)
    start_std: tuple[float, ...] = ()
    #: a soft ball whose vertices spread beyond this many radii from the centroid exploded
    explode_factor: float = 3.0
    #: geodesic frequency of a soft ball's mesh (10 f^2 + 2 vertices; None: the kind's own, 3:
    #: 92 vertices); ``benchmarks/sponge_mesh.py`` measures what the facets do
    soft_mesh_frequency: int | None = None


def plant_from_spec(spec: Any) -> "BulletBallPlate":
    """The PyBullet plant of an ``ExperimentSpec`` with a ``ball_plate`` system."""
    s = spec.system
    cfg = BulletConfig(
        dims=s.dims, dt=spec.dt, ball=s.ball, radius=s.ball_radius, mount=s.mount,
        half_extent=s.plate_half_extent, fence_height=s.fence_height,
        lag_s=s.actuator.lag_s, delay_steps=s.actuator.delay_steps,
        noise_std=s.position_noise_std, velocity_estimate=s.velocity_estimate,
        kalman_accel_std=s.kalman_accel_std, kalman_jerk_std=s.kalman_jerk_std, physics_hz=s.physics_hz,
        rate_limit=float(np.deg2rad(s.rate_limit_deg_s)),
        start_mean=tuple(spec.start.mean), start_std=tuple(spec.start.std_vector()),
        soft_mesh_frequency=geodesic_frequency(s.sponge_vertices),
    )
    return BulletBallPlate(cfg)


class BulletBallPlate:
    """The ball-and-plate plant (Plant protocol): ``reset(rng)``, ``step(u)``, ``close()``.

    ``step`` never raises: a NaN, a ball through or off the plate, or an exploded soft
    ball end the episode with ``info["status"]`` and ``info["message"]``.  Other info
    keys: ``fence_contact`` (bool), ``true_state`` (n,), ``tilt`` (2,) measured,
    ``command`` (2,) commanded tilt, ``ball_position`` (3,) world axes with the origin at
    the plate's top centre, ``plate_position`` (3,) world position of that centre, and on
    the KUKA mount ``joint_angles`` (7,) the arm's measured joint angles (rad).
    """

    def __init__(self, config: BulletConfig):
        if config.ball not in BALL_KINDS:
            raise ValueError(f"unknown ball kind {config.ball!r}")
        if config.mount not in ("plate", "kuka"):
            raise ValueError(f"unknown mount {config.mount!r}")
        self.sensor = Sensor(config)
        n = 3 * config.dims
        if len(config.start_mean) != n or len(config.start_std) not in (0, n):
            raise ValueError(f"start mean/std need {n} entries for dims={config.dims}")
        self.cfg = config
        self.client = p.connect(p.DIRECT)
        self._workdir = Path(tempfile.mkdtemp(prefix="pirem_bullet_"))
        self.n_sub = max(1, int(round(config.physics_hz * config.dt)))
        self.h = config.dt / self.n_sub
        self.mount = make_mount(config, self.client, self.h, self.n_sub)
        self.actuator = Actuator(config.delay_steps, config.lag_s, self.h)
        self._ball: Ball | None = None
        self._ready = False
        self._dead = ""
        self._dead_message = ""

    # ------------------------------------------------------------ protocol
    @property
    def state_dim(self) -> int:
        return 3 * self.cfg.dims

    @property
    def control_dim(self) -> int:
        return self.cfg.dims

    @property
    def dt(self) -> float:
        return self.cfg.dt

    @property
    def soft(self) -> bool:
        """A mass-spring ball (sponge); the rigid sphere, the lumpy rice ball and the water ball are rigid bodies."""
        return self.cfg.ball in SOFT_BALLS

    @property
    def ball(self) -> int:
        """The ball's PyBullet body."""
        return self._ball.body

    @property
    def command(self) -> np.ndarray:
        """The commanded tilt (2,)."""
        return self.actuator.command

    @property
    def tilt(self) -> np.ndarray:
        """The actuator's tilt (2,): the plate's joints' on the tilting plate."""
        return self.actuator.tilt

    def close(self) -> None:
        """Disconnect the physics client and remove the generated meshes."""
        if self.client is not None and self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                pass
            self.client = None
        shutil.rmtree(self._workdir, ignore_errors=True)

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------ building and sensing
    def _build_world(self) -> None:
        c = self.client
        if self.soft:
            p.resetSimulation(p.RESET_USE_DEFORMABLE_WORLD, physicsClientId=c)
        else:
            p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self.h, numSubSteps=0, deterministicOverlappingPairs=1,
                                    physicsClientId=c)
        self.mount.build(self._workdir)

    def _observe(self) -> dict[str, Any]:
        """True ball position (world and plate frame), vertices, plate pose and measured tilt."""
        world, verts = self._ball.centre()
        origin, rot = self.mount.pose()
        local = rot.T @ (world - origin)
        return dict(world=world, local=local, verts=verts, origin=origin, rot=rot, tilt=tilt_from_rotation(rot))

    def _state(self, pos: np.ndarray, vel: np.ndarray, tilt: np.ndarray) -> np.ndarray:
        d = self.cfg.dims
        return np.concatenate([pos[:d], vel[:d], tilt[:d]]).astype(float)

    def _physics_step(self, reference: np.ndarray, substep: int | None = None) -> None:
        """Drive the mount towards ``reference`` for one physics step (``substep`` of the control
        step; ``None`` while settling) and step the world."""
        self.mount.actuate(self.actuator, reference, substep)
        p.stepSimulation(physicsClientId=self.client)

    # ------------------------------------------------------------ episode
    def _start_state(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and tilt ``(2,)`` each of a start drawn from ``rng`` (zero beyond ``dims``)."""
        cfg, d = self.cfg, self.cfg.dims
        std = np.asarray(cfg.start_std, dtype=float) if len(cfg.start_std) else np.zeros(3 * d)
        start = np.asarray(cfg.start_mean, dtype=float) + std * rng.standard_normal(3 * d)
        pos0, vel0, tilt0 = np.zeros(2), np.zeros(2), np.zeros(2)
        pos0[:d], vel0[:d], tilt0[:d] = start[:d], start[d:2 * d], start[2 * d:3 * d]
        return pos0, vel0, tilt0

    def _settle(self) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
        """Settle with the plate held at the start tilt; the last observation, measurement and the
        reset velocity.  The camera runs during the last control step (difference) or at every
        control step of the settling (kalman: the tracker has converged when the episode starts,
        as a real tracking pipeline that runs all along)."""
        n_settle = max(self.n_sub, int(round(SETTLE_S / self.h)))
        tracked = []                     # measurements at control-step boundaries before the last one
        for i in range(n_settle - 1):
            self._physics_step(self.actuator.tilt)
            before_end = n_settle - 1 - i  # physics steps still to come
            if before_end % self.n_sub == 0 and (self.sensor.tracks_settling or before_end == self.n_sub):
                tracked.append(self.sensor.measure(self._observe()["local"]))
        self._physics_step(self.actuator.tilt)
        obs = self._observe()
        meas = self.sensor.measure(obs["local"])
        return obs, meas, self.sensor.settle(tracked, meas, obs["local"])

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Rebuild the simulation, place the ball at a start drawn from ``rng``, settle, measure."""
        cfg = self.cfg
        self.sensor.start(rng)
        self._dead = ""
        self._dead_message = ""
        pos0, vel0, tilt0 = self._start_state(rng)
        self._build_world()
        self.actuator.reset(tilt0)
        self.mount.place(tilt0)
        origin, rot = self.mount.pose()
        centre = origin + rot @ np.array([pos0[0], pos0[1], cfg.radius + 0.002])
        self._ball = place_ball(self.client, cfg.ball, cfg.radius, centre, rot, vel0, self._workdir, rng,
                                cfg.soft_mesh_frequency)
        obs, meas, vel0_est = self._settle()
        self._ready = True
        status, message = self._check(obs)
        if status != STATUS_OK:  # reported by the first step
            self._end(status, f"during reset: {message}", obs)
            self._dead_message = self._dead
        x = self._state(meas, vel0_est, obs["tilt"])
        return np.where(np.isfinite(x), x, 0.0) if status != STATUS_OK else x

    def step(self, u: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """Apply one control (change of commanded tilt, clipped to the rate limit)."""
        cfg, d = self.cfg, self.cfg.dims
        if not self._ready:
            raise RuntimeError("call reset(rng) before step(u)")
        if self._dead:
            x, info = self._dead_result
            if self._dead_message:  # the failure happened during reset: report it as it is
                self._dead_message = ""
                return x.copy(), dict(info)
            return x.copy(), dict(info, message=f"episode already ended: {self._dead}")
        u = np.asarray(u, dtype=float).reshape(-1)
        du = np.zeros(2)
        if np.all(np.isfinite(u)):
            lim = cfg.rate_limit * cfg.dt
            du[:d] = np.clip(u[:d], -lim, lim)
        else:
            return self._end("nan", f"control is not finite: {u.tolist()}")
        ref_from, ref_to = self.actuator.command_step(du)
        try:
            self.mount.start_control_step(ref_to)
            for i in range(self.n_sub):
                frac = (i + 1) / self.n_sub
                self._physics_step(ref_from + (ref_to - ref_from) * frac, i)
            self.mount.end_control_step()
            obs = self._observe()
        except p.error as err:  # pragma: no cover - pybullet failures are reported, not raised
            return self._end("exploded", f"pybullet error: {err}")
        return self._finish(obs)

    def _check(self, obs: dict[str, Any]) -> tuple[str, str]:
        """Status and message of an observation: NaN, explosion, ball off or through the plate."""
        cfg, r = self.cfg, self.cfg.radius
        local, H = obs["local"], cfg.half_extent
        if not (np.all(np.isfinite(local)) and np.all(np.isfinite(obs["tilt"]))
                and (obs["verts"] is None or np.all(np.isfinite(obs["verts"])))):
            return "nan", "ball or plate state is NaN"
        if obs["verts"] is not None:
            spread = float(np.max(np.linalg.norm(obs["verts"] - obs["world"], axis=1)))
            if spread > cfg.explode_factor * r:
                return "exploded", f"soft ball exploded: vertex {spread:.2f} m from the centroid (radius {r} m)"
        if max(abs(local[0]), abs(local[1])) > H + FENCE_THICKNESS:
            return "ball_off_plate", (f"ball left the plate at ({local[0]:.3f}, {local[1]:.3f}) m "
                                      f"(fence at +-{H} m)")
        if local[2] < 0.0:
            return "ball_through_plate", f"ball centre {local[2]:.3f} m below the plate surface"
        if local[2] > 5.0 * r + cfg.fence_height:
            return "ball_off_plate", f"ball jumped {local[2]:.2f} m above the plate"
        return STATUS_OK, ""

    def _finish(self, obs: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
        local = obs["local"]
        info: dict[str, Any] = self.mount.info()
        status, message = self._check(obs)
        if status != STATUS_OK:
            return self._end(status, message, obs)
        meas, vel, true_vel = self.sensor.read(local)
        x = self._state(meas, vel, obs["tilt"])
        info.update(status=STATUS_OK, message="", fence_contact=self._fence_contact(meas, vel),
                    true_state=self._state(local[:2], true_vel, obs["tilt"]), tilt=obs["tilt"].copy(),
                    command=self.command.copy(), ball_position=obs["world"] - obs["origin"],
                    plate_position=obs["origin"].copy())
        return x, info

    def _fence_contact(self, position: np.ndarray, velocity: np.ndarray) -> bool:
        """Fence contact near the end of the last control step, decided from what a camera gives:
        the measured centre closer to a fence face than the reach of its top edge (a fence of height
        ``h < r`` meets the ball at ``sqrt(r^2 - (r - h)^2)`` from the face, a higher one at ``r``)
        plus ``FENCE_MARGIN`` plus the distance the measured speed covers in one control step (a
        bounce inside the step is caught by the steps before and after it)."""
        cfg = self.cfg
        r, h = cfg.radius, min(cfg.fence_height, cfg.radius)
        reach = math.sqrt(r * r - (r - h) ** 2) + FENCE_MARGIN + float(np.max(np.abs(velocity))) * cfg.dt
        return bool(cfg.half_extent - float(np.max(np.abs(position))) < reach)

    def _fail_state(self) -> np.ndarray:
        return np.full(self.state_dim, np.nan)

    def _end(self, status: str, message: str, obs: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """End the episode with ``status``: NaN state and info, or the last measurement where the
        observation ``obs`` is finite; every later step hands them back."""
        self._dead = message
        info: dict[str, Any] = dict(status=status, message=message, fence_contact=False,
                                    true_state=self._fail_state(), tilt=self.mount.driven_tilt(self.actuator),
                                    command=self.command.copy(), ball_position=np.full(3, np.nan),
                                    plate_position=np.full(3, np.nan), **self.mount.info())
        x = self._fail_state()
        if obs is not None and np.all(np.isfinite(obs["local"])):
            local = obs["local"]
            meas, vel, true_vel = self.sensor.read_last(local)
            x = self._state(meas, vel, obs["tilt"])
            info.update(tilt=obs["tilt"].copy(), ball_position=obs["world"] - obs["origin"],
                        plate_position=obs["origin"].copy(), true_state=self._state(local[:2], true_vel, obs["tilt"]))
        self._dead_result = (x.copy(), dict(info))
        return x, info
