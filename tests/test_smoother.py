"""The RTS smoother of measured ball positions and the GP training states it gives
(``gp.training_states: smoothed``): against the batch least-squares posterior of the same
linear-Gaussian model, and against a ball's closed-form motion."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from pirem.dataset import contact_exclusions, dataset_from_record, smoothed_rollouts, training_set
from pirem.kinematics import SMOOTHER_PRIOR_STD, smooth
from pirem.spec import SpecError, parse_spec
from pirem.systems import Rollout, training_smoother
from pirem.systems import velocity

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier

DT, SIGMA = 0.025, 0.002


def batch_posterior(z: np.ndarray, q: float, order: int) -> np.ndarray:
    """Posterior means ``(K, order)`` of every state of one axis from all of ``z (K,)``, as one
    weighted least-squares problem in the unknowns ``(x_0, w_0..w_{K-2})``:
    ``x_k = F^k x_0 + sum_j F^(k-1-j) Gamma w_j`` with ``F, Gamma`` the zero-order hold of the chain
    of integrators (``scipy.linalg.expm``, not the smoother's own matrices), the prior
    ``x_0 ~ N([z_0, 0, 0], diag(sigma^2, 1, 1))``, ``w ~ N(0, q^2)`` and ``z_k = p_k + N(0, sigma^2)``."""
    zoh = scipy.linalg.expm(np.eye(order + 1, k=1) * DT)
    F, gamma = zoh[:order, :order], zoh[:order, order]
    K = z.size
    n_theta = order + K - 1
    prior_std = np.array([SIGMA, *SMOOTHER_PRIOR_STD[:order - 1]])
    rows = [np.hstack([np.diag(1.0 / prior_std), np.zeros((order, K - 1))]),
            np.hstack([np.zeros((K - 1, order)), np.eye(K - 1) / q])]
    rhs = [np.concatenate([[z[0] / SIGMA], np.zeros(order - 1)]), np.zeros(K - 1)]
    A = np.zeros((order, n_theta))
    A[:, :order] = np.eye(order)
    states = [A.copy()]
    for k in range(1, K):
        A = F @ A
        A[:, order + k - 1] += gamma
        states.append(A.copy())
    for A in states:
        rows.append(A[:1] / SIGMA)
    rhs.append(z / SIGMA)
    theta, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return np.stack([A @ theta for A in states])


@pytest.mark.parametrize("order,q", [(2, 0.5), (3, 1.0), (3, 0.2)])
def test_smoother_is_the_batch_posterior_of_every_state(order, q):
    """Every smoothed state equals the least-squares posterior mean over the whole record, on two
    axes at once (a ball that rolls, reverses and stops)."""
    t = np.arange(50) * DT
    rng = np.random.default_rng(order)
    truth = np.stack([0.3 - 0.4 * t + 0.35 * t ** 2 - 0.1 * t ** 3, -0.2 + 0.1 * t ** 2], axis=1)
    z = truth + rng.normal(0.0, SIGMA, truth.shape)
    est = smooth(z, DT, q, SIGMA, order)
    assert est.shape == (t.size, 2, order)
    for axis in range(2):
        np.testing.assert_allclose(est[:, axis], batch_posterior(z[:, axis], q, order), rtol=1e-6, atol=1e-9)


def test_smoothed_velocity_beats_the_filter_on_a_ball_rolling_down_a_tilt():
    """A ball that starts rolling at 5/7 g sin(3 deg) and is braked (closed-form motion): the
    smoothed velocity is at least twice as close to the truth as the constant-velocity filter's
    on-line estimate, and its position error is below the camera's noise."""
    t = np.arange(161) * DT
    a = 5.0 / 7.0 * 9.81 * np.sin(np.radians(3.0))
    v = np.where(t < 2.0, a * t, a * 2.0 - a * (t - 2.0))
    p = 0.6 - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT)])
    rng = np.random.default_rng(5)
    z = p + rng.normal(0.0, SIGMA, p.size)
    est = smooth(z[:, None], DT, 1.0, SIGMA, 3)[:, 0]
    f = velocity.init(z[:1], z[1:2], DT, 0.5, SIGMA, 2)
    v_filter = [f.mean[0, 1]]
    for zk in z[2:]:
        f, vk = velocity.update(f, zk[None])
        v_filter.append(vk[0])
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))
    v_smooth_err = rms(est[1:, 1] + v[1:])
    assert v_smooth_err < 0.5 * rms(np.asarray(v_filter) + v[1:])
    assert rms(est[:, 0] - p) < 0.5 * SIGMA


