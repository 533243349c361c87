"""What holds the PyBullet plate: the fixed-base tilting plate or the KUKA-carried plate.

Plate (``mount="plate"``, :class:`PlateMount`): a fixed-base multibody whose two revolute
joints (about y, then about x) are driven kinematically every physics step, orientation
``R_y(theta_x) R_x(-theta_y)`` (sign convention of :mod:`pirem.systems.ball_plate`).
The top surface centre is the world origin.  A low fence (``fence_height``) stands on
the plate edge (inner faces at ``+-plate_half_extent``).  The joints are reset to the actuator's
tilt and rate before every physics step and are free during it; the plate's links are
``PLATE_MASS_SCALE`` times heavier than a light plate, so that no ball can swing the plate
within a step (a servo-held plate does not yield to the ball).

KUKA (``mount="kuka"``, :class:`KukaMount`): the plate and fence are built into PyBullet's
``kuka_iiwa/model.urdf`` as fixed links after the flange, the arm points up and holds
the plate's top centre at ``KUKA_PIVOT``; the (delayed) reference orientation is turned
into joint targets with ``calculateInverseKinematics`` once per control step, linearly
interpolated at 200 Hz and tracked by POSITION_CONTROL with force limits,
so the lag comes from the arm (``lag_s`` sets the position gain).

Both answer the plant the same way: ``build`` (after the world's reset), ``place`` (at the
start tilt), ``start_control_step`` / ``actuate`` (every physics step) / ``end_control_step``,
``pose`` (the plate's top centre and rotation), ``info`` (extra step info) and
``driven_tilt`` (the tilt the mount knows without a measurement).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import pybullet_data

from .actuator import Actuator

#: World position of the plate's top centre on the KUKA mount [m].
KUKA_PIVOT = (0.45, 0.0, 0.95)
#: Revolute joints of the KUKA iiwa.
KUKA_JOINTS = 7
#: Joint torque limits of the KUKA iiwa used by POSITION_CONTROL [N m].
KUKA_FORCES = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)
#: Joint targets are refreshed every this many physics steps (200 Hz at 1 kHz physics).
KUKA_MOTOR_EVERY = 5
#: The arm's rest pose for the inverse kinematics [rad].
KUKA_REST = (0.0, 0.6, 0.0, -1.2, 0.0, -0.9, 0.0)
PLATE_THICKNESS = 0.04
FENCE_THICKNESS = 0.03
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


def fence_boxes(half_extent: float, fence_height: float) -> list[tuple[list[float], list[float]]]:
    """(half extents, centre) of the four fence walls in plate coordinates."""
    H, w, fh = half_extent, FENCE_THICKNESS, max(fence_height, 1e-3)
    L = H + w
    return [([w / 2, L, fh / 2], [H + w / 2, 0.0, fh / 2]), ([w / 2, L, fh / 2], [-H - w / 2, 0.0, fh / 2]),
            ([L, w / 2, fh / 2], [0.0, H + w / 2, fh / 2]), ([L, w / 2, fh / 2], [0.0, -H - w / 2, fh / 2])]


class _Mount:
    """The body that carries the plate: its links, its pose and the contact properties of
    the plate and fence."""

    def __init__(self, client: int, config: Any):
        self.client = client
        self.cfg = config
        self.body = -1
        self.plate_link = self.fence_link = -1

    def _plate_contacts(self) -> None:
        """Friction 1 on plate and fence; restitution 0 on the plate and 1 on the fence (a contact's
        restitution is the product of both bodies': the water ball's shell bounces off the fence, the
        rigid and rice balls, restitution 0, do not)."""
        for link, restitution in ((self.plate_link, 0.0), (self.fence_link, 1.0)):
            p.changeDynamics(self.body, link, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                             restitution=restitution, physicsClientId=self.client)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position of the plate's top centre and its rotation matrix."""
        st = p.getLinkState(self.body, self.plate_link, computeForwardKinematics=True, physicsClientId=self.client)
        pos, orn = np.asarray(st[4], dtype=float), st[5]
        rot = np.asarray(p.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        return pos, rot

    def start_control_step(self, reference: np.ndarray) -> None:
        """A control step towards the (delayed) ``reference`` tilt begins."""

    def end_control_step(self) -> None:
        """The control step's physics steps are done."""

    def info(self) -> dict[str, Any]:
        """Extra keys of a step's info."""
        return {}


class PlateMount(_Mount):
    """The fixed-base tilting plate, driven kinematically through the actuator's lag."""

    def build(self, workdir: Path) -> None:
        c, cfg = self.client, self.cfg
        H = cfg.half_extent + FENCE_THICKNESS
        plate_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[H, H, PLATE_THICKNESS / 2],
                                             collisionFramePosition=[0, 0, -PLATE_THICKNESS / 2], physicsClientId=c)
        plate_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[H, H, PLATE_THICKNESS / 2],
                                        visualFramePosition=[0, 0, -PLATE_THICKNESS / 2], physicsClientId=c)
        boxes = fence_boxes(cfg.half_extent, cfg.fence_height)
        fence_shape = p.createCollisionShapeArray([p.GEOM_BOX] * 4, halfExtents=[b[0] for b in boxes],
                                                  collisionFramePositions=[b[1] for b in boxes], physicsClientId=c)
        self.body = p.createMultiBody(
            baseMass=0.0, basePosition=[0, 0, 0], physicsClientId=c,
            linkMasses=[PLATE_MASS_SCALE * m for m in PLATE_LINK_MASSES], linkCollisionShapeIndices=[-1, plate_shape, fence_shape],
            linkVisualShapeIndices=[-1, plate_vis, -1], linkPositions=[[0, 0, 0]] * 3,
            linkOrientations=[[0, 0, 0, 1]] * 3, linkInertialFramePositions=[[0, 0, 0]] * 3,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 3, linkParentIndices=[0, 1, 2],
            linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE, p.JOINT_FIXED],
            linkJointAxis=[[0, 1, 0], [1, 0, 0], [0, 0, 1]])
        self.plate_link, self.fence_link = 1, 2
        self._plate_contacts()
        for j in (0, 1):
            p.setJointMotorControl2(self.body, j, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)

    def _set_joints(self, tilt: np.ndarray, rate: np.ndarray) -> None:
        c = self.client
        p.resetJointState(self.body, 0, float(tilt[0]), float(rate[0]), physicsClientId=c)
        p.resetJointState(self.body, 1, float(-tilt[1]), float(-rate[1]), physicsClientId=c)

    def place(self, tilt: np.ndarray) -> None:
        """The plate at ``tilt``, at rest."""
        self._set_joints(tilt, np.zeros(2))

    def actuate(self, actuator: Actuator, reference: np.ndarray, substep: int | None) -> None:
        """Start the physics step at the actuator's tilt moving at the rate that ends it where
        the lag towards ``reference`` ends."""
        tilt, rate = actuator.follow(reference)
        self._set_joints(tilt, rate)

    def driven_tilt(self, actuator: Actuator) -> np.ndarray:
        return actuator.tilt.copy()


