"""Approximate ball-and-plate model (thesis eqs. 3.2-3.5) against closed forms."""
from __future__ import annotations

import numpy as np
import pytest

from pirem.systems.ball_plate import GRAVITY, BallPlateModel

K = 5.0 / 7.0 * GRAVITY


def _ramp_closed_form(x0, v0, th0, w, t):
    """Exact x(t), v(t) under theta(t) = th0 + w t, a = 5/7 g sin(theta)."""
    v = v0 + K * (np.cos(th0) - np.cos(th0 + w * t)) / w
    x = x0 + v0 * t + K * (t * np.cos(th0) - (np.sin(th0 + w * t) - np.sin(th0)) / w) / w
    return x, v


@pytest.mark.parametrize("deg", [2.0, 5.0, 10.0, -7.0])
def test_constant_tilt_matches_parabola(deg):
    m = BallPlateModel(dims=1, dt=0.025)
    th = np.deg2rad(deg)
    x0 = np.array([0.6, 0.1, th])
    xs = m.rollout(x0, np.zeros((40, 1)))
    t = np.arange(41) * m.dt
    a = K * np.sin(th)
    np.testing.assert_allclose(xs[:, 0], 0.6 + 0.1 * t + 0.5 * a * t**2, atol=1e-12)
    np.testing.assert_allclose(xs[:, 1], 0.1 + a * t, atol=1e-12)
    np.testing.assert_allclose(xs[:, 2], th)


def test_tilt_ramp_matches_closed_form_and_cubic():
    m = BallPlateModel(dims=1, dt=0.025, rate_limit=np.deg2rad(6.0))
    lim = m.rate_limit * m.dt
    th0 = np.deg2rad(-1.0)
    xs = m.rollout(np.array([0.6, 0.0, th0]), np.full((100, 1), lim))
    t = np.arange(101) * m.dt
    w = m.rate_limit
    x, v = _ramp_closed_form(0.6, 0.0, th0, w, t)
    np.testing.assert_allclose(xs[:, 0], x, atol=1e-9)
    np.testing.assert_allclose(xs[:, 1], v, atol=1e-9)
    np.testing.assert_allclose(xs[:, 2], th0 + w * t, atol=1e-12)
    cubic = 0.6 + K * (th0 * t**2 / 2 + w * t**3 / 6)  # small-angle limit
    np.testing.assert_allclose(xs[:41, 0], cubic[:41], atol=1e-4)  # first second, |theta| < 5 deg


def test_2d_axes_decoupled_and_batched():
    m = BallPlateModel(dims=2)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(7, 6)) * [0.3, 0.3, 0.1, 0.1, 0.05, 0.05]
    U = rng.uniform(-1, 1, size=(7, 2)) * m.u_max
    Y = m.step(X, U)
    assert Y.shape == (7, 6) and Y.dtype == np.float64
    m1 = BallPlateModel(dims=1)
    for axis in (0, 1):
        Y1 = m1.step(X[:, [axis, 2 + axis, 4 + axis]], U[:, [axis]])
        np.testing.assert_allclose(Y[:, [axis, 2 + axis, 4 + axis]], Y1, atol=1e-15)
    for i in range(7):
        np.testing.assert_allclose(m.step(X[i:i + 1], U[i:i + 1])[0], Y[i], atol=1e-15)


def test_rate_limit_clips_controls():
    m = BallPlateModel(dims=2, dt=0.025, rate_limit=np.deg2rad(6.0))
    lim = np.deg2rad(6.0) * 0.025
    x = np.zeros((3, 6))
    u = np.array([[1.0, -1.0], [0.5 * lim, -0.5 * lim], [-3 * lim, 2 * lim]])
    y = m.step(x, u)
    np.testing.assert_allclose(y[:, 4:], [[lim, -lim], [0.5 * lim, -0.5 * lim], [-lim, lim]])
    np.testing.assert_allclose(m.u_max, [lim, lim])


