"""The water ball (a rolling shell around a liquid fill that does not spin, with a damped slosh
pendulum) against its closed forms: rolling, rolling resistance, the braked ball's swaying, the
slosh period and damping, the fence rebound against its restitution; the stop at the fence
against the sponge; steep plates; bit-for-bit episodes; the measurement is the shell's centre."""
from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p
import pytest

from pirem.spec import parse_spec
from pirem.systems import make_system, run_episode
from pirem.systems.bullet import balls
from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig

pytestmark = pytest.mark.fast

DT = 1.0 / 40.0
RADIUS = 0.10


def true_states(ball: str, steps: int, start_mean, u=0.0, **kw) -> np.ndarray:
    """True states of ``steps`` constant controls ``u`` from a noise-free start (seed 0)."""
    cfg = dict(dims=1, ball=ball, noise_std=0.0, lag_s=0.0, start_mean=start_mean)
    cfg.update(kw)
    pl = BulletBallPlate(BulletConfig(**cfg))
    try:
        pl.reset(np.random.default_rng(0))
        xs = []
        for _ in range(steps):
            _, info = pl.step(np.full(pl.control_dim, u))
            assert info["status"] == "ok", info["message"]
            xs.append(info["true_state"])
    finally:
        pl.close()
    return np.asarray(xs)


def fitted_acceleration(xs: np.ndarray) -> float:
    t = np.arange(1, len(xs) + 1) * DT
    return 2.0 * float(np.polyfit(t, xs[:, 0], 2)[0])


@pytest.fixture
def no_rolling_resistance(monkeypatch):
    monkeypatch.setattr(balls, "WATER_BALL", dataclasses.replace(balls.WATER_BALL, rolling_friction=0.0))


#: The fitted acceleration over 1 s from rest exceeds the steady closed form by ~0.9 % (the slosh
#: mass lags as the ball sets off, so it first accelerates a lighter ball); 2.5 % leaves room for
#: that, not for a different law (5/7 g sin(theta) is 3.1 times it at 2 deg, 1.07 times at 6 deg).
ROLLING_REL_TOL = 0.025


@pytest.mark.parametrize("deg", [2.0, 4.0, 6.0])
def test_rolls_at_the_closed_form_of_a_shell_around_a_non_rotating_fill(deg):
    th = np.deg2rad(deg)
    a = fitted_acceleration(true_states("water", 40, (-0.5, 0.0, th)))
    assert a == pytest.approx(balls.water_rolling_acceleration(balls.WATER_BALL, RADIUS, th), rel=ROLLING_REL_TOL)


def test_without_rolling_resistance_rolls_faster_than_a_solid_ball(no_rolling_resistance):
    """(m_s + m_l) / (m_s + m_l + 2/3 m_s) = 0.88 of g sin(theta), against a solid ball's 5/7 = 0.71."""
    th = np.deg2rad(4.0)
    a = fitted_acceleration(true_states("water", 40, (-0.5, 0.0, th)))
    closed = balls.water_rolling_acceleration(balls.WATER_BALL, RADIUS, th)
    assert closed == pytest.approx(1.0 / (1.0 + 2.0 / 3.0 * 0.2) * 9.81 * np.sin(th), rel=1e-12)
    assert a == pytest.approx(closed, rel=ROLLING_REL_TOL)
    assert a > 1.2 * 5.0 / 7.0 * 9.81 * np.sin(th)


def test_stays_put_below_the_rolling_resistance_tilt():
    """Rolling resistance mu_r holds the ball up to atan(mu_r / r) (1.5 deg): at 0.8 of it the ball
    settled on the held plate stays put for 2 s, at 1.5 times it rolls away."""
    limit = np.arctan(balls.WATER_BALL.rolling_friction / RADIUS)
    held = true_states("water", 80, (0.0, 0.0, 0.8 * limit))
    rolls = true_states("water", 80, (0.0, 0.0, 1.5 * limit))
    assert np.max(np.abs(held[:, 0] - held[0, 0])) < 5e-4
    assert rolls[-1, 0] - rolls[0, 0] > 0.05