class KukaMount(_Mount):
    """The plate on the KUKA iiwa's flange, tracked by the arm's position control."""

    def __init__(self, client: int, config: Any, h: float, n_sub: int):
        super().__init__(client, config)
        self.h, self.n_sub = h, n_sub
        self.n_arm = KUKA_JOINTS

    def _urdf(self, workdir: Path) -> Path:
        data = Path(pybullet_data.getDataPath()) / "kuka_iiwa"
        text = (data / "model.urdf").read_text().replace('filename="meshes/', f'filename="{data}/meshes/')
        H = self.cfg.half_extent + FENCE_THICKNESS
        t = PLATE_THICKNESS
        fence = "".join(
            f'<collision><origin xyz="{c[0]} {c[1]} {c[2]}"/><geometry><box size="{2*e[0]} {2*e[1]} {2*e[2]}"/>'
            f"</geometry></collision>" for e, c in fence_boxes(self.cfg.half_extent, self.cfg.fence_height))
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
        path = workdir / "kuka_plate.urdf"
        path.write_text(text)
        return path

    def build(self, workdir: Path) -> None:
        """Load the arm with the plate, converge it to the level-plate pose kinematically."""
        c = self.client
        self.body = p.loadURDF(str(self._urdf(workdir)), basePosition=[0, 0, 0], useFixedBase=True,
                               physicsClientId=c)
        self.plate_link, self.fence_link = 7, 8
        info = [p.getJointInfo(self.body, j, physicsClientId=c) for j in range(self.n_arm)]
        self._lower = [i[8] for i in info]
        self._upper = [i[9] for i in info]
        self._ranges = [u - l for l, u in zip(self._lower, self._upper)]
        self._rest = list(KUKA_REST)
        self._plate_contacts()
        for j in range(self.n_arm):
            p.resetJointState(self.body, j, self._rest[j], physicsClientId=c)
        for _ in range(20):
            q = self._ik(0.0, 0.0)
            for j in range(self.n_arm):
                p.resetJointState(self.body, j, q[j], physicsClientId=c)
        self._q_target = np.asarray(q)
        self._kp = float(min(1.0, max(0.002, self.h / self.cfg.lag_s))) if self.cfg.lag_s > 0 else 1.0

    def _ik(self, tx: float, ty: float) -> np.ndarray:
        orn = _quat_from_matrix(tilt_rotation(tx, ty))
        q = p.calculateInverseKinematics(
            self.body, self.plate_link, list(KUKA_PIVOT), orn, lowerLimits=self._lower, upperLimits=self._upper,
            jointRanges=self._ranges, restPoses=self._rest, maxNumIterations=200, residualThreshold=1e-9,
            physicsClientId=self.client)
        return np.asarray(q[: self.n_arm], dtype=float)

    def place(self, tilt: np.ndarray) -> None:
        """The arm's joints at the inverse kinematics of ``tilt`` (ten passes)."""
        for _ in range(10):
            q = self._ik(*tilt)
            for j in range(self.n_arm):
                p.resetJointState(self.body, j, q[j], physicsClientId=self.client)
        self._q_target = q

    def start_control_step(self, reference: np.ndarray) -> None:
        self._q_old, self._q_new = self._q_target, self._ik(*reference)

    def actuate(self, actuator: Actuator, reference: np.ndarray, substep: int | None) -> None:
        """Every ``KUKA_MOTOR_EVERY`` physics steps of a control step (and at its last) the joint
        targets a motor period ahead on the line from the last targets to the new ones."""
        if substep is None or not (substep % KUKA_MOTOR_EVERY == 0 or substep == self.n_sub - 1):
            return
        ahead = min(1.0, (substep + KUKA_MOTOR_EVERY) / self.n_sub)
        q = self._q_old + (self._q_new - self._q_old) * ahead
        p.setJointMotorControlArray(self.body, list(range(self.n_arm)), p.POSITION_CONTROL,
                                    targetPositions=list(q), forces=list(KUKA_FORCES),
                                    positionGains=[self._kp] * self.n_arm,
                                    velocityGains=[1.0] * self.n_arm, physicsClientId=self.client)

    def end_control_step(self) -> None:
        self._q_target = self._q_new

    def info(self) -> dict[str, Any]:
        """``{"joint_angles": (7,)}``, the arm's measured joint angles (rad)."""
        states = p.getJointStates(self.body, list(range(self.n_arm)), physicsClientId=self.client)
        return {"joint_angles": np.array([s[0] for s in states], dtype=float)}

    def driven_tilt(self, actuator: Actuator) -> np.ndarray:
        return np.full(2, np.nan)


def make_mount(config: Any, client: int, h: float, n_sub: int) -> PlateMount | KukaMount:
    """The mount ``config.mount`` names: ``kuka``, else the plate."""
    return KukaMount(client, config, h, n_sub) if config.mount == "kuka" else PlateMount(client, config)
