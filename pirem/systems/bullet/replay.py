"""Replay a stored ball-and-plate rollout in PyBullet: its own window or offscreen frames.

The scene is rebuilt from what the store holds (ball positions and plate tilts per
step, plate and ball geometry from the spec); no physics is simulated, every body is
placed where the recording says.  On the KUKA mount the iiwa of PyBullet's URDF (with
its meshes) is drawn at the recorded joint angles, its base placed so that the flange
holds the plate where the recording has it.  Offscreen frames use PyBullet's
TinyRenderer, so no display or GPU is needed.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterator

import numpy as np
import pybullet as p

from ..poses import tilt_quaternion
from .iiwa import urdf_path
from .mount import PLATE_THICKNESS


@dataclass
class ArmRecord:
    """The KUKA arm of a recording: joint angles ``(T+1, 7)`` and the world position of the
    plate's top centre ``(T+1, 3)`` per step."""

    joint_angles: np.ndarray
    plate_position: np.ndarray


def plate_quaternion(tilt: np.ndarray) -> list[float]:
    """Plate orientation ``[x, y, z, w]`` for tilts ``[theta_x, theta_y]`` (the plant's convention)."""
    q = tilt_quaternion(float(tilt[0]), float(tilt[1]))
    return [q["x"], q["y"], q["z"], q["w"]]


@dataclass
class ReplayScene:
    """Visual-only bodies of plate, fence and ball in one PyBullet client."""

    client: int
    plate: int
    fences: list[tuple[int, np.ndarray]]
    ball: int
    plate_offset: np.ndarray
    arm: int | None = None

    @classmethod
    def build(cls, client: int, half_extent: float, fence_height: float, ball_radius: float,
              arm: bool = False) -> "ReplayScene":
        def box(half, rgba):
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
            return p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, physicsClientId=client)

        half_thickness = PLATE_THICKNESS / 2 if arm else 0.01
        plate = box([half_extent, half_extent, half_thickness], [0.75, 0.65, 0.45, 1.0])
        fences = []
        h = max(fence_height, 0.005) / 2
        for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            half = [0.01, half_extent, h] if sx else [half_extent, 0.01, h]
            offset = np.array([sx * half_extent, sy * half_extent, 0.01 + h])
            fences.append((box(half, [0.55, 0.4, 0.25, 1.0]), offset))
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=ball_radius, rgbaColor=[0.9, 0.3, 0.2, 1.0],
                                  physicsClientId=client)
        ball = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, physicsClientId=client)
        body = p.loadURDF(str(urdf_path()), useFixedBase=True, physicsClientId=client) if arm else None
        offset = np.array([0.0, 0.0, -half_thickness if arm else 0.0])
        return cls(client, plate, fences, ball, offset, body)

    def place(self, ball_position: np.ndarray, tilt: np.ndarray, joint_angles: np.ndarray | None = None,
              plate_position: np.ndarray | None = None) -> None:
        """Put the bodies where step ``k`` of the recording has them (the arm, if built, at
        ``joint_angles`` with its base shifted by ``-plate_position``)."""
        q = plate_quaternion(tilt)
        rot = np.asarray(p.getMatrixFromQuaternion(q)).reshape(3, 3)
        p.resetBasePositionAndOrientation(self.plate, (rot @ self.plate_offset).tolist(), q,
                                          physicsClientId=self.client)
        if (self.arm is not None and joint_angles is not None and np.all(np.isfinite(joint_angles))
                and np.all(np.isfinite(plate_position))):
            p.resetBasePositionAndOrientation(self.arm, (-np.asarray(plate_position, float)).tolist(), [0, 0, 0, 1],
                                              physicsClientId=self.client)
            for j, angle in enumerate(joint_angles):
                p.resetJointState(self.arm, j, float(angle), physicsClientId=self.client)
        for body, offset in self.fences:
            p.resetBasePositionAndOrientation(body, (rot @ offset).tolist(), q, physicsClientId=self.client)
        if np.all(np.isfinite(ball_position)):
            p.resetBasePositionAndOrientation(self.ball, np.asarray(ball_position, float).tolist(), [0, 0, 0, 1],
                                              physicsClientId=self.client)


def _connect(gui: bool) -> int:
    client = p.connect(p.GUI if gui else p.DIRECT)
    if client < 0:
        raise RuntimeError("PyBullet could not open a window (no display?); use --video or --frames instead")
    return client


def arm_record(extras: dict) -> ArmRecord | None:
    """The arm of a stored KUKA rollout's extras (T+1 poses, as the stored scene), or None
    when the rollout has no ``joint_angles`` record (runs stored before it was recorded)."""
    q, origin = extras.get("joint_angles"), extras.get("plate_position")
    if q is None or origin is None or len(q) == 0:
        return None
    q, origin = np.asarray(q, float), np.asarray(origin, float)
    return ArmRecord(np.concatenate([q[:1], q]), np.concatenate([origin[:1], origin]))


def _arm_steps(arm: ArmRecord | None, steps: int) -> list[tuple[np.ndarray | None, np.ndarray | None]]:
    if arm is None:
        return [(None, None)] * steps
    return list(zip(np.asarray(arm.joint_angles, float), np.asarray(arm.plate_position, float)))


def render_frames(ball_position: np.ndarray, tilt: np.ndarray, half_extent: float, fence_height: float,
                  ball_radius: float, width: int = 480, height: int = 360,
                  arm: ArmRecord | None = None) -> Iterator[np.ndarray]:
    """RGB frames ``(height, width, 3)`` uint8, one per recorded step (TinyRenderer); with
    ``arm`` the KUKA arm holds the plate."""
    client = _connect(gui=False)
    try:
        scene = ReplayScene.build(client, half_extent, fence_height, ball_radius, arm=arm is not None)
        if arm is None:
            view = p.computeViewMatrixFromYawPitchRoll([0, 0, 0], 2.2 * half_extent + 0.8, 35, -45, 0, 2,
                                                       physicsClientId=client)
        else:
            view = p.computeViewMatrixFromYawPitchRoll([-0.2, 0, -0.4], 2.2 * half_extent + 1.0, 40, -25, 0, 2,
                                                       physicsClientId=client)
        proj = p.computeProjectionMatrixFOV(55, width / height, 0.05, 20.0, physicsClientId=client)
        for pos, th, (q, origin) in zip(ball_position, tilt, _arm_steps(arm, len(tilt))):
            scene.place(pos, th, q, origin)
            _, _, rgba, _, _ = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER,
                                                physicsClientId=client)
            yield np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
    finally:
        p.disconnect(client)


def show(ball_position: np.ndarray, tilt: np.ndarray, half_extent: float, fence_height: float,
         ball_radius: float, dt: float, arm: ArmRecord | None = None) -> None:
    """Play the recording in PyBullet's own window at real time."""
    client = _connect(gui=True)
    try:
        scene = ReplayScene.build(client, half_extent, fence_height, ball_radius, arm=arm is not None)
        for pos, th, (q, origin) in zip(ball_position, tilt, _arm_steps(arm, len(tilt))):
            scene.place(pos, th, q, origin)
            time.sleep(dt)
    finally:
        p.disconnect(client)
