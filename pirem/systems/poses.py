"""Poses of the plate and of the arm that holds it, as the scene and the replay draw them."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ArmPoses", "tilt_quaternion"]


@dataclass
class ArmPoses:
    """Link frames of the arm holding the plate, per step.

    ``links`` names the L frames; ``position (T+1, L, 3)`` and ``orientation (T+1, L, 4)``
    (quaternions ``[x, y, z, w]``) place them in the scene's world frame (NaN: unknown);
    ``tube_end (L, 3)`` is the end of the cylinder of radius ``radius[l]`` drawn from each
    link's origin, in the link's frame.
    """

    links: tuple[str, ...]
    position: np.ndarray
    orientation: np.ndarray
    tube_end: np.ndarray
    radius: np.ndarray


def tilt_quaternion(theta_x: float, theta_y: float) -> dict[str, float]:
    """Quaternion ``{x, y, z, w}`` of the plate orientation ``R_y(theta_x) R_x(-theta_y)``.

    The convention of the PyBullet plant (``pirem.systems.bullet.plant.tilt_rotation``):
    a positive ``theta_x`` lowers the +x edge, so the ball accelerates along +x; the
    same for ``theta_y`` and +y.
    """
    sa, ca = np.sin(theta_x / 2.0), np.cos(theta_x / 2.0)
    sb, cb = np.sin(-theta_y / 2.0), np.cos(-theta_y / 2.0)
    return {"x": float(ca * sb), "y": float(sa * cb), "z": float(-sa * sb), "w": float(ca * cb)}
