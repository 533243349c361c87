"""PyBullet plants: tilting fenced plate or KUKA-carried plate, rigid and soft balls."""
from .plant import BulletBallPlate, BulletConfig, plant_from_spec, tilt_from_rotation, tilt_rotation

__all__ = ["BulletBallPlate", "BulletConfig", "plant_from_spec", "tilt_from_rotation", "tilt_rotation"]
