"""Velocity estimate of the ball-and-plate measurement: the constant-velocity Kalman filter
against the discrete algebraic Riccati equation and Kalata's closed form, Monte Carlo
error variances, the plant against its noise-free state, and the spec options."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from pirem.spec import SpecError, parse_spec
from pirem.systems import velocity
from pirem.systems.ball_plate import GRAVITY

DT = 1.0 / 40.0
SIGMA = 0.002
Q_ACC = 0.5
H = np.array([[1.0, 0.0]])


def riccati(dt: float, q: float, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state gain (2,) and posterior covariance (2, 2) from scipy's DARE (the filter's dual)."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    gamma = np.array([[0.5 * dt * dt], [dt]])
    prior = scipy.linalg.solve_discrete_are(F.T, H.T, q * q * gamma @ gamma.T, np.array([[sigma * sigma]]))
    K = prior @ H.T / (prior[0, 0] + sigma * sigma)
    return K.ravel(), prior - K @ H @ prior


def converged(dt: float, q: float, sigma: float, d: int = 3, steps: int = 400) -> velocity.VelocityFilter:
    rng = np.random.default_rng(0)
    f = velocity.init(rng.normal(0.0, sigma, d), rng.normal(0.0, sigma, d), dt, q, sigma)
    for _ in range(steps):
        f, _ = velocity.update(f, rng.normal(0.0, sigma, d))
    return f


@pytest.mark.parametrize("dt,q,sigma", [(DT, Q_ACC, SIGMA), (0.01, 2.0, 0.01), (0.1, 5.0, 0.001), (0.05, 0.1, 0.05)])
def test_converged_gain_is_kalata_and_riccati(dt, q, sigma):
    """The gain, read off the filter as d(estimate)/d(measurement), equals Kalata's alpha-beta
    gain and the DARE's; the covariance equals the DARE's posterior."""
    f = converged(dt, q, sigma)
    z = np.array([0.1, -0.2, 0.3])
    delta = np.array([1e-3, 2e-3, -1e-3])
    a, _ = velocity.update(f, z)
    b, _ = velocity.update(f, z + delta)
    gain = (b.mean - a.mean) / delta[:, None]  # the update is affine in the measurement
    K_dare, P_dare = riccati(dt, q, sigma)
    K_kalata = velocity.steady_state_gain(dt, q, sigma)
    np.testing.assert_allclose(K_kalata, K_dare, rtol=1e-8)
    for k in gain:
        np.testing.assert_allclose(k, K_dare, rtol=1e-8)
    for P in a.cov:
        np.testing.assert_allclose(P, P_dare, rtol=1e-8)


def simulate(truth_acc_std: float, axes: int, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity errors (steps, axes) of the filter and of the difference on a white-noise
    acceleration (or, with 0, constant-velocity) trajectory measured with SIGMA at 40 Hz."""
    rng = np.random.default_rng(seed)
    p, v = rng.uniform(-0.5, 0.5, axes), rng.uniform(-0.3, 0.3, axes)
    z_prev = p + rng.normal(0.0, SIGMA, axes)
    a = truth_acc_std * rng.standard_normal(axes)
    p, v = p + v * DT + 0.5 * a * DT * DT, v + a * DT
    z = p + rng.normal(0.0, SIGMA, axes)
    f = velocity.init(z_prev, z, DT, Q_ACC, SIGMA)
    kalman, diff, pos = [], [], []
    for _ in range(steps):
        a = truth_acc_std * rng.standard_normal(axes)
        p, v = p + v * DT + 0.5 * a * DT * DT, v + a * DT
        z_prev, z = z, p + rng.normal(0.0, SIGMA, axes)
        f, est = velocity.update(f, z)
        kalman.append(est - v)
        diff.append((z - z_prev) / DT - v)
        pos.append(f.mean[:, 0] - p)
    return np.asarray(kalman), np.asarray(diff), np.asarray(pos)


