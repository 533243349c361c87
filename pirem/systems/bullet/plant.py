"""PyBullet ball-and-plate plant: fenced tilting plate (or KUKA-carried plate) and a ball.

The stand-in for the real robot of thesis 3.2.2.  One ``p.connect(p.DIRECT)`` client per
plant; ``reset(rng)`` rebuilds the whole simulation, so a seed gives one rollout.

Plate (``mount="plate"``): a fixed-base multibody whose two revolute joints (about y,
then about x) are driven kinematically every physics step, orientation
``R_y(theta_x) R_x(-theta_y)`` (sign convention of :mod:`pirem.systems.ball_plate`).
The top surface centre is the world origin.  A low fence (``fence_height``) stands on
the plate edge (inner faces at ``+-plate_half_extent``).  The joints are reset to the actuator's
tilt and rate before every physics step and are free during it; the plate's links are
``PLATE_MASS_SCALE`` times heavier than a light plate, so that no ball can swing the plate
within a step (a servo-held plate does not yield to the ball).

Actuator: the commanded tilt is the integral of the (rate-limited) controls; within a
control step the reference ramps linearly to the new command, delayed by
``actuator.delay_steps`` control steps, and the plate follows it through a first-order
lag with time constant ``actuator.lag_s`` (thesis fig. 3.9).

KUKA (``mount="kuka"``): the plate and fence are built into PyBullet's
``kuka_iiwa/model.urdf`` as fixed links after the flange, the arm points up and holds
the plate's top centre at ``KUKA_PIVOT``; the (delayed) reference orientation is turned
into joint targets with ``calculateInverseKinematics`` once per control step, linearly
interpolated at 200 Hz and tracked by POSITION_CONTROL with force limits,
so the lag comes from the arm (``lag_s`` sets the position gain).

Sensing: the state's tilt is the MEASURED plate tilt (joint sensors), the position is
the ball centre in plate coordinates (rigid and rice: base position; soft: mesh centroid) plus
Gaussian noise ``position_noise_std``.  The velocity (``velocity_estimate``) is either
the difference of consecutive measured positions over ``dt`` (``difference``, thesis
3.2.2; ~sqrt(2) 2 mm / 25 ms = 0.11 m/s of noise) or the estimate of a constant-velocity
Kalman filter per axis fed with the measured positions (``kalman``,
:mod:`pirem.systems.velocity`; white-noise acceleration std ``kalman_accel_std``,
measurement std ``position_noise_std``), or of a constant-acceleration one (``kalman_ca``,
white-noise jerk std ``kalman_jerk_std``; no lag behind a constant acceleration).  The
reset velocity is the difference with a measurement taken a control step earlier, during
the settling phase (difference), or the filter's estimate after tracking the settling ball
at every control step of the 0.2 s (kalman, kalman_ca; started from the first two of those
measurements), and the state's position stays the raw measurement, so the position noise
model is the thesis' whichever estimate gives the velocity.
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
import pybullet_data

from .. import velocity
from ..base import STATUS_OK
from .balls import SOFT_BALLS, create_lumpy_ball, create_rigid_ball, create_soft_ball, soft_vertices

#: World position of the plate's top centre on the KUKA mount [m].
KUKA_PIVOT = (0.45, 0.0, 0.95)
#: Revolute joints of the KUKA iiwa.
KUKA_JOINTS = 7
#: Joint torque limits of the KUKA iiwa used by POSITION_CONTROL [N m].
KUKA_FORCES = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)
#: Joint targets are refreshed every this many physics steps (200 Hz at 1 kHz physics).
KUKA_MOTOR_EVERY = 5
PLATE_THICKNESS = 0.04
FENCE_THICKNESS = 0.03
#: Time the ball settles on the plate during reset before the episode starts [s].
SETTLE_S = 0.2
#: Fence contact, judged from the measured position and velocity: the ball's centre is closer to
#: a fence than the reach of the fence's top edge plus this plus the distance its measured speed
#: covers in one control step [m].
FENCE_MARGIN = 0.01
#: Masses of the tilting plate's links [kg]: the link between the two joints, the plate, the fence.
PLATE_LINK_MASSES = (0.1, 5.0, 0.5)
#: The plate's links are this many times heavier than ``PLATE_LINK_MASSES``, for every ball.
#: The plate is driven kinematically: its joints are reset to the actuator's tilt and rate
#: before every physics step but are free during the step, so a light plate yields to the ball's
#: contacts.  The deformable solver's reaction of a recoiling plate to a soft ball's many node
#: contacts is not mirror-symmetric, and the ball rolling along its mirror plane amplifies that
#: into a sideways drift of 2-8 cm in 4 s (``benchmarks/ball_drift.py``); the recoil also holds
#: a soft ball longer far from the axis.  Effectively immovable, as a servo-held plate is, the
#: plate leaves a drift of ~2 mm and a sponge breakaway of 3.8-3.9 deg anywhere; one plate model
#: serves the rigid and the soft balls alike.
PLATE_MASS_SCALE = 1000.0


def tilt_rotation(theta_x: float, theta_y: float) -> np.ndarray:
    """Plate orientation ``R_y(theta_x) R_x(-theta_y)`` as a 3x3 matrix."""
    cx, sx = math.cos(theta_x), math.sin(theta_x)
    cy, sy = math.cos(-theta_y), math.sin(-theta_y)
    ry = np.array([[cx, 0.0, sx], [0.0, 1.0, 0.0], [-sx, 0.0, cx]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cy, -sy], [0.0, sy, cy]])
    return ry @ rx


def tilt_from_rotation(rot: np.ndarray) -> np.ndarray:
    """``(theta_x, theta_y)`` of a plate orientation from its normal (inverse of :func:`tilt_rotation`)."""
    n = rot[:, 2]
    return np.array([math.atan2(n[0], n[2]), math.asin(max(-1.0, min(1.0, n[1])))])


def _quat_from_matrix(rot: np.ndarray) -> list[float]:
    tr = rot[0, 0] + rot[1, 1] + rot[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(rot[2, 1] - rot[1, 2]) / s, (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax([rot[0, 0], rot[1, 1], rot[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + rot[i, i] - rot[j, j] - rot[k, k]) * 2
        q = [0.0, 0.0, 0.0, 0.0]
        q[i] = 0.25 * s
        q[j] = (rot[j, i] + rot[i, j]) / s
        q[k] = (rot[k, i] + rot[i, k]) / s
        q[3] = (rot[k, j] - rot[j, k]) / s
    return q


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
        if config.ball not in ("rigid", "rice") + tuple(SOFT_BALLS):
            raise ValueError(f"unknown ball kind {config.ball!r}")
        if config.mount not in ("plate", "kuka"):
            raise ValueError(f"unknown mount {config.mount!r}")
        self._kalman = velocity.kalman_model(config)
        if self._kalman and not (config.noise_std > 0 and self._kalman[1] > 0):
            raise ValueError(f"the {config.velocity_estimate} velocity estimate needs positive noise_std "
                             f"and {self._kalman[2]}")
        n = 3 * config.dims
        if len(config.start_mean) != n or len(config.start_std) not in (0, n):
            raise ValueError(f"start mean/std need {n} entries for dims={config.dims}")
        self.cfg = config
        self.client = p.connect(p.DIRECT)
        self._workdir = Path(tempfile.mkdtemp(prefix="pirem_bullet_"))
        self.n_sub = max(1, int(round(config.physics_hz * config.dt)))
        self.h = config.dt / self.n_sub
        self._rng: np.random.Generator | None = None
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
        """A mass-spring ball (sponge, water); the rigid sphere and the lumpy rice ball are rigid bodies."""
        return self.cfg.ball in SOFT_BALLS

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

    # ------------------------------------------------------------ building
    def _build_world(self) -> None:
        c = self.client
        if self.soft:
            p.resetSimulation(p.RESET_USE_DEFORMABLE_WORLD, physicsClientId=c)
        else:
            p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self.h, numSubSteps=0, deterministicOverlappingPairs=1,
                                    physicsClientId=c)
        if self.cfg.mount == "plate":
            self._build_plate()
        else:
            self._build_kuka()

    def _fence_boxes(self) -> list[tuple[list[float], list[float]]]:
        """(half extents, centre) of the four fence walls in plate coordinates."""
        H, w, fh = self.cfg.half_extent, FENCE_THICKNESS, max(self.cfg.fence_height, 1e-3)
        L = H + w
        return [([w / 2, L, fh / 2], [H + w / 2, 0.0, fh / 2]), ([w / 2, L, fh / 2], [-H - w / 2, 0.0, fh / 2]),
                ([L, w / 2, fh / 2], [0.0, H + w / 2, fh / 2]), ([L, w / 2, fh / 2], [0.0, -H - w / 2, fh / 2])]

    def _build_plate(self) -> None:
        c = self.client
        H = self.cfg.half_extent + FENCE_THICKNESS
        plate_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[H, H, PLATE_THICKNESS / 2],
                                             collisionFramePosition=[0, 0, -PLATE_THICKNESS / 2], physicsClientId=c)
        plate_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[H, H, PLATE_THICKNESS / 2],
                                        visualFramePosition=[0, 0, -PLATE_THICKNESS / 2], physicsClientId=c)
        boxes = self._fence_boxes()
        fence_shape = p.createCollisionShapeArray([p.GEOM_BOX] * 4, halfExtents=[b[0] for b in boxes],
                                                  collisionFramePositions=[b[1] for b in boxes], physicsClientId=c)
        self.plate = p.createMultiBody(
            baseMass=0.0, basePosition=[0, 0, 0], physicsClientId=c,
            linkMasses=[PLATE_MASS_SCALE * m for m in PLATE_LINK_MASSES], linkCollisionShapeIndices=[-1, plate_shape, fence_shape],
            linkVisualShapeIndices=[-1, plate_vis, -1], linkPositions=[[0, 0, 0]] * 3,
            linkOrientations=[[0, 0, 0, 1]] * 3, linkInertialFramePositions=[[0, 0, 0]] * 3,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 3, linkParentIndices=[0, 1, 2],
            linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE, p.JOINT_FIXED],
            linkJointAxis=[[0, 1, 0], [1, 0, 0], [0, 0, 1]])
        self.plate_link, self.fence_link = 1, 2
        for link in (self.plate_link, self.fence_link):
            p.changeDynamics(self.plate, link, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                             restitution=0.0, physicsClientId=c)
        for j in (0, 1):
            p.setJointMotorControl2(self.plate, j, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)

    def _kuka_urdf(self) -> Path:
        data = Path(pybullet_data.getDataPath()) / "kuka_iiwa"
        text = (data / "model.urdf").read_text().replace('filename="meshes/', f'filename="{data}/meshes/')
        H = self.cfg.half_extent + FENCE_THICKNESS
        t = PLATE_THICKNESS
        fence = "".join(
            f'<collision><origin xyz="{c[0]} {c[1]} {c[2]}"/><geometry><box size="{2*e[0]} {2*e[1]} {2*e[2]}"/>'
            f"</geometry></collision>" for e, c in self._fence_boxes())
        extra = f"""
  <joint name="plate_joint" type="fixed"><parent link="lbr_iiwa_link_7"/><child link="plate"/>
    <origin xyz="0 0 {0.045 + t}" rpy="0 0 0"/></joint>
  <link name="plate"><inertial><origin xyz="0 0 {-t/2}"/><mass value="2.0"/>
    <inertia ixx="0.6" ixy="0" ixz="0" iyy="0.6" iyz="0" izz="1.2"/></inertial>
    <visual><origin xyz="0 0 {-t/2}"/><geometry><box size="{2*H} {2*H} {t}"/></geometry></visual>
    <collision><origin xyz="0 0 {-t/2}"/><geometry><box size="{2*H} {2*H} {t}"/></geometry></collision></link>
  <joint name="fence_joint" type="fixed"><parent link="plate"/><child link="fence"/>
    <origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="fence"><inertial><mass value="0.3"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.2"/>
    </inertial>{fence}</link>
