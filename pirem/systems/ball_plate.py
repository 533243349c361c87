"""Ball on a tilting plate (thesis 3.2): analytic approximate model and the factory.

States and controls (docs/architecture.md, section 4)::

    1D  x = [x, vx, theta_x]                     u = [dtheta_x]
    2D  x = [x, y, vx, vy, theta_x, theta_y]     u = [dtheta_x, dtheta_y]

Positions are plate coordinates of the ball centre [m] (origin at the plate centre),
velocities their time derivatives [m/s], tilts [rad].  The control is the change of
tilt per control step, clipped to ``rate_limit * dt`` inside the model; within a step
the tilt ramps linearly from ``theta`` to ``theta + u``.

Sign convention (shared with the PyBullet plant): a positive ``theta_x`` lowers the
plate's +x edge, so the ball accelerates along +x; a positive ``theta_y`` lowers the
+y edge.  The plate orientation is ``R = R_y(theta_x) R_x(-theta_y)``, its normal
``n = (sin th_x cos th_y, sin th_y, cos th_x cos th_y)``, hence
``theta_x = atan2(n_x, n_z)`` and ``theta_y = asin(n_y)``.  The model treats the two
axes as decoupled.

``rolling`` model (eqs. 3.2-3.5): a rigid ball rolling without slipping,
``a = 5/7 g sin(theta)``.

``tanh_friction`` model (thesis fig. 3.3, real robot): with ``s = sin(theta_th)``
(threshold tilt, default 3 deg), ``s_k = sin(theta_k)`` (rolling resistance of a moving
ball, default ``theta_k = theta_th`` as in the thesis), ``z = sin(theta)/s`` and
``w = tanh(v / v_s)``::

    a = 5/7 g [sin(theta) - s_k w - s (1 - w^2) c(z)]
    c(z) = z                                   for |z| <= 1
    c(z) = sign(z) (1 + eps tanh((|z| - 1)/eps)) for |z| > 1

The friction term has the asymptotes ``+-s_k`` (Coulomb-like rolling resistance; the
thesis' model takes it equal to the threshold, ``s_k = s``) when the ball moves.  A ball
that sticks until it breaks away and then rolls freely (the simulated soft balls) has
``theta_k`` well below ``theta_th``.  At rest (``w = 0``) it equals ``s c(z)``,
which cancels the slope exactly while ``|theta| <= theta_th`` (static friction), so
``v = 0`` is an equilibrium; the right-hand side is Lipschitz (``c`` is C^2), so the
solution from rest is unique and the ball provably does not move below the threshold.
For ``|z| < 1``, ``v != 0`` and ``s_k = s`` the acceleration is ``s w (z w - 1)``, opposite
to ``v``: a ball under a sub-threshold tilt decelerates towards rest.

Feasibility of the thesis settings (benchmarks/feasibility.py prints the table).  With
``a ~ 5/7 g theta`` and ``|dtheta/dt| <= omega`` the ball is jerk-limited,
``|x'''| <= J = 5/7 g omega`` (0.73 m/s^3 at 6 deg/s).  The fastest rest-to-rest move
(v = 0 and plate level at both ends) is the bang-bang jerk profile +J, -J, -J, +J of
T/4 each, reaching ``d = J T^3 / 32``: 0.36 m in 2.5 s, short of the 0.60 m (1D) and
0.70 m (2D, per axis) starts.  Letting the plate end tilted (v = 0 only) gives ~0.6 m.
Reaching 0.70 m at rest with the plate level needs ``T >= (32 d / J)^(1/3) = 3.12 s``
at 6 deg/s, or ``omega >= 11.7 deg/s`` in 2.5 s.  The experiments keep 6 deg/s (the
robot's limit) and lengthen the horizon: 125 steps (3.125 s) is the bare minimum for
the rigid model, 140 steps (3.5 s, reach 0.98 m) suffices for the rolling and the
tanh-friction (3 deg) models in iLQR; the PyBullet sponge rolls at only ~45-70 % of
5/7 g sin(theta) (hollow faceted shell: 3/5 g and a ~1.5 deg threshold), reaching ~0.6 m
in 3.5 s, so the experiments use 160 steps (4.0 s: model 1.47 m, sponge ~0.85 m).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: Standard gravity used by the model and the PyBullet plant [m/s^2].
GRAVITY = 9.81
#: Rolling without slipping of a solid sphere, a = 5/7 g sin(theta) (eq. 3.5).
ROLLING_FACTOR = 5.0 / 7.0


def _static_clip(z: np.ndarray, eps: float) -> np.ndarray:
    """C^2 saturation: identity on [-1, 1], ``sign(z)(1 + eps tanh((|z|-1)/eps))`` beyond."""
    az = np.abs(z)
    beyond = np.sign(z) * (1.0 + eps * np.tanh((az - 1.0) / eps))
    return np.where(az <= 1.0, z, beyond)


@dataclass(frozen=True)
class BallPlateModel:
    """Batched approximate ball-and-plate dynamics ``step((B,n), (B,m)) -> (B,n)``.

    ``dims`` 1 or 2; ``kind`` ``"rolling"`` (eq. 3.5) or ``"tanh_friction"``;
    ``rate_limit`` [rad/s]; ``threshold`` the tilt below which the tanh model stays at
    rest [rad]; ``velocity_scale`` ``v_s`` of the tanh [m/s]; ``substeps`` RK4 substeps
    per control step (the tilt ramps linearly within the step); ``clip=False`` skips the
    rate-limit clipping (for planners that keep controls in the box themselves and take
    finite differences at the limit, where clipping would halve the derivative).
    """

    dims: int = 2
    dt: float = 1.0 / 40.0
    kind: str = "rolling"
    rate_limit: float = float(np.deg2rad(6.0))
    threshold: float = float(np.deg2rad(3.0))
    #: tilt equivalent of the moving ball's rolling resistance [rad]; ``None``: the threshold
    kinetic: float | None = None
    velocity_scale: float = 0.02
    static_eps: float = 0.1
    gravity: float = GRAVITY
    substeps: int = 5
    clip: bool = True

    def __post_init__(self) -> None:
        if self.dims not in (1, 2):
            raise ValueError(f"dims must be 1 or 2, got {self.dims}")
        if self.kind not in ("rolling", "tanh_friction"):
            raise ValueError(f"unknown ball-plate model kind {self.kind!r}")

    @property
    def state_dim(self) -> int:
        return 3 * self.dims

    @property
    def control_dim(self) -> int:
        return self.dims

    @property
    def u_max(self) -> np.ndarray:
        """Per-step tilt-change limit ``rate_limit * dt`` per axis [rad]."""
        return np.full(self.dims, self.rate_limit * self.dt)

    def clip_control(self, u: np.ndarray) -> np.ndarray:
        """Clip tilt changes to the rate limit."""
        lim = self.rate_limit * self.dt
        return np.clip(np.asarray(u, dtype=float), -lim, lim)

    def acceleration(self, v: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Ball acceleration along an axis for velocity ``v`` and tilt ``theta`` (eq. 3.5)."""
        k = ROLLING_FACTOR * self.gravity
        if self.kind == "rolling":
            return k * np.sin(theta)
        s = np.sin(self.threshold)
        if s <= 0.0:
            return k * np.sin(theta)
        s_k = s if self.kinetic is None else np.sin(self.kinetic)
        w = np.tanh(v / self.velocity_scale)
        z = np.sin(theta) / s
        return k * (np.sin(theta) - s_k * w - s * (1.0 - w * w) * _static_clip(z, self.static_eps))

    def _split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.dims
        return x[..., :d], x[..., d:2 * d], x[..., 2 * d:3 * d]

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One control step: tilt ramps by the clipped ``u``; RK4 on (position, velocity)."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float).reshape(*x.shape[:-1], self.dims)
        if self.clip:
            u = self.clip_control(u)
        pos, vel, theta0 = self._split(x)
        rate = u / self.dt
        h = self.dt / self.substeps
        for i in range(self.substeps):
            t0 = i * h
            th_a = theta0 + rate * t0
            th_m = theta0 + rate * (t0 + 0.5 * h)
            th_b = theta0 + rate * (t0 + h)
            k1p, k1v = vel, self.acceleration(vel, th_a)
            v2 = vel + 0.5 * h * k1v
            k2p, k2v = v2, self.acceleration(v2, th_m)
            v3 = vel + 0.5 * h * k2v
            k3p, k3v = v3, self.acceleration(v3, th_m)
            v4 = vel + h * k3v
            k4p, k4v = v4, self.acceleration(v4, th_b)
            pos = pos + (h / 6.0) * (k1p + 2 * k2p + 2 * k3p + k4p)
            vel = vel + (h / 6.0) * (k1v + 2 * k2v + 2 * k3v + k4v)
        return np.concatenate([pos, vel, theta0 + u], axis=-1)

    def rollout(self, x0: np.ndarray, us: np.ndarray) -> np.ndarray:
        """States ``(T+1, n)`` of the controls ``us (T, m)`` from ``x0 (n,)``."""
        xs = [np.asarray(x0, dtype=float)]
        for u in np.asarray(us, dtype=float).reshape(-1, self.dims):
            xs.append(self.step(xs[-1][None], u[None])[0])
        return np.asarray(xs)


def model_from_spec(spec: Any) -> BallPlateModel:
    """The approximate model of an ``ExperimentSpec`` with a ``ball_plate`` system."""
    s = spec.system
    return BallPlateModel(
        dims=s.dims, dt=spec.dt, kind=s.approx_model,
        rate_limit=float(np.deg2rad(s.rate_limit_deg_s)),
        threshold=float(np.deg2rad(s.friction_threshold_deg)),
        kinetic=None if s.friction_kinetic_deg is None else float(np.deg2rad(s.friction_kinetic_deg)),
        velocity_scale=float(s.friction_velocity_scale),
    )


def make_ball_plate(spec: Any) -> tuple[Any, BallPlateModel]:
    """``(plant, model)`` of a ball-and-plate spec: the PyBullet plant and the analytic model."""
    from .bullet.plant import plant_from_spec

    return plant_from_spec(spec), model_from_spec(spec)
