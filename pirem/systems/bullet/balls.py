"""Ball kinds of the PyBullet plant: a rigid sphere and three mass-spring soft balls.

The soft balls are geodesic-sphere shells (generated in code, written as OBJ to a
temporary directory) loaded with ``loadSoftBody(useMassSpring=1, useBendingSprings=1)``
into a deformable world.  They roll slower than the rigid ball: a shell rolls like a
hollow sphere (``a = 3/5 g sin theta``), its facets give it a small threshold tilt and
it deforms at the contact, which dissipates.

Tuning (1 kHz physics; ``benchmarks/bullet.py``): the mass-spring model explodes when
``(k / m) dt^2`` exceeds ~0.005 (k spring stiffness, m ball mass), spring damping makes
the implicit solve expensive, and the cost grows with the vertex count (162 vertices:
~0.7-0.85 CPU s per simulated second, 92: ~0.35, 42: ~0.2).  Hence 92 vertices for the
sponge and water ball, 42 (faceted, sticky) for the rice balloon.

``sponge``  0.2 kg, k = 1000, damped: consistent; ~45 % of 5/7 g sin(theta) at 5 deg,
            ~70 % at 10 deg (threshold ~1.5 deg); rebounds off the fence at ~60 %.
``water``   1 kg, k = 4000, nearly undamped: heavier and livelier (~65 % of the
            rigid ball's acceleration, wobbles and rebounds).
``rice``    42-vertex, soft, lossy, high-friction shell with a flattened contact patch:
            stays put at 2 deg; every reset draws its stiffness, friction, flattening,
            bumpy vertex radii and yaw from the rng, so the same policy gives very
            different trajectories at 5-8 deg (stuck, halfway, far; thesis fig. 3.12).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pybullet as p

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
    #: rice only: relative spread of stiffness/friction and of the vertex radii per reset
    randomness: float = 0.0
    #: fraction of the radius cut off at the bottom (flat contact patch), before randomness
    flatten: float = 0.0


SOFT_BALLS: dict[str, SoftBallParams] = {
    "sponge": SoftBallParams(mass=0.2, stiffness=1000.0, damping=0.1, bending=100.0, friction=1.0),
    "water": SoftBallParams(mass=1.0, stiffness=4000.0, damping=0.02, bending=300.0, friction=0.8),
    "rice": SoftBallParams(mass=0.5, stiffness=400.0, damping=0.1, bending=40.0, friction=1.2,
                           frequency=2, randomness=0.25, flatten=0.06),
}

#: Rigid sphere: mass [kg], lateral, rolling and spinning friction, restitution.
RIGID_BALL = dict(mass=0.5, lateral_friction=1.0, rolling_friction=1e-6, spinning_friction=1e-4, restitution=0.0)


def create_rigid_ball(client: int, radius: float, position: np.ndarray) -> int:
    """A rigid sphere (inertia 2/5 m r^2) with no velocity damping."""
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=client)
    visual = p.createVisualShape(p.GEOM_SPHERE, radius=radius, rgbaColor=[0.9, 0.4, 0.1, 1], physicsClientId=client)
    body = p.createMultiBody(baseMass=RIGID_BALL["mass"], baseCollisionShapeIndex=shape,
                             baseVisualShapeIndex=visual, basePosition=list(position), physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=RIGID_BALL["lateral_friction"],
                     rollingFriction=RIGID_BALL["rolling_friction"],
                     spinningFriction=RIGID_BALL["spinning_friction"],
                     restitution=RIGID_BALL["restitution"], linearDamping=0.0, angularDamping=0.0,
                     physicsClientId=client)
    return body


def soft_ball_mesh(params: SoftBallParams, radius: float, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere vertices/faces, flattened at the bottom and (rice) randomly bumpy."""
    v, f = geodesic_sphere(params.frequency, radius)
    if params.randomness > 0.0 and rng is not None:
        v = v * (1.0 + 0.25 * params.randomness * rng.uniform(-1.0, 1.0, size=(len(v), 1)))
    if params.flatten > 0.0:
        flat = params.flatten * (rng.uniform(0.8, 1.6) if (rng is not None and params.randomness > 0) else 1.0)
        v[:, 2] = np.maximum(v[:, 2], -radius * (1.0 - flat))
    return v, f


def create_soft_ball(client: int, kind: str, radius: float, position: np.ndarray, workdir: Path,
                     rng: np.random.Generator | None) -> tuple[int, SoftBallParams]:
    """Load a soft ball of ``kind`` centred at ``position``; returns (body id, drawn parameters)."""
    params = SOFT_BALLS[kind]
    orientation = [0.0, 0.0, 0.0, 1.0]
    if params.randomness > 0.0 and rng is not None:
        r = params.randomness
        params = replace(params, stiffness=params.stiffness * rng.uniform(1 - r, 1 + r),
                         friction=params.friction * rng.uniform(1 - r, 1 + r))
        yaw = rng.uniform(-np.pi, np.pi)
        orientation = list(p.getQuaternionFromEuler([0.0, 0.0, yaw]))
    v, f = soft_ball_mesh(SOFT_BALLS[kind], radius, rng)
    bottom = -v[:, 2].min()
    path = write_obj(Path(workdir) / f"{kind}_ball.obj", v, f)
    pos = np.asarray(position, dtype=float).copy()
    pos[2] += bottom - radius
    body = p.loadSoftBody(
        str(path), basePosition=list(pos), baseOrientation=orientation, scale=1.0, mass=params.mass,
        collisionMargin=params.margin, useMassSpring=1, useBendingSprings=1, useNeoHookean=0,
        springElasticStiffness=params.stiffness, springDampingStiffness=params.damping,
        springBendingStiffness=params.bending, frictionCoeff=params.friction,
        useSelfCollision=0, useFaceContact=1, physicsClientId=client)
    return body, params


def soft_vertices(client: int, body: int) -> np.ndarray:
    """World coordinates ``(V, 3)`` of a soft body's simulation-mesh vertices."""
    _, verts = p.getMeshData(body, flags=p.MESH_DATA_SIMULATION_MESH, physicsClientId=client)
    return np.asarray(verts, dtype=float)