</robot>"""
        text = text[: text.rindex("</robot>")] + extra
        path = self._workdir / "kuka_plate.urdf"
        path.write_text(text)
        return path

    def _build_kuka(self) -> None:
        c = self.client
        self.plate = p.loadURDF(str(self._kuka_urdf()), basePosition=[0, 0, 0], useFixedBase=True,
                                physicsClientId=c)
        self.n_arm = KUKA_JOINTS
        self.plate_link, self.fence_link = 7, 8
        info = [p.getJointInfo(self.plate, j, physicsClientId=c) for j in range(self.n_arm)]
        self._lower = [i[8] for i in info]
        self._upper = [i[9] for i in info]
        self._ranges = [u - l for l, u in zip(self._lower, self._upper)]
        self._rest = [0.0, 0.6, 0.0, -1.2, 0.0, -0.9, 0.0]
        for link in (self.plate_link, self.fence_link):
            p.changeDynamics(self.plate, link, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                             restitution=0.0, physicsClientId=c)
        for j in range(self.n_arm):
            p.resetJointState(self.plate, j, self._rest[j], physicsClientId=c)
        # converge the arm to the level-plate pose kinematically
        for _ in range(20):
            q = self._ik(0.0, 0.0)
            for j in range(self.n_arm):
                p.resetJointState(self.plate, j, q[j], physicsClientId=c)
        self._q_target = np.asarray(q)
        self._kp = float(min(1.0, max(0.002, self.h / self.cfg.lag_s))) if self.cfg.lag_s > 0 else 1.0

    def _ik(self, tx: float, ty: float) -> np.ndarray:
        orn = _quat_from_matrix(tilt_rotation(tx, ty))
        q = p.calculateInverseKinematics(
            self.plate, self.plate_link, list(KUKA_PIVOT), orn, lowerLimits=self._lower, upperLimits=self._upper,
            jointRanges=self._ranges, restPoses=self._rest, maxNumIterations=200, residualThreshold=1e-9,
            physicsClientId=self.client)
        return np.asarray(q[: self.n_arm], dtype=float)

    # ------------------------------------------------------------ kinematics / sensing
    def _plate_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position of the plate's top centre and its rotation matrix."""
        st = p.getLinkState(self.plate, self.plate_link, computeForwardKinematics=True, physicsClientId=self.client)
        pos, orn = np.asarray(st[4], dtype=float), st[5]
        rot = np.asarray(p.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        return pos, rot

    def _set_plate(self, tilt: np.ndarray, rate: np.ndarray) -> None:
        c = self.client
        p.resetJointState(self.plate, 0, float(tilt[0]), float(rate[0]), physicsClientId=c)
        p.resetJointState(self.plate, 1, float(-tilt[1]), float(-rate[1]), physicsClientId=c)

    def _ball_world(self) -> tuple[np.ndarray, np.ndarray | None]:
        if self.soft:
            verts = soft_vertices(self.client, self.ball)
            return verts.mean(axis=0), verts
        pos, _ = p.getBasePositionAndOrientation(self.ball, physicsClientId=self.client)
        return np.asarray(pos, dtype=float), None

    def _arm_info(self) -> dict[str, Any]:
        """On the KUKA mount ``{"joint_angles": (7,)}``, the arm's measured joint angles (rad); else ``{}``."""
        if self.cfg.mount != "kuka":
            return {}
        states = p.getJointStates(self.plate, list(range(self.n_arm)), physicsClientId=self.client)
        return {"joint_angles": np.array([s[0] for s in states], dtype=float)}

    def _observe(self) -> dict[str, Any]:
        """True ball position (world and plate frame), vertices, plate pose and measured tilt."""
        world, verts = self._ball_world()
        origin, rot = self._plate_pose()
        local = rot.T @ (world - origin)
        return dict(world=world, local=local, verts=verts, origin=origin, rot=rot, tilt=tilt_from_rotation(rot))

    def _measure(self, local: np.ndarray) -> np.ndarray:
        d = self.cfg.dims
        noise = self._rng.normal(0.0, self.cfg.noise_std, size=d) if self.cfg.noise_std > 0 else np.zeros(d)
        return local[:d] + noise

    def _state(self, pos: np.ndarray, vel: np.ndarray, tilt: np.ndarray) -> np.ndarray:
        d = self.cfg.dims
        return np.concatenate([pos[:d], vel[:d], tilt[:d]]).astype(float)

    # ------------------------------------------------------------ episode
    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Rebuild the simulation, place the ball at a start drawn from ``rng``, settle, measure."""
        cfg, d = self.cfg, self.cfg.dims
        self._rng = rng
        self._dead = ""
        self._dead_message = ""
        std = np.asarray(cfg.start_std, dtype=float) if len(cfg.start_std) else np.zeros(3 * d)
        start = np.asarray(cfg.start_mean, dtype=float) + std * rng.standard_normal(3 * d)
        pos0 = np.zeros(2)
        vel0 = np.zeros(2)
        tilt0 = np.zeros(2)
        pos0[:d], vel0[:d], tilt0[:d] = start[:d], start[d:2 * d], start[2 * d:3 * d]
        self._build_world()
        self.command = tilt0.copy()
        self.tilt = tilt0.copy()
        self._history = [tilt0.copy() for _ in range(cfg.delay_steps + 1)]
        if cfg.mount == "plate":
            self._set_plate(self.tilt, np.zeros(2))
        else:
            for _ in range(10):
                q = self._ik(*tilt0)
                for j in range(self.n_arm):
                    p.resetJointState(self.plate, j, q[j], physicsClientId=self.client)
            self._q_target = q
            self._q_prev = q.copy()
        origin, rot = self._plate_pose()
        r = cfg.radius
        centre = origin + rot @ np.array([pos0[0], pos0[1], r + 0.002])
        if self.soft:
            self.ball = create_soft_ball(self.client, cfg.ball, r, centre, self._workdir)
            if np.any(vel0):
                p.resetBaseVelocity(self.ball, linearVelocity=list(rot @ np.array([vel0[0], vel0[1], 0.0])),
                                    physicsClientId=self.client)
        else:
            self.ball = (create_lumpy_ball(self.client, r, centre, rng) if cfg.ball == "rice"
                         else create_rigid_ball(self.client, r, centre))
            v_world = rot @ np.array([vel0[0], vel0[1], 0.0])
            w_world = np.cross(rot[:, 2], v_world) / r
            p.resetBaseVelocity(self.ball, list(v_world), list(w_world), physicsClientId=self.client)
        # settle with the plate held at the start tilt.  The camera runs during the last control
        # step (difference) or at every control step of the settling (kalman: the tracker has
        # converged when the episode starts, as a real tracking pipeline that runs all along)
        n_settle = max(self.n_sub, int(round(SETTLE_S / self.h)))
        tracked = []                     # measurements at control-step boundaries before the last one
        for i in range(n_settle - 1):
            self._physics_step(self.tilt)
            before_end = n_settle - 1 - i  # physics steps still to come
            if before_end % self.n_sub == 0 and (self._kalman or before_end == self.n_sub):
                tracked.append(self._measure(self._observe()["local"]))
        self._physics_step(self.tilt)
        obs = self._observe()
        meas = self._measure(obs["local"])
        tracked = (tracked or [meas]) + [meas]
        if self._kalman:
            order, process_std, _ = self._kalman
            self._filter = velocity.init(tracked[0], tracked[1], cfg.dt, process_std, cfg.noise_std, order)
            for z in tracked[2:]:
                self._filter, _ = velocity.update(self._filter, z)
            vel0_est = self._filter.mean[:, 1].copy()
        else:
            vel0_est = (tracked[-1] - tracked[-2]) / cfg.dt
        self._meas = meas
        self._true_prev = obs["local"][:2].copy()
        self._ready = True
        status, message = self._check(obs)
        if status != STATUS_OK:  # reported by the first step
            self._end(status, f"during reset: {message}", obs)
            self._dead_message = self._dead
        x = self._state(meas, vel0_est, obs["tilt"])
        return np.where(np.isfinite(x), x, 0.0) if status != STATUS_OK else x

    def _physics_step(self, reference: np.ndarray) -> None:
        """Advance the plate actuator by one physics step towards ``reference`` and step the world."""
        cfg = self.cfg
        if cfg.mount == "plate":
            if cfg.lag_s > 0:
                alpha = math.exp(-self.h / cfg.lag_s)
                new = reference + (self.tilt - reference) * alpha
            else:
                new = reference.copy()
            rate = (new - self.tilt) / self.h
            # start the step at the current tilt moving at ``rate``: the step ends at ``new``
            self._set_plate(self.tilt, rate)
            self.tilt = new
        p.stepSimulation(physicsClientId=self.client)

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
        self.command = self.command + du
        self._history.append(self.command.copy())
        ref_from, ref_to = self._history[-cfg.delay_steps - 2], self._history[-cfg.delay_steps - 1]
        self._history = self._history[-(cfg.delay_steps + 2):]
        try:
            if cfg.mount == "kuka":
                q_new = self._ik(*ref_to)
                q_old = self._q_target
                forces = list(KUKA_FORCES)
            for i in range(self.n_sub):
                frac = (i + 1) / self.n_sub
                if cfg.mount == "kuka" and (i % KUKA_MOTOR_EVERY == 0 or i == self.n_sub - 1):
                    ahead = min(1.0, (i + KUKA_MOTOR_EVERY) / self.n_sub)
                    q = q_old + (q_new - q_old) * ahead
                    p.setJointMotorControlArray(self.plate, list(range(self.n_arm)), p.POSITION_CONTROL,
                                                targetPositions=list(q), forces=forces,
                                                positionGains=[self._kp] * self.n_arm,
                                                velocityGains=[1.0] * self.n_arm, physicsClientId=self.client)
                self._physics_step(ref_from + (ref_to - ref_from) * frac)
            if cfg.mount == "kuka":
                self._q_target = q_new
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
        cfg = self.cfg
        local = obs["local"]
        info: dict[str, Any] = self._arm_info()
        status, message = self._check(obs)
        if status != STATUS_OK:
            return self._end(status, message, obs)
        meas = self._measure(local)
        if self._kalman:
            self._filter, vel = velocity.update(self._filter, meas)
        else:
            vel = (meas - self._meas) / cfg.dt
        true_vel = (local[:2] - self._true_prev) / cfg.dt
        self._meas, self._true_prev = meas, local[:2].copy()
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
        self._dead = message
        info: dict[str, Any] = dict(status=status, message=message, fence_contact=False,
                                    true_state=self._fail_state(), tilt=self.tilt.copy() if self.cfg.mount == "plate"
                                    else np.full(2, np.nan), command=self.command.copy(),
                                    ball_position=np.full(3, np.nan), plate_position=np.full(3, np.nan),
                                    **self._arm_info())
        x = self._fail_state()
        if obs is not None and np.all(np.isfinite(obs["local"])):
            local = obs["local"]
            meas = self._measure(local)
            x = self._state(meas, (meas - self._meas) / self.cfg.dt, obs["tilt"])
            info.update(tilt=obs["tilt"].copy(), ball_position=obs["world"] - obs["origin"],
                        plate_position=obs["origin"].copy(),
                        true_state=self._state(local[:2], (local[:2] - self._true_prev) / self.cfg.dt, obs["tilt"]))
        self._dead_result = (x.copy(), dict(info))
        return x, info