def test_error_variance_matches_riccati_on_the_filters_model():
    """Truth drawn from the filter's own model: the errors' variances are the DARE's posterior
    (2000 trajectories x 300 steps after a 50-step transient: ~1 % sampling error)."""
    kalman, diff, pos = simulate(Q_ACC, axes=2000, steps=350, seed=1)
    _, P = riccati(DT, Q_ACC, SIGMA)
    assert np.var(kalman[50:]) == pytest.approx(P[1, 1], rel=0.05)
    assert np.var(pos[50:]) == pytest.approx(P[0, 0], rel=0.05)
    assert np.mean(kalman[50:] * pos[50:]) == pytest.approx(P[0, 1], rel=0.1)
    # the difference has the noise of two measurements plus the within-step change of velocity
    diff_var = 2 * SIGMA ** 2 / DT ** 2 + Q_ACC ** 2 * DT ** 2 / 4
    assert np.var(diff) == pytest.approx(diff_var, rel=0.05)
    assert np.sqrt(P[1, 1]) < 0.25 * np.sqrt(diff_var)  # 0.022 against 0.113 m/s


def test_constant_velocity_error_is_below_the_riccati_bound():
    """A constant-velocity trajectory has no process noise: the error is the measurement
    noise's share of P_vv only, far below the difference's sqrt(2) sigma / dt."""
    kalman, diff, _ = simulate(0.0, axes=500, steps=300, seed=2)
    _, P = riccati(DT, Q_ACC, SIGMA)
    rms_kalman, rms_diff = np.sqrt(np.mean(kalman[50:] ** 2)), np.sqrt(np.mean(diff ** 2))
    assert rms_diff == pytest.approx(np.sqrt(2) * SIGMA / DT, rel=0.05)
    assert rms_kalman < np.sqrt(P[1, 1])
    assert rms_kalman < 0.2 * rms_diff
    assert abs(np.mean(kalman[50:])) < 1e-3  # unbiased


def batch_least_squares(z: np.ndarray, dt: float, q: float, sigma: float, order: int) -> np.ndarray:
    """The posterior mean of the last state of one axis, solved as one weighted least-squares
    problem over the whole record (the oracle for the recursive filter).

    The filter's prior is the two-point start from ``z[0], z[1]`` (mean ``m0``, covariance ``P0``
    of the state at the time of ``z[1]``), then ``x_{k+1} = F x_k + Gamma w_k`` with
    ``w_k ~ N(0, q^2)`` and ``z_k = p_k + N(0, sigma^2)`` for the measurements after ``z[1]``.
    Every state is linear in the unknowns ``(x_0, w)``: ``x_k = F^k x_0 + sum_j F^(k-1-j) Gamma w_j``,
    so the MAP estimate minimises ``|L^-1 (x_0 - m0)|^2 + |w / q|^2 + sum_k ((z_k - p_k) / sigma)^2``
    (``P0 = L L^T``), a linear least-squares problem (``numpy.linalg.lstsq``).  ``F`` and ``Gamma``
    are the zero-order-hold discretisation of the chain of integrators ``d/dt [p, v, ...] =
    [v, ..., w]``, from one matrix exponential (``scipy.linalg.expm``), not the filter's own."""
    f0 = velocity.init(z[:1], z[1:2], dt, q, sigma, order)
    m0, P0 = f0.mean[0], f0.cov[0]
    chain = np.eye(order + 1, k=1)                      # the continuous model with the input appended
    zoh = scipy.linalg.expm(chain * dt)
    F, gamma = zoh[:order, :order], zoh[:order, order]
    meas = z[2:]
    n_w = len(meas)
    # x_k = A_k @ theta, theta = (x_0, w_0 .. w_{n_w - 1})
    A = np.zeros((order, order + n_w))
    A[:, :order] = np.eye(order)
    rows, rhs = [], []
    L = np.linalg.cholesky(P0)
    prior = np.zeros((order, order + n_w))
    prior[:, :order] = scipy.linalg.solve_triangular(L, np.eye(order), lower=True)
    rows.append(prior)
    rhs.append(prior[:, :order] @ m0)
    for k in range(n_w):
        A = F @ A
        A[:, order + k] += gamma
        rows.append(A[:1] / sigma)
        rhs.append(np.array([meas[k] / sigma]))
    w_rows = np.zeros((n_w, order + n_w))
    w_rows[:, order:] = np.eye(n_w) / q
    rows.append(w_rows)
    rhs.append(np.zeros(n_w))
    theta, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return A @ theta


