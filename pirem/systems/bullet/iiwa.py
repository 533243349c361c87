"""Forward kinematics and drawable geometry of the KUKA LBR iiwa of the KUKA mount.

Read from PyBullet's bundled ``kuka_iiwa/model.urdf`` (the arm the plant loads): the
seven revolute joints' fixed origins (``xyz``, ``rpy``) and axes.  The pose of link
``i`` is the product of the joint transforms ``T_j = origin_j * Rot(axis_j, q_j)`` up
to joint ``i``, with ``link_0`` at the world origin (the plant's fixed base).  Each link
is drawn as a cylinder from its frame origin to the next joint's origin (the iiwa's
links are tubes of about 6.5 cm radius along that segment), the flange link as a short
cylinder up to the plate.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pybullet_data

from ..poses import ArmPoses

#: Radius of the tube drawn for each arm link [m].
LINK_RADIUS = 0.065
#: Radius of the flange (link 7) [m].
FLANGE_RADIUS = 0.045
#: Flange (link 7 frame) to the plate's bottom [m] (``plate_joint`` of the plant's URDF).
FLANGE_TO_PLATE = 0.045


def urdf_path() -> Path:
    """PyBullet's bundled iiwa URDF."""
    return Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: ``R = R_z(yaw) R_y(pitch) R_x(roll)``."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_rotations(axis: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rodrigues rotations ``(B, 3, 3)`` by angles ``q (B,)`` about the unit ``axis``."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    q = np.asarray(q, dtype=float)[:, None, None]
    return np.eye(3) + np.sin(q) * K + (1.0 - np.cos(q)) * (K @ K)


def quaternion_of(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[x, y, z, w] (B, 4)`` of rotation matrices ``(B, 3, 3)`` (w >= 0)."""
    rot = np.asarray(rot, dtype=float)
    w = np.sqrt(np.clip(1.0 + np.trace(rot, axis1=1, axis2=2), 0.0, None)) / 2.0
    x = np.sqrt(np.clip(1.0 + rot[:, 0, 0] - rot[:, 1, 1] - rot[:, 2, 2], 0.0, None)) / 2.0
    y = np.sqrt(np.clip(1.0 - rot[:, 0, 0] + rot[:, 1, 1] - rot[:, 2, 2], 0.0, None)) / 2.0
    z = np.sqrt(np.clip(1.0 - rot[:, 0, 0] - rot[:, 1, 1] + rot[:, 2, 2], 0.0, None)) / 2.0
    x = np.copysign(x, rot[:, 2, 1] - rot[:, 1, 2])
    y = np.copysign(y, rot[:, 0, 2] - rot[:, 2, 0])
    z = np.copysign(z, rot[:, 1, 0] - rot[:, 0, 1])
    quat = np.stack([x, y, z, w], axis=1)
    return quat / np.linalg.norm(quat, axis=1, keepdims=True)


@dataclass(frozen=True)
class ArmGeometry:
    """The iiwa's kinematic chain and link shapes.

    ``origin_pos (7, 3)`` / ``origin_rot (7, 3, 3)``: fixed transform of joint ``j`` in its
    parent link's frame; ``axes (7, 3)``; ``links``: the 8 link names; ``tubes (8, 3)``: the
    end of each link's cylinder in its own frame (the next joint's origin; the flange's
    reaches the plate).
    """

    links: tuple[str, ...]
    origin_pos: np.ndarray
    origin_rot: np.ndarray
    axes: np.ndarray
    tubes: np.ndarray

    def link_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions ``(B, 8, 3)`` and rotations ``(B, 8, 3, 3)`` of the links at joint
        angles ``q (B, 7)`` (rad); link 0 is the base at the origin."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        B = q.shape[0]
        pos = np.zeros((B, len(self.links), 3))
        rot = np.zeros((B, len(self.links), 3, 3))
        rot[:, 0] = np.eye(3)
        for j in range(q.shape[1]):
            parent_p, parent_r = pos[:, j], rot[:, j]
            pos[:, j + 1] = parent_p + parent_r @ self.origin_pos[j]
            rot[:, j + 1] = parent_r @ self.origin_rot[j] @ axis_rotations(self.axes[j], q[:, j])
        return pos, rot

    def plate_position(self, q: np.ndarray) -> np.ndarray:
        """World position ``(B, 3)`` of the plate's top centre (the plant's ``plate`` link) at
        joint angles ``q (B, 7)``, for a plate ``plate_thickness`` thick."""
        pos, rot = self.link_poses(q)
        return pos[:, -1] + rot[:, -1] @ self.tubes[-1]


@lru_cache(maxsize=None)
def arm_geometry(plate_thickness: float) -> ArmGeometry:
    """The iiwa of ``urdf_path()`` with the plate's top ``FLANGE_TO_PLATE + plate_thickness``
    above the flange."""
    root = ET.parse(urdf_path()).getroot()
    joints = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    pos, rot, axes = [], [], []
    for joint in joints:
        origin = joint.find("origin")
        pos.append([float(v) for v in origin.get("xyz", "0 0 0").split()])
        rot.append(rpy_matrix(np.array([float(v) for v in origin.get("rpy", "0 0 0").split()])))
        axes.append([float(v) for v in joint.find("axis").get("xyz").split()])
    links = (joints[0].find("parent").get("link"),) + tuple(j.find("child").get("link") for j in joints)
    tubes = np.array(pos + [[0.0, 0.0, FLANGE_TO_PLATE + plate_thickness]])
    return ArmGeometry(links, np.array(pos), np.array(rot), np.array(axes), tubes)


def arm_poses(joint_angles: np.ndarray, plate_position: np.ndarray, plate_thickness: float) -> ArmPoses:
    """The arm's link frames in a scene whose origin is the plate's top centre.

    ``joint_angles (T+1, 7)`` measured per step, ``plate_position (T+1, 3)`` the world
    position of the plate's top centre per step (NaN rows: unknown poses).
    """
    geometry = arm_geometry(float(plate_thickness))
    q = np.asarray(joint_angles, dtype=float)
    pos, rot = geometry.link_poses(np.nan_to_num(q))
    known = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(plate_position), axis=1)
    position = pos - np.asarray(plate_position, dtype=float)[:, None, :]
    orientation = quaternion_of(rot.reshape(-1, 3, 3)).reshape(pos.shape[0], -1, 4)
    position[~known], orientation[~known] = np.nan, np.nan
    radius = np.full(len(geometry.links), LINK_RADIUS)
    radius[-1] = FLANGE_RADIUS
    return ArmPoses(geometry.links, position, orientation, geometry.tubes, radius)
