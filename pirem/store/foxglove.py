"""Foxglove 3D scene of the ball-and-plate system (``foxglove.SceneUpdate`` / ``FrameTransform``).

The plate frame ``"plate"`` is the child of the world frame: its origin is the plate's
pivot at the centre of its top surface, and its orientation is the rotation about world
x by ``theta_x`` followed by the rotation about world y by ``theta_y``
(``R = R_y(theta_y) R_x(theta_x)``, PyBullet's Euler convention).  Plate and fence are
drawn in the plate frame and follow it; the ball is drawn at its world position.

On the KUKA mount the scene also holds the arm (:class:`pirem.systems.poses.ArmPoses`): every link has its
own frame, a child of the world frame published on /tf with the link's measured pose,
and an entity ``arm/<link>`` locked to that frame (a cylinder along the link).

The messages are built as JSON-ready dicts (what the store writes, validated by
Foxglove's published JSON schemas ``schemas/foxglove.*.json``); the live view turns them
into the official SDK's typed messages (:func:`pirem.store.live.typed_scene_update`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..systems.poses import ArmPoses, tilt_quaternion

#: Name of the child frame published on /tf.
PLATE_FRAME = "plate"

_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_PLATE_COLOR = {"r": 0.55, "g": 0.57, "b": 0.6, "a": 1.0}
_FENCE_COLOR = {"r": 0.3, "g": 0.32, "b": 0.36, "a": 1.0}
_BALL_COLOR = {"r": 0.95, "g": 0.5, "b": 0.1, "a": 1.0}
_ARM_COLOR = {"r": 0.93, "g": 0.47, "b": 0.15, "a": 1.0}
_FLANGE_COLOR = {"r": 0.25, "g": 0.25, "b": 0.27, "a": 1.0}


@dataclass
class BallPlateScene:
    """Geometry (m) and per-step poses of one ball-and-plate rollout.

    ``ball_position`` holds world positions ``(T+1, 3)``, ``plate_tilt`` the tilts
    ``[theta_x, theta_y]`` in rad ``(T+1, 2)``.
    """

    ball_radius: float
    plate_half_extents: tuple[float, float]
    fence_height: float
    ball_position: np.ndarray
    plate_tilt: np.ndarray
    frame_id: str = "world"
    plate_thickness: float = 0.01
    fence_thickness: float = 0.01
    arm: ArmPoses | None = None

    @property
    def steps(self) -> int:
        """Number of poses, T+1."""
        return int(np.asarray(self.ball_position).shape[0])


def stamp(timestamp_ns: int) -> dict[str, int]:
    """Foxglove ``time`` ``{sec, nsec}`` of a non-negative time in nanoseconds."""
    sec, nsec = divmod(int(timestamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _cube(center: tuple[float, float, float], size: tuple[float, float, float],
          color: dict[str, float]) -> dict[str, Any]:
    return {"pose": {"position": _vec(*center), "orientation": dict(_IDENTITY)},
            "size": _vec(*size), "color": dict(color)}


def _entity(entity_id: str, frame_id: str, time: dict[str, int], frame_locked: bool,
            cubes: list | None = None, spheres: list | None = None,
            cylinders: list | None = None) -> dict[str, Any]:
    return {"timestamp": time, "frame_id": frame_id, "id": entity_id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked, "metadata": [],
            "arrows": [], "cubes": cubes or [], "spheres": spheres or [], "cylinders": cylinders or [],
            "lines": [], "triangles": [], "texts": [], "models": []}


def _z_onto(direction: np.ndarray) -> dict[str, float]:
    """Quaternion of the shortest rotation taking +z onto the unit vector ``direction``."""
    x, y, z = (float(v) for v in direction)
    if z < -1.0 + 1e-12:
        return {"x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0}
    q = np.array([-y, x, 0.0, 1.0 + z])
    q /= np.linalg.norm(q)
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _tube(end: np.ndarray, radius: float, color: dict[str, float]) -> dict[str, Any]:
    """``CylinderPrimitive`` of ``radius`` from the frame origin to ``end``."""
    end = np.asarray(end, dtype=float)
    length = float(np.linalg.norm(end))
    return {"pose": {"position": _vec(*(end / 2.0)), "orientation": _z_onto(end / length)},
            "size": _vec(2 * radius, 2 * radius, length), "bottom_scale": 1.0, "top_scale": 1.0,
            "color": dict(color)}


def _arm_entities(arm: ArmPoses, time: dict[str, int]) -> list[dict[str, Any]]:
    last = len(arm.links) - 1
    return [_entity(f"arm/{name}", name, time, True,
                    cylinders=[_tube(arm.tube_end[i], float(arm.radius[i]),
                                     _FLANGE_COLOR if i == last else _ARM_COLOR)])
            for i, name in enumerate(arm.links)]


def scene_update(scene: BallPlateScene, step: int, timestamp: int) -> dict[str, Any]:
    """``foxglove.SceneUpdate`` of ``step`` at ``timestamp`` (ns): plate, fence, ball (and arm).

    A non-finite ball position deletes the ball entity instead of drawing it.
    """
    time = stamp(timestamp)
    hx, hy = (float(h) for h in scene.plate_half_extents)
    th, ft, fh = scene.plate_thickness, scene.fence_thickness, scene.fence_height
    plate = _cube((0.0, 0.0, -th / 2.0), (2 * hx, 2 * hy, th), _PLATE_COLOR)
    fence = [
        _cube((hx + ft / 2.0, 0.0, fh / 2.0), (ft, 2 * (hy + ft), fh), _FENCE_COLOR),
        _cube((-hx - ft / 2.0, 0.0, fh / 2.0), (ft, 2 * (hy + ft), fh), _FENCE_COLOR),
        _cube((0.0, hy + ft / 2.0, fh / 2.0), (2 * hx, ft, fh), _FENCE_COLOR),
        _cube((0.0, -hy - ft / 2.0, fh / 2.0), (2 * hx, ft, fh), _FENCE_COLOR),
    ]
    entities = [_entity("plate", PLATE_FRAME, time, True, cubes=[plate]),
                _entity("fence", PLATE_FRAME, time, True, cubes=fence)]
    if scene.arm is not None:
        entities += _arm_entities(scene.arm, time)
    deletions = []
    ball = np.asarray(scene.ball_position[step], dtype=float)
    if np.all(np.isfinite(ball)):
        d = 2.0 * scene.ball_radius
        sphere = {"pose": {"position": _vec(*ball), "orientation": dict(_IDENTITY)},
                  "size": _vec(d, d, d), "color": dict(_BALL_COLOR)}
        entities.append(_entity("ball", scene.frame_id, time, False, spheres=[sphere]))
    else:
        deletions.append({"timestamp": time, "type": 0, "id": "ball"})
    return {"deletions": deletions, "entities": entities}


def frame_transform(scene: BallPlateScene, step: int, timestamp: int) -> dict[str, Any]:
    """``foxglove.FrameTransform`` world -> plate of ``step`` at ``timestamp`` (ns)."""
    theta_x, theta_y = (float(a) for a in np.asarray(scene.plate_tilt[step], dtype=float))
    return {"timestamp": stamp(timestamp), "parent_frame_id": scene.frame_id,
            "child_frame_id": PLATE_FRAME, "translation": _vec(0.0, 0.0, 0.0),
            "rotation": tilt_quaternion(theta_x, theta_y)}


def frame_transforms(scene: BallPlateScene, step: int, timestamp: int) -> list[dict[str, Any]]:
    """The ``foxglove.FrameTransform`` messages of ``step``: world -> plate, then world -> each
    arm link; a frame whose pose is not finite at ``step`` is left out."""
    out = []
    if np.all(np.isfinite(np.asarray(scene.plate_tilt[step], dtype=float))):
        out.append(frame_transform(scene, step, timestamp))
    arm = scene.arm
    if arm is not None:
        for i, name in enumerate(arm.links):
            pos, quat = arm.position[step, i], arm.orientation[step, i]
            if np.all(np.isfinite(pos)) and np.all(np.isfinite(quat)):
                out.append({"timestamp": stamp(timestamp), "parent_frame_id": scene.frame_id,
                            "child_frame_id": name, "translation": _vec(*pos),
                            "rotation": {"x": float(quat[0]), "y": float(quat[1]), "z": float(quat[2]),
                                         "w": float(quat[3])}})
    return out

