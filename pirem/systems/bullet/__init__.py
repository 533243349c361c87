"""PyBullet plants: tilting fenced plate or KUKA-carried plate, rigid and soft balls."""
import ctypes
import os
import sys


def _import_pybullet_quietly() -> None:
    """Import pybullet with file descriptors 1 and 2 on /dev/null: its build banner is
    printed from C at import and would otherwise reach the user's terminal or pipe."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    try:
        with open(os.devnull, "wb") as devnull:
            for fd in saved:
                os.dup2(devnull.fileno(), fd)
            import pybullet  # noqa: F401

            ctypes.CDLL(None).fflush(None)  # what C stdio still buffers goes to /dev/null too
    finally:
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)


_import_pybullet_quietly()

from .plant import BulletBallPlate, BulletConfig, plant_from_spec, tilt_from_rotation, tilt_rotation  # noqa: E402

__all__ = ["BulletBallPlate", "BulletConfig", "plant_from_spec", "tilt_from_rotation", "tilt_rotation"]
