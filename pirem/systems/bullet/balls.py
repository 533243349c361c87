"""Ball kinds of the PyBullet plant: a rigid sphere, a mass-spring sponge, the water-filled
bouncy ball and a lumpy rigid rice balloon.

The sponge is a geodesic-sphere shell (generated in code, written as OBJ to a temporary
directory) loaded with ``loadSoftBody(useMassSpring=1, useBendingSprings=1)`` into a deformable
world.  It rolls slower than the rigid ball: a shell rolls like a hollow sphere (``a = 3/5 g
sin theta``), its facets give it a small threshold tilt and it deforms at the contact, which
dissipates.

Tuning (1 kHz physics; ``benchmarks/bullet.py``): the mass-spring model explodes when
``(k / m) dt^2`` exceeds ~0.005 (k spring stiffness, m ball mass), spring damping makes
the implicit solve expensive, and the cost grows with the vertex count (162 vertices:
~0.7-0.85 CPU s per simulated second, 92: ~0.35, 42: ~0.2).  Hence 92 vertices.

Breakaway: set down on a tilted plate the sponge rolls at 2 deg, but settled on a level
plate that then tilts slowly (3 deg/s) it stays put up to ~3.9 deg before rolling away (first
centimetre), at the centre as at 0.6 m (the plate is effectively immovable,
``mount.PLATE_MASS_SCALE``).  This is PyBullet's deformable contact, not a parameter of ours;
the learning has to cope.

``sponge``  0.2 kg, k = 1000, damped: consistent; ~45 % of 5/7 g sin(theta) at 5 deg,
            ~70 % at 10 deg (threshold ~1.5 deg); rebounds off the fence at ~60 %.
``water``   the thesis' "bouncy ball filled with liquid" (3.2.2, fig. 3.6b), 1 kg
            (docs/water-ball.md): a thin shell (0.2 kg, inertia 2/3 m r^2, a rigid sphere whose
            elasticity is its restitution, 0.8 against the fence) around 0.8 kg of liquid that
            does not spin with it, in the equivalent-mechanical model of sloshing (Abramson):
            half of the liquid translates with the shell (the base of one multibody, at the
            centre), half is a pendulum from the centre (64 mm, own inertia 0.1 m L^2) through a
            spherical joint damped at 0.002 N m s, and the shell joins the base by a free
            spherical joint (a sphere's wall pressure passes through its centre: the fill exerts
            no torque on it; water's viscous spin-up, tens of seconds, is left out).  Rolling
            resistance 2.6 mm (the torque is that times the normal force: held up to
            atan(2.6 / 100) = 1.5 deg), calibrated to the thesis' real setup, where the ball
            needed ~3 deg to start moving (3.2.1, after eq. 3.5): on a level plate tilting at
            3 deg/s it has moved 1 cm at 3.1 deg, at the centre as at 0.6 m (the sponge: ~3.9).
            Closed forms: rolling ``a = 0.88 g (sin theta - 0.026 cos theta)``
            (:func:`water_rolling_acceleration`); the slosh, the shell free on a level plate, at
            14.3 rad/s (0.44 s) with damping ratio 0.057 (:func:`water_slosh_frequency`; a choice
            of the order of a half-full 0.2 m sphere's first mode, not a measurement of the
            thesis' ball).  Measured (``benchmarks/water_ball.py``): 1.009 times the closed form
            at 2, 4 and 6 deg over 1 s from rest (the slosh mass lags at the start), that is
            0.32, 0.78 and 0.94 times 5/7 g sin(theta); stopped at the fence from 0.6 m/s it
            leaves it at 0.82 of its speed (0.55 a control step later: the slosh mass, still
            moving on, pulls it back) and the slosh rocks it with a period of 0.44 s, each swing
            about half the one before (rolling resistance adds to the damping); 0.04-0.07 CPU s
            per simulated second on the plate, 0.15-0.24 on the KUKA mount (the sponge alongside:
            0.55-1.07; a mass-spring shell carrying a rigid fill by contact: ~2, and it rolled
            erratically).  Reproducible bit for bit; the measured position is the shell's centre
            (the base's position, where the joints pin the shell), never the fill's.
``rice``    a lumpy balloon (thesis fig. 3.12): a rigid polyhedron, the convex hull of 300
            points drawn uniformly on the sphere at every reset (0.5 kg, inertia 2/5 m r^2).
            Its faces reach ~8 deg from their centre (median; 13 deg for one in ten, up to
            20 deg); the face it settles on decides whether it rolls at a few degrees or stays
            put beyond the policy's tilt.  Under one policy (ramp to 6 deg and hold, from 0.3 m) some episodes stay
            stuck for the whole episode and the others roll past the centre to different
            distances (tests/test_bullet.py).  A soft shell could not do this reproducibly:
            PyBullet's deformable contact made the outcome depend on the draws erratically
            (all seven episodes of one seed alike, of another all different).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
from scipy.spatial import ConvexHull

from .mesh import geodesic_sphere, write_obj


@dataclass(frozen=True)
class SoftBallParams:
    """``loadSoftBody`` parameters of one soft ball kind (mass-spring model)."""

    mass: float
    stiffness: float
    damping: float
    bending: float
    friction: float
    #: geodesic frequency of the mesh: 10 f^2 + 2 vertices (2: 42, 3: 92, 4: 162)
    frequency: int = 3
    margin: float = 0.004


SOFT_BALLS: dict[str, SoftBallParams] = {
    "sponge": SoftBallParams(mass=0.2, stiffness=1000.0, damping=0.1, bending=100.0, friction=1.0),
}


@dataclass(frozen=True)
class WaterBallParams:
    """The water ball: a thin elastic shell around a liquid fill that does not spin with it.

    Three bodies of one multibody: the fill's fixed part (the base, at the shell's centre), the
    shell (a sphere joined to the base by a free spherical joint: the fill exerts no torque about
    the centre) and the slosh mass (a pendulum from the centre through a damped spherical joint).
    """

    shell_mass: float = 0.2
    liquid_mass: float = 0.8
    #: the slosh pendulum's share of the liquid (the rest translates with the shell)
    slosh_fraction: float = 0.5
    #: its length [m]: sqrt(g / L) is the first slosh mode's angular frequency with the shell held
    slosh_length: float = 0.064
    #: its viscous damping relative to the fill's fixed part [N m s]
    slosh_damping: float = 0.002
    #: of the shell against the fence (the fence's restitution is 1: the product is this)
    restitution: float = 0.8
    lateral_friction: float = 1.0
    #: rolling resistance of the rubber shell [m]: the torque is this times the normal force
    rolling_friction: float = 0.0026
    spinning_friction: float = 1e-4

    def __post_init__(self) -> None:
        if not 0.0 < self.slosh_fraction < 1.0:  # a massless base would be a fixed one in PyBullet
            raise ValueError(f"slosh_fraction must lie in (0, 1), got {self.slosh_fraction}")


WATER_BALL = WaterBallParams()
#: The slosh pendulum's own inertia about its centre of mass, in units of ``m_1 L^2`` (a point
#: mass would leave its spin about the string undetermined)
SLOSH_OWN_INERTIA = 0.1


def water_rolling_acceleration(params: WaterBallParams, radius: float, tilt: float) -> float:
    """Steady acceleration of the water ball down a plate of ``tilt`` [rad]: the shell (mass
    ``m_s``, inertia ``I_s = 2/3 m_s r^2``) rolls, the fill (``m_l``) translates without rotating,
    so ``a = g (sin(theta) - (mu_r / r) cos(theta)) (m_s + m_l) / (m_s + m_l + I_s / r^2)``
    (``mu_r``: the rolling resistance; the rigid ball's ``5/7 g sin(theta)``, eqs. 3.3-3.5, is this
    with all mass in a solid sphere and no resistance).  Below ``atan(mu_r / r)`` it is a rolling
    ball's deceleration; a ball at rest there stays put."""
    m = params.shell_mass + params.liquid_mass
    drive = np.sin(tilt) - params.rolling_friction / radius * np.cos(tilt)
    return 9.81 * drive * m / (m + 2.0 / 3.0 * params.shell_mass)