@pytest.mark.parametrize("order,q", [(2, Q_ACC), (3, 1.0), (3, 0.2)])
def test_filter_is_the_batch_least_squares_estimate(order, q):
    """The recursive filter's last posterior mean equals the weighted least-squares estimate of
    the same linear-Gaussian model from the whole record, for a ball that rolls, reverses and stops."""
    t = np.arange(60) * DT
    rng = np.random.default_rng(order)
    truth = 0.3 - 0.4 * t + 0.35 * t ** 2 - 0.1 * t ** 3
    z = truth + rng.normal(0.0, SIGMA, t.size)
    f = velocity.init(z[:1], z[1:2], DT, q, SIGMA, order)
    for zk in z[2:]:
        f, v = velocity.update(f, zk[None])
    expected = batch_least_squares(z, DT, q, SIGMA, order)
    np.testing.assert_allclose(f.mean[0], expected, rtol=1e-7, atol=1e-9)
    assert v[0] == f.mean[0, 1]


def test_constant_acceleration_filter_does_not_lag_behind_an_acceleration():
    """Noise-free positions of a constant acceleration: the constant-velocity filter settles to its
    closed-form lag (the fixed point of e = (I - K H)(F e - [a dt^2/2, a dt])), the
    constant-acceleration filter to no error at all, and it recovers the acceleration."""
    a = 0.3
    t = np.arange(400) * DT
    z = 0.5 * a * t ** 2
    filters = {2: velocity.init(z[:1], z[1:2], DT, Q_ACC, SIGMA, 2), 3: velocity.init(z[:1], z[1:2], DT, 1.0, SIGMA, 3)}
    for zk in z[2:]:
        for n in filters:
            filters[n], _ = velocity.update(filters[n], zk[None])
    K = velocity.steady_state_gain(DT, Q_ACC, SIGMA)
    A = np.eye(2) - np.outer(K, [1.0, 0.0])
    lag = np.linalg.solve(np.eye(2) - A @ np.array([[1.0, DT], [0.0, 1.0]]), -A @ np.array([0.5 * a * DT * DT, a * DT]))
    np.testing.assert_allclose(filters[2].mean[0, 1] - a * t[-1], lag[1], rtol=1e-6)
    assert lag[1] < -0.01                                   # the constant-velocity filter lags by > 1 cm/s
    np.testing.assert_allclose(filters[3].mean[0], [z[-1], a * t[-1], a], atol=1e-9)


@pytest.mark.parametrize("dt,q,sigma", [(DT, Q_ACC, SIGMA), (0.01, 2.0, 0.01), (0.1, 5.0, 0.001)])
def test_steady_state_filter_gain_is_kalata_for_constant_velocity(dt, q, sigma):
    np.testing.assert_allclose(velocity.steady_state_filter_gain(dt, q, sigma, 2),
                               velocity.steady_state_gain(dt, q, sigma), rtol=1e-8)


@pytest.mark.parametrize("order,q", [(2, Q_ACC), (3, 1.0), (3, 0.3)])
def test_settling_steps_match_the_filter_after_a_velocity_jump(order, q):
    """Noise-free positions of a ball at 0.4 m/s that bounces to -0.3 m/s (a jump of 0.7): the
    filter's velocity error is beyond 10 % of the jump at the step before ``settling_steps`` and
    within it at every step from it on."""
    t = np.arange(600) * DT
    jump_at = 400
    z = np.where(t < t[jump_at], 0.4 * t, 0.4 * t[jump_at] - 0.3 * (t - t[jump_at]))
    v_true = np.where(np.arange(600) < jump_at, 0.4, -0.3)
    f = velocity.init(z[:1], z[1:2], DT, q, SIGMA, order)
    err = np.zeros(600)
    for k in range(2, 600):
        f, v = velocity.update(f, z[k][None])
        err[k] = v[0] - v_true[k]
    n = velocity.settling_steps(DT, q, SIGMA, order)
    after = np.abs(err[jump_at:]) / 0.7                   # err[jump_at + j]: j updates since the jump
    assert after[n - 1] >= velocity.SETTLING_TOL * (1 - 1e-6)
    assert np.all(after[n:] < velocity.SETTLING_TOL)
    assert np.abs(err[jump_at - 50:jump_at]).max() < 1e-9  # settled before the jump


