"""Ball kinds of the PyBullet plant: a rigid sphere, two mass-spring soft balls and a lumpy
rigid rice balloon.

The soft balls are geodesic-sphere shells (generated in code, written as OBJ to a
temporary directory) loaded with ``loadSoftBody(useMassSpring=1, useBendingSprings=1)``
into a deformable world.  They roll slower than the rigid ball: a shell rolls like a
hollow sphere (``a = 3/5 g sin theta``), its facets give it a small threshold tilt and
it deforms at the contact, which dissipates.

Tuning (1 kHz physics; ``benchmarks/bullet.py``): the mass-spring model explodes when
``(k / m) dt^2`` exceeds ~0.005 (k spring stiffness, m ball mass), spring damping makes
the implicit solve expensive, and the cost grows with the vertex count (162 vertices:
~0.7-0.85 CPU s per simulated second, 92: ~0.35, 42: ~0.2).  Hence 92 vertices.

Breakaway: set down on a tilted plate the sponge rolls at 2 deg, but settled on a level
plate that then tilts slowly (3 deg/s) it stays put up to ~3.9 deg (water: ~1.9 deg) before
rolling away (first centimetre), at the centre as at 0.6 m (the plate is effectively
immovable, ``mount.PLATE_MASS_SCALE``).  This is PyBullet's deformable contact, not a
parameter of ours; the learning has to cope.

``sponge``  0.2 kg, k = 1000, damped: consistent; ~45 % of 5/7 g sin(theta) at 5 deg,
            ~70 % at 10 deg (threshold ~1.5 deg); rebounds off the fence at ~60 %.
``water``   1 kg, k = 4000, nearly undamped, bending stiffness 1000 (a rubber shell that
            keeps its round shape): heavier and livelier (0.5-0.7 times the rigid ball's
            acceleration at 2-6 deg, wobbles and rebounds).  With a bending stiffness of 300
            its contact patch held it on the KUKA plate up to ~10 deg; with 1000 it breaks
            away at ~3.5-4 deg, like the sponge.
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
    "water": SoftBallParams(mass=1.0, stiffness=4000.0, damping=0.02, bending=1000.0, friction=0.8),
}

#: The rigid balls (sphere and rice): mass [kg], lateral, rolling and spinning friction, restitution.
RIGID_BALL = dict(mass=0.5, lateral_friction=1.0, rolling_friction=1e-6, spinning_friction=1e-4, restitution=0.0)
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
                     workdir: Path) -> int:
    """Load a soft ball of ``kind`` (a geodesic-sphere shell) centred at ``position``."""
    params = SOFT_BALLS[kind]
    v, f = geodesic_sphere(params.frequency, radius)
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
               workdir: Path, rng: np.random.Generator) -> Ball:
    """A ball of ``kind`` at ``centre`` moving at ``velocity (2,)`` in the coordinates of the
    plate of rotation ``rot``; a rigid ball rolls (spin ``n x v / r``), a soft one slides."""
    if kind in SOFT_BALLS:
        body = create_soft_ball(client, kind, radius, centre, workdir)
        if np.any(velocity):
            p.resetBaseVelocity(body, linearVelocity=list(rot @ np.array([velocity[0], velocity[1], 0.0])),
                                physicsClientId=client)
        return Ball(client, body, True)
    body = (create_lumpy_ball(client, radius, centre, rng) if kind == "rice"
            else create_rigid_ball(client, radius, centre))
    v_world = rot @ np.array([velocity[0], velocity[1], 0.0])
    w_world = np.cross(rot[:, 2], v_world) / radius
    p.resetBaseVelocity(body, list(v_world), list(w_world), physicsClientId=client)
    return Ball(client, body, False)