def water_slosh_frequency(params: WaterBallParams) -> tuple[float, float]:
    """Angular frequency [rad/s] and damping ratio of the slosh on a level plate, the shell free to
    roll (no rolling resistance): eliminating the shell's position from the linearised Lagrangian
    of the rolling shell with the fill's fixed part (``M = m_s + m_0 + I_s / r^2``) and the
    pendulum (``m_1``, ``L``, own inertia ``I_1``) leaves one oscillator with inertia
    ``m_1 L^2 + I_1 - (m_1 L)^2 / (M + m_1)``, stiffness ``m_1 g L`` and damping ``c``."""
    m1 = params.slosh_fraction * params.liquid_mass
    L = params.slosh_length
    rolling = params.shell_mass + (params.liquid_mass - m1) + 2.0 / 3.0 * params.shell_mass
    inertia = m1 * L**2 * (1.0 + SLOSH_OWN_INERTIA) - (m1 * L) ** 2 / (rolling + m1)
    stiffness = m1 * 9.81 * L
    return float(np.sqrt(stiffness / inertia)), float(params.slosh_damping / (2.0 * np.sqrt(stiffness * inertia)))


def create_water_ball(client: int, radius: float, position: np.ndarray, velocity: np.ndarray,
                      spin: np.ndarray, params: WaterBallParams) -> int:
    """The water ball's multibody centred at ``position``: base = the fill's fixed part (no
    collision shape), link 0 = the shell (the sphere that touches the plate), link 1 = the
    slosh pendulum hanging straight down; the shell spins at ``spin``, the fill does not."""
    m_slosh = params.slosh_fraction * params.liquid_mass
    m_fixed = params.liquid_mass - m_slosh
    L = params.slosh_length
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=client)
    visual = p.createVisualShape(p.GEOM_SPHERE, radius=radius, rgbaColor=[0.2, 0.5, 0.9, 1], physicsClientId=client)
    body = p.createMultiBody(
        baseMass=m_fixed, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1, basePosition=list(position),
        linkMasses=[params.shell_mass, m_slosh], linkCollisionShapeIndices=[shape, -1],
        linkVisualShapeIndices=[visual, -1], linkPositions=[[0.0, 0.0, 0.0]] * 2,
        linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * 2, linkInertialFramePositions=[[0.0, 0.0, 0.0], [0.0, 0.0, -L]],
        linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * 2, linkParentIndices=[0, 0],
        linkJointTypes=[p.JOINT_SPHERICAL] * 2, linkJointAxis=[[0.0, 0.0, 1.0]] * 2, physicsClientId=client)
    inertia = {-1: 0.4 * m_fixed * radius**2, 0: 2.0 / 3.0 * params.shell_mass * radius**2,
               1: SLOSH_OWN_INERTIA * m_slosh * L**2}
    for link, i in inertia.items():
        p.changeDynamics(body, link, localInertiaDiagonal=[i] * 3, linearDamping=0.0, angularDamping=0.0,
                         jointDamping=params.slosh_damping if link == 1 else 0.0, physicsClientId=client)
    p.changeDynamics(body, 0, lateralFriction=params.lateral_friction, rollingFriction=params.rolling_friction,
                     spinningFriction=params.spinning_friction, restitution=params.restitution,
                     physicsClientId=client)
    for link in (0, 1):
        p.setJointMotorControlMultiDof(body, link, p.POSITION_CONTROL, targetPosition=[0.0, 0.0, 0.0, 1.0],
                                       targetVelocity=[0.0, 0.0, 0.0], positionGain=0.0, velocityGain=0.0,
                                       force=[0.0, 0.0, 0.0], physicsClientId=client)
    p.resetBaseVelocity(body, list(velocity), [0.0, 0.0, 0.0], physicsClientId=client)
    p.resetJointStateMultiDof(body, 0, [0.0, 0.0, 0.0, 1.0], list(spin), physicsClientId=client)
    return body