@pytest.mark.parametrize("frac", [0.0, 0.5, 0.9, 0.999, -0.99])
def test_tanh_does_not_move_below_threshold_from_rest(frac):
    m = BallPlateModel(dims=1, kind="tanh_friction", threshold=np.deg2rad(3.0))
    th = frac * np.deg2rad(3.0)
    xs = m.rollout(np.array([0.6, 0.0, th]), np.zeros((200, 1)))
    assert np.max(np.abs(xs[:, 0] - 0.6)) < 1e-12
    assert np.max(np.abs(xs[:, 1])) < 1e-12


def test_tanh_moves_above_threshold_and_saturates():
    m = BallPlateModel(dims=1, kind="tanh_friction", threshold=np.deg2rad(3.0), velocity_scale=0.02)
    th = np.deg2rad(6.0)
    xs = m.rollout(np.array([0.0, 0.0, th]), np.zeros((80, 1)))
    assert xs[-1, 0] > 0.2 and np.all(np.diff(xs[:, 1]) >= -1e-12)
    # moving fast: asymptote a = 5/7 g (sin th - sin th_th)
    a = m.acceleration(np.array([1.0]), np.array([th]))[0]
    np.testing.assert_allclose(a, K * (np.sin(th) - np.sin(np.deg2rad(3.0))), rtol=1e-6)
    # a ball moving under a sub-threshold tilt decelerates towards rest
    for v in (0.01, 0.1, -0.05):
        assert np.sign(m.acceleration(np.array([v]), np.array([np.deg2rad(2.0)]))[0]) == -np.sign(v)


def test_tanh_kinetic_resistance_below_the_threshold():
    """Breakaway at 3 deg, rolling resistance 1 deg: still at rest below 3 deg, and a moving
    ball's acceleration tends to 5/7 g (sin th - sin 1 deg) (eq. of the module docstring)."""
    m = BallPlateModel(dims=1, kind="tanh_friction", threshold=np.deg2rad(3.0), kinetic=np.deg2rad(1.0))
    xs = m.rollout(np.array([0.6, 0.0, np.deg2rad(2.9)]), np.zeros((200, 1)))
    assert np.max(np.abs(xs[:, 0] - 0.6)) < 1e-12
    for th in (np.deg2rad(2.0), np.deg2rad(5.0)):
        a = m.acceleration(np.array([1.0]), np.array([th]))[0]
        np.testing.assert_allclose(a, K * (np.sin(th) - np.sin(np.deg2rad(1.0))), rtol=1e-6)
    default = BallPlateModel(dims=1, kind="tanh_friction", threshold=np.deg2rad(3.0))
    same = BallPlateModel(dims=1, kind="tanh_friction", threshold=np.deg2rad(3.0), kinetic=np.deg2rad(3.0))
    v, th = np.linspace(-0.1, 0.1, 7), np.deg2rad(np.linspace(-5, 5, 7))
    np.testing.assert_array_equal(default.acceleration(v, th), same.acceleration(v, th))


def test_tanh_friction_is_smooth():
    m = BallPlateModel(dims=1, kind="tanh_friction", threshold=np.deg2rad(3.0))
    th = np.linspace(-0.2, 0.2, 4001)
    for v in (0.0, 0.005, -0.03):
        a = m.acceleration(np.full_like(th, v), th)
        d1 = np.diff(a) / np.diff(th)
        # first derivative continuous: no jumps between neighbouring samples
        assert np.max(np.abs(np.diff(d1))) < 0.05 * np.max(np.abs(d1)) + 1e-9
    v = np.linspace(-0.2, 0.2, 4001)
    a = m.acceleration(v, np.full_like(v, np.deg2rad(4.0)))
    assert np.all(np.isfinite(np.diff(a, 2)))


def test_rolling_model_moves_for_any_tilt():
    m = BallPlateModel(dims=1)
    xs = m.rollout(np.array([0.0, 0.0, np.deg2rad(0.5)]), np.zeros((40, 1)))
    assert xs[-1, 0] > 0.0