def _rollout(rng, T=40):
    x = np.zeros((T + 1, 3))
    x[:, 0] = 0.5 - 0.002 * np.arange(T + 1) + rng.normal(0, SIGMA, T + 1)
    x[:, 1] = -0.08 + rng.normal(0, 0.02, T + 1)
    x[:, 2] = np.linspace(0.0, -0.05, T + 1)
    return Rollout(x=x, u=np.full((T, 1), -0.001), t=np.arange(T + 1) * DT)


def test_training_set_learns_from_the_smoothed_states_and_the_record_rebuilds_it():
    spec = parse_spec({"system": {"kind": "ball_plate", "dims": 1, "velocity_estimate": "kalman"},
                       "algorithm": "pilco", "dt": DT, "horizon": 40, "start": {"mean": [0.5, 0, 0]},
                       "target": [0, 0, 0], "cost": {"kind": "saturating"}, "gp": {"training_states": "smoothed"}})
    smoother = training_smoother(spec)
    assert smoother == {"positions": [0], "velocities": [1], "order": 3, "dt": DT,
                        "process_std": spec.system.kalman_jerk_std, "noise_std": spec.system.position_noise_std}
    rng = np.random.default_rng(0)
    rollouts = [_rollout(rng), _rollout(rng)]
    X, Y, record = training_set(rollouts, "transition", None, smoother=smoother)
    est = smooth(rollouts[1].x[:, :1], DT, smoother["process_std"], SIGMA, 3)[:, 0]
    second = X[40:]
    np.testing.assert_allclose(second[:, 0], est[:-1, 0])            # position, smoothed
    np.testing.assert_allclose(second[:, 1], est[:-1, 1])            # velocity, smoothed
    np.testing.assert_array_equal(second[:, 2], rollouts[1].x[:-1, 2])   # tilt, as measured
    np.testing.assert_allclose(Y[40:, 1], np.diff(est[:, 1]))
    X2, Y2 = dataset_from_record(record, dict(enumerate(rollouts)))     # what load_gp rebuilds
    np.testing.assert_array_equal(X2, X)
    np.testing.assert_array_equal(Y2, Y)
    measured, _, plain = training_set(rollouts, "transition", None)
    assert "smoother" not in plain
    np.testing.assert_array_equal(measured[:40, :3], rollouts[0].x[:-1])
    assert smoothed_rollouts(rollouts, None)[0] is rollouts[0]


def test_a_smoother_leaves_out_as_many_transitions_before_a_contact_as_after():
    r = _rollout(np.random.default_rng(1))
    contact = np.zeros(40, bool)
    contact[20] = True                         # contact at the state x_21
    r = Rollout(x=r.x, u=r.u, t=r.t, extras={"fence_contact": contact})
    assert contact_exclusions([r], 3)[0]["steps"] == [20, 21, 22, 23, 24]
    assert contact_exclusions([r], 3, before=3)[0]["steps"] == list(range(17, 25))
    _, _, record = training_set([r], "transition", 3, smoother={"positions": [0], "velocities": [1], "order": 3,
                                                                 "dt": DT, "process_std": 1.0, "noise_std": SIGMA})
    assert record["excluded"][0]["steps"] == list(range(17, 25))


def test_smoothing_needs_measured_ball_positions():
    base = {"algorithm": "pilco", "dt": 0.05, "horizon": 40, "cost": {"kind": "saturating"}, "gp": {"training_states": "smoothed"}}
    with pytest.raises(SpecError, match="training_states: smoothed"):
        parse_spec({**base, "system": {"kind": "pendulum"}, "start": {"mean": [0, 0]}, "target": [3.14159, 0]})
    with pytest.raises(SpecError, match="position_noise_std > 0"):
        parse_spec({**base, "system": {"kind": "ball_plate", "dims": 1, "position_noise_std": 0.0},
                    "start": {"mean": [0.5, 0, 0]}, "target": [0, 0, 0]})