#: The rigid balls (sphere and rice): mass [kg], lateral, rolling and spinning friction, restitution.
RIGID_BALL = dict(mass=0.5, lateral_friction=1.0, rolling_friction=1e-6, spinning_friction=1e-4, restitution=0.0)
#: Every ball kind of the plant.
BALL_KINDS = ("rigid", "rice", "water") + tuple(SOFT_BALLS)
#: The rice balloon: points drawn uniformly on the sphere per reset; their hull's faces are the lumps.
RICE_POINTS = 300


def _rigid_ball_body(client: int, shape: int, visual: int, position, inertia: float | None = None) -> int:
    """A :data:`RIGID_BALL` body of collision ``shape`` at ``position``, without velocity damping
    (``inertia``: its diagonal, when PyBullet's own from the shape is not the ball's)."""
    body = p.createMultiBody(baseMass=RIGID_BALL["mass"], baseCollisionShapeIndex=shape,
                             baseVisualShapeIndex=visual, basePosition=list(position), physicsClientId=client)
    extra = {} if inertia is None else {"localInertiaDiagonal": [inertia] * 3}
    p.changeDynamics(body, -1, lateralFriction=RIGID_BALL["lateral_friction"],
                     rollingFriction=RIGID_BALL["rolling_friction"],
                     spinningFriction=RIGID_BALL["spinning_friction"],
                     restitution=RIGID_BALL["restitution"], linearDamping=0.0, angularDamping=0.0,
                     physicsClientId=client, **extra)
    return body


def create_rigid_ball(client: int, radius: float, position: np.ndarray) -> int:
    """A rigid sphere (inertia 2/5 m r^2) with no velocity damping."""
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=client)
    visual = p.createVisualShape(p.GEOM_SPHERE, radius=radius, rgbaColor=[0.9, 0.4, 0.1, 1], physicsClientId=client)
    return _rigid_ball_body(client, shape, visual, position)