def test_set_down_moving_it_rolls_slows_at_the_resistance_and_its_fill_sways():
    """Placed at 0.3 m/s on the level plate the shell rolls (spin v / r) and the fill moves along
    without spinning: no sliding at the start (the speed at the first step, after 0.2 s of
    settling, within 5 mm/s of the closed form's), a mean deceleration within 5 % of the closed
    form's ``|a(0)| = 0.88 g mu_r / r``, and about it the deceleration oscillates at the slosh
    frequency: the resistance brakes the shell, the fill swings on (a constant resisting torque
    leaves the linear oscillator's frequency as it is)."""
    v = true_states("water", 40, (-0.5, 0.3, 0.0))[:, 1]
    decel = -balls.water_rolling_acceleration(balls.WATER_BALL, RADIUS, 0.0)
    t = 0.2 + np.arange(1, len(v) + 1) * DT
    assert v[0] == pytest.approx(0.3 - decel * t[0], abs=0.005)
    assert -np.polyfit(t, v, 1)[0] == pytest.approx(decel, rel=0.05)
    a = np.diff(v) / DT + decel
    crossing = np.flatnonzero(np.sign(a[1:]) != np.sign(a[:-1]))
    t_cross = crossing - a[crossing] / (a[crossing + 1] - a[crossing])
    w, _ = balls.water_slosh_frequency(balls.WATER_BALL)
    assert len(crossing) >= 4 and np.ptp(a) > 0.1
    assert 2.0 * float(np.mean(np.diff(t_cross))) * DT == pytest.approx(2.0 * np.pi / w, rel=0.05)


def slosh_after_fence_stop(ball: str, steps: int, start=(0.5, 0.6, 0.0)) -> np.ndarray:
    """True states on the level plate after rolling from ``start`` (0.6 m/s) into the fence, from
    the first step moving away from it."""
    xs = true_states(ball, steps, start, fence_height=0.1)
    return xs[int(np.flatnonzero(xs[:, 1] < 0.0)[0]):]


def test_slosh_after_a_stop_has_the_closed_form_period_and_damping(no_rolling_resistance):
    """Without rolling resistance the shell leaves the fence at a constant mean velocity plus the
    slosh: its velocity oscillates at the closed-form frequency and decays at its damping ratio
    (a stop from 0.2 m/s: a swing of ~0.25 rad, where the pendulum's period is within 0.5 % of the
    linear one; from 0.6 m/s the swing reaches ~0.75 rad and the period is 4 % longer)."""
    w, zeta = balls.water_slosh_frequency(balls.WATER_BALL)
    v = slosh_after_fence_stop("water", 140, start=(0.8, 0.2, 0.0))[2:, 1]
    t = np.arange(len(v)) * DT
    mean = np.polyfit(t, v, 0)[0]
    dv = v - mean
    crossing = np.flatnonzero(np.sign(dv[1:]) != np.sign(dv[:-1]))
    t_cross = t[crossing] - dv[crossing] * DT / (dv[crossing + 1] - dv[crossing])
    period = 2.0 * float(np.mean(np.diff(t_cross)))
    assert len(crossing) >= 8
    assert period == pytest.approx(2.0 * np.pi / w, rel=0.03)
    # the envelope: successive half-period peaks of |dv| shrink by exp(-zeta w T / 2) each
    peaks = np.array([np.max(np.abs(dv[a:b])) for a, b in zip(crossing[:-1], crossing[1:])])
    decay = float(np.exp(np.mean(np.diff(np.log(peaks[:6])))))
    assert decay == pytest.approx(np.exp(-zeta * w * period / 2.0), abs=0.06)


def test_keeps_moving_after_a_fence_stop_the_sponge_does_not():
    """After the stop the fill keeps moving and pulls the shell back and forth: within 1 s its
    velocity changes sign at least three times; the sponge rolls back from the fence without turning."""
    def reversals(ball: str) -> int:
        v = slosh_after_fence_stop(ball, 100)[:40, 1]
        return int(np.sum(np.sign(v[1:]) != np.sign(v[:-1])))

    assert reversals("water") >= 3
    assert reversals("sponge") <= 1