def test_init_is_two_point_difference():
    f = velocity.init(np.array([0.1, 0.2]), np.array([0.11, 0.19]), DT, Q_ACC, SIGMA)
    np.testing.assert_allclose(f.mean, [[0.11, 0.4], [0.19, -0.4]], atol=1e-12)
    s2 = SIGMA ** 2
    np.testing.assert_allclose(f.cov[1], [[s2, s2 / DT], [s2 / DT, 2 * s2 / DT ** 2]])


# ---------------------------------------------------------------- the plant
pytest.importorskip("pybullet")
from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig, plant_from_spec  # noqa: E402

TILT = np.deg2rad(2.0)
SEEDS = 30
STEPS = 40


def rigid_run(estimate: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Measured and true states (STEPS + 1, 6) of the rigid ball rolling down a plate held at 2 deg."""
    pl = BulletBallPlate(BulletConfig(dims=2, ball="rigid", lag_s=0.0, noise_std=SIGMA, velocity_estimate=estimate,
                                      start_mean=(-0.5, 0.0, 0.0, 0.0, TILT, 0.0)))
    try:
        xs, ts = [pl.reset(np.random.default_rng(seed))], [np.full(6, np.nan)]
        for _ in range(STEPS):
            x, info = pl.step(np.zeros(2))
            assert info["status"] == "ok", info["message"]
            xs.append(x)
            ts.append(info["true_state"])
    finally:
        pl.close()
    return np.asarray(xs), np.asarray(ts)


def test_plant_kalman_velocity_is_close_to_the_true_velocity():
    """Same seeds, same physics, same position noise: the filters' velocity errors are a fraction
    of the difference's; along the slope the constant-velocity filter's mean error is the
    alpha-beta filter's steady-state lag behind the constant acceleration 5/7 g sin(theta), the
    constant-acceleration filter's is none."""
    runs = {est: [rigid_run(est, seed) for seed in range(SEEDS)] for est in ("difference", "kalman", "kalman_ca")}
    err = {}
    for est, rs in runs.items():
        err[est] = np.stack([x[1:, 2:4] - t[1:, 2:4] for x, t in rs])  # (seeds, steps, 2)
    for (xd, td), (xk, tk) in zip(runs["difference"], runs["kalman"]):
        np.testing.assert_array_equal(td, tk)  # the estimate does not touch the physics
        np.testing.assert_array_equal(xd[:, 4:], xk[:, 4:])  # same measured tilt
        for x in (xd, xk):  # the position is the raw measurement: the true one plus 2 mm noise
            assert np.all(np.abs(x[1:, :2] - td[1:, :2]) < 5 * SIGMA)
    rms = {est: float(np.sqrt(np.mean(e ** 2))) for est, e in err.items()}
    assert rms["difference"] == pytest.approx(np.sqrt(2) * SIGMA / DT, rel=0.1)
    assert rms["kalman"] < 0.25 * rms["difference"]
    # steady-state error under a constant acceleration a: e = (I - K H)(F e - [a dt^2/2, a dt])
    a = 5.0 / 7.0 * GRAVITY * np.sin(TILT)
    K = velocity.steady_state_gain(DT, Q_ACC, SIGMA)
    A = np.eye(2) - np.outer(K, [1.0, 0.0])
    lag = np.linalg.solve(np.eye(2) - A @ velocity.transition(DT), -A @ np.array([0.5 * a * DT * DT, a * DT]))
    # true_state's velocity is the mean over the last step, a dt / 2 behind the instantaneous one
    expected = lag[1] + 0.5 * a * DT
    assert np.mean(err["kalman"][:, 15:, 0]) == pytest.approx(expected, abs=0.003)
    assert abs(np.mean(err["kalman"][:, 15:, 1])) < 0.003  # no acceleration across the slope
    # the constant-acceleration filter has no steady-state lag: only the half step of true_state
    assert rms["kalman_ca"] < 0.25 * rms["difference"]
    assert np.mean(err["kalman_ca"][:, 15:, 0]) == pytest.approx(0.5 * a * DT, abs=0.003)
    assert abs(np.mean(err["kalman_ca"][:, 15:, 1])) < 0.003


def _spec(**system):
    return dict(system=dict(kind="ball_plate", dims=1, ball="rigid", **system), dt=DT, horizon=5,
                start=dict(mean=[0.6, 0.0, 0.0]), target=[0.0] * 3,
                cost=dict(kind="quadratic", Q=[1.0] * 3, R=[1.0], Qf=[1.0] * 3))


def test_spec_default_is_the_difference_and_kalman_reaches_the_plant():
    spec = parse_spec(_spec())
    assert spec.system.velocity_estimate == "difference" and spec.system.kalman_accel_std == 0.5
    assert spec.system.kalman_jerk_std == 1.0
    pl = plant_from_spec(parse_spec(_spec(velocity_estimate="kalman", kalman_accel_std=0.8, position_noise_std=0.003)))
    try:
        assert (pl.cfg.velocity_estimate, pl.cfg.kalman_accel_std, pl.cfg.noise_std) == ("kalman", 0.8, 0.003)
    finally:
        pl.close()
    pl = plant_from_spec(parse_spec(_spec(velocity_estimate="kalman_ca", kalman_jerk_std=2.0)))
    try:
        assert (pl.cfg.velocity_estimate, pl.cfg.kalman_jerk_std) == ("kalman_ca", 2.0)
        pl.reset(np.random.default_rng(0))
        assert pl.sensor.filter.order == 3 and pl.sensor.filter.process_std == 2.0
    finally:
        pl.close()


@pytest.mark.parametrize("system,message", [
    (dict(velocity_estimat="kalman"), "system.velocity_estimat: unknown key"),
    (dict(velocity_estimate="ukf"), "system.velocity_estimate: Input should be 'difference', 'kalman' or 'kalman_ca'"),
    (dict(velocity_estimate="kalman", kalman_accel_std=0.0), "system.kalman_accel_std: Input should be greater than 0"),
    (dict(velocity_estimate="kalman", kalman_accel_std=-1.0), "system.kalman_accel_std: Input should be greater than 0"),
    (dict(velocity_estimate="kalman", kalman_accel_std=float("inf")), "system.kalman_accel_std: Input should be a finite"),
    (dict(velocity_estimate="kalman", kalman_accel_std=float("nan")), "system.kalman_accel_std: Input should be a finite"),
    (dict(velocity_estimate="kalman", position_noise_std=0.0), "system: velocity_estimate: kalman needs position_noise_std > 0"),
    (dict(velocity_estimate="kalman_ca", kalman_jerk_std=0.0), "system.kalman_jerk_std: Input should be greater than 0"),
    (dict(velocity_estimate="kalman_ca", kalman_jerk_std=float("nan")), "system.kalman_jerk_std: Input should be a finite"),
    (dict(velocity_estimate="kalman_ca", position_noise_std=0.0),
     "system: velocity_estimate: kalman_ca needs position_noise_std > 0"),
])
def test_spec_rejects_bad_velocity_options(system, message):
    with pytest.raises(SpecError) as e:
        parse_spec(_spec(**system))
    assert any(line.startswith(message) for line in e.value.lines), e.value.lines


def test_plant_rejects_unknown_estimate():
    with pytest.raises(ValueError, match="unknown velocity estimate 'median'"):
        BulletBallPlate(BulletConfig(velocity_estimate="median"))


def test_kalman_reset_velocity_has_tracked_the_settling_ball():
    """On a level plate the ball is at rest when the episode starts: the difference of two
    2 mm-noise positions gives ~sqrt(2) sigma / dt = 0.11 m/s of velocity noise, the filter
    that tracked the settling phase a fraction of it (either model)."""
    v0 = {}
    for est in ("difference", "kalman", "kalman_ca"):
        vs = []
        for seed in range(20):
            pl = BulletBallPlate(BulletConfig(dims=1, ball="rigid", noise_std=SIGMA, velocity_estimate=est,
                                              start_mean=(0.3, 0.0, 0.0)))
            try:
                vs.append(pl.reset(np.random.default_rng(seed))[1])
            finally:
                pl.close()
        v0[est] = float(np.sqrt(np.mean(np.square(vs))))
    assert v0["difference"] == pytest.approx(np.sqrt(2) * SIGMA / DT, rel=0.35)
    assert v0["kalman"] < 0.5 * v0["difference"]
    assert v0["kalman_ca"] < 0.5 * v0["difference"]
