"""The PyBullet plant's actuator and sensor on their own, against closed forms and
sequential references (no physics)."""
import numpy as np
import pytest

from pirem.systems import velocity
from pirem.systems.bullet.actuator import Actuator
from pirem.systems.bullet.plant import BulletConfig
from pirem.systems.bullet.sensor import Sensor

pytestmark = pytest.mark.fast


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_delay_line_hands_out_the_commands_delay_steps_late(delay):
    """Reference of control step k ramps from command k-1-delay to command k-delay, the
    commands being the running sum of the changes from the start tilt."""
    rng = np.random.default_rng(delay)
    tilt0 = np.array([0.01, -0.02])
    changes = 0.01 * rng.standard_normal((12, 2))
    act = Actuator(delay, lag_s=0.05, h=0.001)
    act.reset(tilt0)
    commands = np.vstack([np.repeat(tilt0[None], delay + 1, axis=0), tilt0 + np.cumsum(changes, axis=0)])
    for k, du in enumerate(changes):
        ref_from, ref_to = act.command_step(du)
        np.testing.assert_allclose(act.command, tilt0 + changes[:k + 1].sum(axis=0), rtol=0, atol=1e-15)
        np.testing.assert_allclose(ref_from, commands[k], rtol=0, atol=1e-15)
        np.testing.assert_allclose(ref_to, commands[k + 1], rtol=0, atol=1e-15)


@pytest.mark.parametrize("lag", [0.02, 0.1])
def test_lag_follows_the_first_order_step_response(lag):
    """A constant reference r from tilt 0: ``tilt(t) = r (1 - exp(-t / lag))`` after every
    physics step, and the rate handed to the joints carries the step from its start to its end."""
    h = 0.001
    r = np.array([0.1, -0.05])
    act = Actuator(0, lag_s=lag, h=h)
    act.reset(np.zeros(2))
    for k in range(1, 301):
        start = act.tilt.copy()
        begin, rate = act.follow(r)
        np.testing.assert_array_equal(begin, start)
        np.testing.assert_allclose(begin + rate * h, act.tilt, rtol=0, atol=1e-15)
        np.testing.assert_allclose(act.tilt, r * (1.0 - np.exp(-k * h / lag)), rtol=1e-10, atol=1e-15)


def test_no_lag_follows_the_reference_at_once():
    act = Actuator(0, lag_s=0.0, h=0.001)
    act.reset(np.zeros(2))
    r = np.array([0.03, 0.02])
    _, rate = act.follow(r)
    np.testing.assert_array_equal(act.tilt, r)
    np.testing.assert_allclose(rate, r / 0.001)


def test_difference_sensor_reads_noisy_positions_and_their_differences():
    """Against the same noise drawn in sequence: measured position = true + noise, velocity =
    difference of measured positions / dt, true velocity = difference of true positions / dt;
    the episode's last reading leaves the sensor's state."""
    cfg = BulletConfig(dims=2, noise_std=0.002, velocity_estimate="difference")
    sensor, reference = Sensor(cfg), np.random.default_rng(11)
    sensor.start(np.random.default_rng(11))
    path = np.column_stack([np.linspace(0.0, 0.3, 8), np.linspace(0.1, -0.1, 8), np.full(8, 0.1)])
    first = sensor.measure(path[0])
    expected_first = path[0, :2] + reference.normal(0.0, 0.002, size=2)
    np.testing.assert_array_equal(first, expected_first)
    sensor.settle([], first, path[0])
    prev_meas, prev_true = first, path[0, :2]
    for local in path[1:]:
        meas, vel, true_vel = sensor.read(local)
        np.testing.assert_array_equal(meas, local[:2] + reference.normal(0.0, 0.002, size=2))
        np.testing.assert_allclose(vel, (meas - prev_meas) / cfg.dt, rtol=1e-15)
        np.testing.assert_allclose(true_vel, (local[:2] - prev_true) / cfg.dt, rtol=1e-12)
        prev_meas, prev_true = meas, local[:2]
    end = path[-1] + 0.01
    m1, v1, t1 = sensor.read_last(end)
    m2, v2, t2 = sensor.read_last(end)
    np.testing.assert_allclose(v1, (m1 - prev_meas) / cfg.dt, rtol=1e-15)
    np.testing.assert_allclose(v2, (m2 - prev_meas) / cfg.dt, rtol=1e-15)
    np.testing.assert_allclose(t1, t2, rtol=0)


def test_kalman_sensor_is_the_filter_fed_with_its_measurements():
    """The reset velocity is the filter's after the settling's measurements; each read is one
    filter update with that read's measurement."""
    cfg = BulletConfig(dims=1, noise_std=0.002, velocity_estimate="kalman_ca", kalman_jerk_std=1.5)
    sensor = Sensor(cfg)
    sensor.start(np.random.default_rng(3))
    positions = 0.5 * 0.7 * np.arange(12) ** 2 * cfg.dt ** 2          # constant acceleration
    locals_ = np.column_stack([positions, np.zeros(12), np.full(12, 0.1)])
    tracked = [sensor.measure(p) for p in locals_[:4]]
    last = sensor.measure(locals_[4])
    vel0 = sensor.settle(tracked, last, locals_[4])
    f = velocity.init(tracked[0], tracked[1], cfg.dt, 1.5, 0.002, 3)
    for z in tracked[2:] + [last]:
        f, _ = velocity.update(f, z)
    np.testing.assert_allclose(vel0, f.mean[:, 1], rtol=1e-14)
    for local in locals_[5:]:
        meas, vel, _ = sensor.read(local)
        f, v_ref = velocity.update(f, meas)
        np.testing.assert_allclose(vel, v_ref, rtol=1e-14)