def test_stable_on_steep_plates_for_ten_seconds():
    for deg in (10.0, 15.0):
        xs = true_states("water", 400, (0.0, 0.0, 0.0, 0.0, np.deg2rad(deg), np.deg2rad(deg / 3)),
                         dims=2, fence_height=0.15)
        assert np.all(np.isfinite(xs)) and len(xs) == 400


def _spec(mount: str = "plate"):
    return parse_spec(dict(
        name="water", seed=0, algorithm="pilco",
        system=dict(kind="ball_plate", dims=1, ball="water", position_noise_std=0.002, mount=mount,
                    actuator=dict(lag_s=0.1, delay_steps=1)),
        dt=DT, horizon=30, start=dict(mean=[0.3, 0.0, 0.0], std=[0.01, 0.0, 0.0]), target=[0.0] * 3,
        cost=dict(kind="quadratic", Q=[1.0] * 3, R=[1.0], Qf=[1.0] * 3)))


@pytest.mark.parametrize("mount", ["plate", "kuka"])
def test_same_seed_same_episode_bit_for_bit(mount):
    def run(seed):
        pl, _ = make_system(_spec(mount))
        try:
            return run_episode(pl, lambda x, t: np.array([0.004 if t < 15 else -0.004]), 30,
                               np.random.default_rng(seed))
        finally:
            pl.close()

    a, b, c = run(3), run(3), run(4)
    assert a.ok and a.steps == 30
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.extras["true_state"], b.extras["true_state"])
    assert not np.allclose(a.extras["true_state"][:, 0], c.extras["true_state"][:, 0], atol=1e-4)


def test_the_measured_position_is_the_shells_centre_not_the_fills():
    pl = BulletBallPlate(BulletConfig(dims=1, ball="water", noise_std=0.0, lag_s=0.0, start_mean=(0.0, 0.0, 0.0)))
    try:
        pl.reset(np.random.default_rng(0))
        for _ in range(20):
            _, info = pl.step(np.array([np.deg2rad(6.0) * DT]))
        shell = np.asarray(p.getLinkState(pl.ball, 0, computeForwardKinematics=True, physicsClientId=pl.client)[0])
        slosh = np.asarray(p.getLinkState(pl.ball, 1, computeForwardKinematics=True, physicsClientId=pl.client)[0])
    finally:
        pl.close()
    np.testing.assert_allclose(info["ball_position"] + info["plate_position"], shell, atol=1e-9)
    assert np.linalg.norm(slosh - shell) == pytest.approx(balls.WATER_BALL.slosh_length, rel=1e-6)


def shell_speeds_at_the_fence(ball: str, physics_steps: int = 700) -> np.ndarray:
    """The shell's x speed per physics step on the level plate, from 0.6 m at 0.6 m/s towards the fence."""
    pl = BulletBallPlate(BulletConfig(dims=1, ball=ball, noise_std=0.0, lag_s=0.0, start_mean=(0.6, 0.6, 0.0),
                                      fence_height=0.1))
    try:
        pl.reset(np.random.default_rng(0))
        x = [pl._observe()["world"][0]]
        for _ in range(physics_steps):
            pl._physics_step(pl.actuator.tilt)
            x.append(pl._observe()["world"][0])
    finally:
        pl.close()
    return np.diff(x) / pl.h


def test_rebounds_off_the_fence_at_its_restitution_the_rigid_ball_does_not():
    """Newton's restitution: the shell leaves the fence at e times the speed it hit it with (the
    contact at the centre's height: no spin in the normal direction); the rigid ball (restitution 0)
    leaves it at 7 % (the contact's penetration recovery), under 10 %."""
    v = shell_speeds_at_the_fence("water")
    hit = int(np.flatnonzero(v < 0.0)[0])
    assert -v[hit + 1] / v[hit - 1] == pytest.approx(balls.WATER_BALL.restitution, rel=0.05)
    rigid = shell_speeds_at_the_fence("rigid")
    assert np.max(-rigid) < 0.1 * np.max(rigid)
