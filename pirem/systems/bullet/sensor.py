"""The plant's sensors: the camera's ball position with noise and the velocity estimate.

The position is the ball centre in plate coordinates (rigid and rice: base position; soft:
mesh centroid) plus Gaussian noise ``noise_std``.  The velocity (``velocity_estimate``) is
either the difference of consecutive measured positions over ``dt`` (``difference``, thesis
3.2.2; ~sqrt(2) 2 mm / 25 ms = 0.11 m/s of noise) or the estimate of a constant-velocity
Kalman filter per axis fed with the measured positions (``kalman``,
:mod:`pirem.systems.velocity`; white-noise acceleration std ``kalman_accel_std``,
measurement std ``noise_std``), or of a constant-acceleration one (``kalman_ca``, white-noise
jerk std ``kalman_jerk_std``; no lag behind a constant acceleration).  The reset velocity is
the difference with a measurement taken a control step earlier, during the settling phase
(difference), or the filter's estimate after tracking the settling ball at every control step
(kalman, kalman_ca; started from the first two of those measurements).  The true velocity is
the difference of consecutive true positions.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .. import velocity


class Sensor:
    """Measured positions and velocities of one episode; ``filter`` is the Kalman filter's
    state (``None`` for the difference estimate)."""

    def __init__(self, config: Any):
        self.cfg = config
        self.kalman = velocity.kalman_model(config)
        if self.kalman and not (config.noise_std > 0 and self.kalman[1] > 0):
            raise ValueError(f"the {config.velocity_estimate} velocity estimate needs positive noise_std "
                             f"and {self.kalman[2]}")
        self.filter: velocity.VelocityFilter | None = None
        self._rng: np.random.Generator | None = None
        self._meas = np.zeros(config.dims)
        self._true_prev = np.zeros(2)

    @property
    def tracks_settling(self) -> bool:
        """Whether the camera runs at every control step of the settling (a Kalman filter
        converges on them), else only during its last control step."""
        return bool(self.kalman)

    def measure(self, local: np.ndarray) -> np.ndarray:
        """The camera's position: ``local[:dims]`` plus noise drawn from the episode's rng."""
        d = self.cfg.dims
        noise = self._rng.normal(0.0, self.cfg.noise_std, size=d) if self.cfg.noise_std > 0 else np.zeros(d)
        return local[:d] + noise

    def start(self, rng: np.random.Generator) -> None:
        """A new episode draws its noise from ``rng``."""
        self._rng = rng

    def settle(self, tracked: list[np.ndarray], meas: np.ndarray, local: np.ndarray) -> np.ndarray:
        """The reset velocity from the settling's measurements ``tracked`` and the last one,
        ``meas``, taken at the true position ``local``."""
        cfg = self.cfg
        tracked = (tracked or [meas]) + [meas]
        if self.kalman:
            order, process_std, _ = self.kalman
            self.filter = velocity.init(tracked[0], tracked[1], cfg.dt, process_std, cfg.noise_std, order)
            for z in tracked[2:]:
                self.filter, _ = velocity.update(self.filter, z)
            vel = self.filter.mean[:, 1].copy()
        else:
            vel = (tracked[-1] - tracked[-2]) / cfg.dt
        self._meas = meas
        self._true_prev = local[:2].copy()
        return vel

    def read(self, local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A control step's measured position, velocity estimate and true velocity at the true
        position ``local``."""
        dt = self.cfg.dt
        meas = self.measure(local)
        if self.kalman:
            self.filter, vel = velocity.update(self.filter, meas)
        else:
            vel = (meas - self._meas) / dt
        true_vel = (local[:2] - self._true_prev) / dt
        self._meas, self._true_prev = meas, local[:2].copy()
        return meas, vel, true_vel

    def read_last(self, local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The measurement that ends an episode: position, difference velocity and true velocity;
        the sensor's state stays."""
        dt = self.cfg.dt
        meas = self.measure(local)
        return meas, (meas - self._meas) / dt, (local[:2] - self._true_prev) / dt
