"""Replay a stored ball-and-plate rollout in PyBullet: its own window or offscreen frames.

The scene is rebuilt from what the store holds (ball positions and plate tilts per
step, plate and ball geometry from the spec); no physics is simulated, every body is
placed where the recording says.  Offscreen frames use PyBullet's TinyRenderer, so no
display or GPU is needed.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterator

import numpy as np
import pybullet as p

from ...store.foxglove import tilt_quaternion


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

    @classmethod
    def build(cls, client: int, half_extent: float, fence_height: float, ball_radius: float) -> "ReplayScene":
        def box(half, rgba):
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
            return p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, physicsClientId=client)

        plate = box([half_extent, half_extent, 0.01], [0.75, 0.65, 0.45, 1.0])
        fences = []
        h = max(fence_height, 0.005) / 2
        for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            half = [0.01, half_extent, h] if sx else [half_extent, 0.01, h]
            offset = np.array([sx * half_extent, sy * half_extent, 0.01 + h])
            fences.append((box(half, [0.55, 0.4, 0.25, 1.0]), offset))
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=ball_radius, rgbaColor=[0.9, 0.3, 0.2, 1.0],
                                  physicsClientId=client)
        ball = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, physicsClientId=client)
        return cls(client, plate, fences, ball)

    def place(self, ball_position: np.ndarray, tilt: np.ndarray) -> None:
        """Put the bodies where step ``k`` of the recording has them."""
        q = plate_quaternion(tilt)
        rot = np.asarray(p.getMatrixFromQuaternion(q)).reshape(3, 3)
        p.resetBasePositionAndOrientation(self.plate, [0, 0, 0], q, physicsClientId=self.client)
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


def render_frames(ball_position: np.ndarray, tilt: np.ndarray, half_extent: float, fence_height: float,
                  ball_radius: float, width: int = 480, height: int = 360) -> Iterator[np.ndarray]:
    """RGB frames ``(height, width, 3)`` uint8, one per recorded step (TinyRenderer)."""
    client = _connect(gui=False)
    try:
        scene = ReplayScene.build(client, half_extent, fence_height, ball_radius)
        view = p.computeViewMatrixFromYawPitchRoll([0, 0, 0], 2.2 * half_extent + 0.8, 35, -45, 0, 2,
                                                   physicsClientId=client)
        proj = p.computeProjectionMatrixFOV(55, width / height, 0.05, 20.0, physicsClientId=client)
        for pos, th in zip(ball_position, tilt):
            scene.place(pos, th)
            _, _, rgba, _, _ = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER,
                                                physicsClientId=client)
            yield np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
    finally:
        p.disconnect(client)


def show(ball_position: np.ndarray, tilt: np.ndarray, half_extent: float, fence_height: float,
         ball_radius: float, dt: float) -> None:
    """Play the recording in PyBullet's own window at real time."""
    client = _connect(gui=True)
    try:
        scene = ReplayScene.build(client, half_extent, fence_height, ball_radius)
        for pos, th in zip(ball_position, tilt):
            scene.place(pos, th)
            time.sleep(dt)
    finally:
        p.disconnect(client)