def lumpy_ball_points(radius: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """:data:`RICE_POINTS` points drawn uniformly on the sphere of ``radius`` and the triangles of
    their convex hull (outward or not: PyBullet takes the hull of the points, the visual the faces)."""
    v = rng.standard_normal((RICE_POINTS, 3))
    v = radius * v / np.linalg.norm(v, axis=1, keepdims=True)
    return v, ConvexHull(v).simplices


def create_lumpy_ball(client: int, radius: float, position: np.ndarray, rng: np.random.Generator) -> int:
    """The rice balloon, its sphere centre above ``position`` so that its lowest point is where a
    sphere's would be; inertia 2/5 m r^2."""
    v, f = lumpy_ball_points(radius, rng)
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=v.tolist(), physicsClientId=client)
    visual = p.createVisualShape(p.GEOM_MESH, vertices=v.tolist(), indices=f.reshape(-1).tolist(),
                                 rgbaColor=[0.95, 0.9, 0.7, 1], physicsClientId=client)
    pos = np.asarray(position, dtype=float).copy()
    pos[2] += -v[:, 2].min() - radius
    return _rigid_ball_body(client, shape, visual, pos, inertia=0.4 * RIGID_BALL["mass"] * radius**2)


def create_soft_ball(client: int, kind: str, radius: float, position: np.ndarray,
                     workdir: Path, mesh_frequency: int | None = None) -> int:
    """Load a soft ball of ``kind`` (a geodesic-sphere shell) centred at ``position``; its mesh
    at geodesic frequency ``mesh_frequency`` (default: the kind's own)."""
    params = SOFT_BALLS[kind]
    v, f = geodesic_sphere(params.frequency if mesh_frequency is None else mesh_frequency, radius)
    # one file per process: forked evaluation workers share the plant's folder and load at once
    path = write_obj(Path(workdir) / f"{kind}_ball_{os.getpid()}.obj", v, f)
    pos = np.asarray(position, dtype=float).copy()
    pos[2] += -v[:, 2].min() - radius      # the lowest vertex where a sphere's lowest point would be
    body = p.loadSoftBody(
        str(path), basePosition=list(pos), baseOrientation=[0.0, 0.0, 0.0, 1.0], scale=1.0, mass=params.mass,
        collisionMargin=params.margin, useMassSpring=1, useBendingSprings=1, useNeoHookean=0,
        springElasticStiffness=params.stiffness, springDampingStiffness=params.damping,
        springBendingStiffness=params.bending, frictionCoeff=params.friction,
        useSelfCollision=0, useFaceContact=1, physicsClientId=client)
    return body


def soft_vertices(client: int, body: int) -> np.ndarray:
    """World coordinates ``(V, 3)`` of a soft body's simulation-mesh vertices."""
    _, verts = p.getMeshData(body, flags=p.MESH_DATA_SIMULATION_MESH, physicsClientId=client)
    return np.asarray(verts, dtype=float)


@dataclass(frozen=True)
class Ball:
    """A ball in the world: its body and whether its centre is a soft mesh's centroid."""

    client: int
    body: int
    soft: bool

    def centre(self) -> tuple[np.ndarray, np.ndarray | None]:
        """World position of the centre and, for a soft ball, its vertices ``(V, 3)`` (else ``None``)."""
        if self.soft:
            verts = soft_vertices(self.client, self.body)
            return verts.mean(axis=0), verts
        pos, _ = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return np.asarray(pos, dtype=float), None


def place_ball(client: int, kind: str, radius: float, centre: np.ndarray, rot: np.ndarray, velocity: np.ndarray,
               workdir: Path, rng: np.random.Generator, mesh_frequency: int | None = None) -> Ball:
    """A ball of ``kind`` at ``centre`` moving at ``velocity (2,)`` in the coordinates of the
    plate of rotation ``rot``; a rigid ball rolls (spin ``n x v / r``), so does the water ball's
    shell (its fill moves along without spinning), a soft one slides (its mesh at
    ``mesh_frequency``, default the kind's own)."""
    v_world = rot @ np.array([velocity[0], velocity[1], 0.0])
    w_world = np.cross(rot[:, 2], v_world) / radius
    if kind == "water":
        return Ball(client, create_water_ball(client, radius, centre, v_world, w_world, WATER_BALL), False)
    if kind in SOFT_BALLS:
        body = create_soft_ball(client, kind, radius, centre, workdir, mesh_frequency)
        if np.any(velocity):
            p.resetBaseVelocity(body, linearVelocity=list(v_world), physicsClientId=client)
        return Ball(client, body, True)
    body = (create_lumpy_ball(client, radius, centre, rng) if kind == "rice"
            else create_rigid_ball(client, radius, centre))
    p.resetBaseVelocity(body, list(v_world), list(w_world), physicsClientId=client)
    return Ball(client, body, False)
