"""Rules of the ball-and-plate study: success at rest on the true state, fence-contact
filtering of the GP's training data, per-output input subsets of the GP."""
from pathlib import Path

import numpy as np
import pytest

from pirem.algorithms.dataset import (active_inputs, contact_exclusions, dataset_from_record, gp_snapshot,
                                      training_set, transition_columns, residual_columns)
from pirem.algorithms.loop import is_success
from pirem.gp import ExactGP, SparseGP, propagate
from pirem.gp.sparse import fitc_nlml
from pirem.spec import InputGroup, SpecError, load_spec, parse_spec
from pirem.systems import Rollout, contact_margin, velocity
from pirem.systems.bullet.plant import FENCE_MARGIN

ROOT = Path(__file__).resolve().parents[1]
SPEC_1D = ROOT / "experiments" / "ball_plate_1d_rigid" / "pirem-ilqr-closed.yaml"
SPEC_2D = ROOT / "experiments" / "ball_plate_2d_rigid" / "pilco.yaml"
DT = 0.025


# ------------------------------------------------------------------ success at rest
def plate_rollout(true_x: np.ndarray, true_v: np.ndarray, noise: float = 0.0, seed: int = 0) -> Rollout:
    """A 1D rollout ``[x, vx, theta]`` of 160 steps whose true state is given; the
    measured state is the true one plus ``noise`` on the position and velocity."""
    T = true_x.size - 1
    true = np.column_stack([true_x, true_v, np.zeros(T + 1)])
    rng = np.random.default_rng(seed)
    meas = true.copy()
    meas[:, :2] += noise * rng.standard_normal((T + 1, 2))
    return Rollout(x=meas, u=np.zeros((T, 1)), t=np.arange(T + 1) * DT, extras={"true_state": true[1:]})


def test_success_needs_the_ball_at_rest_at_the_centre():
    spec = load_spec(SPEC_1D)
    T = spec.horizon
    # at rest 1 cm from the centre: success
    assert is_success(plate_rollout(np.full(T + 1, 0.01), np.zeros(T + 1)), spec)
    # rolling through the centre at 15 cm/s: within 5 cm over the last 5 steps (1.9 cm of travel), not at rest
    t = np.arange(T + 1) * DT
    x = 0.15 * (t - t[-3])
    assert np.all(np.abs(x[-5:]) <= 0.05)
    assert not is_success(plate_rollout(x, np.full(T + 1, 0.15)), spec)
    # 4.9 cm/s at the last step is at rest, 5.1 cm/s is not (the 5 cm/s of the criterion)
    v = np.zeros(T + 1)
    v[-1] = 0.049
    assert is_success(plate_rollout(np.zeros(T + 1), v), spec)
    v[-1] = 0.051
    assert not is_success(plate_rollout(np.zeros(T + 1), v), spec)
    # at rest, but 6 cm off on one of the last 5 steps
    x = np.zeros(T + 1)
    x[-4] = 0.06
    assert not is_success(plate_rollout(x, np.zeros(T + 1)), spec)


def test_success_is_judged_on_the_true_state_not_the_noisy_measurement():
    spec = load_spec(SPEC_1D)
    T = spec.horizon
    # measured velocity noise of 0.2 m/s: the measurement says "moving", the true ball is at rest
    noisy = plate_rollout(np.zeros(T + 1), np.zeros(T + 1), noise=0.2)
    assert np.abs(noisy.x[-1, 1]) > 0.05 or np.abs(noisy.x[-5:, 0]).max() > 0.05
    assert is_success(noisy, spec)
    measured = spec.model_copy(update={"stop": spec.stop.model_copy(update={
        "success": spec.stop.success.model_copy(update={"judged_on": "measured"})})})
    assert not is_success(noisy, measured)
    # the true ball is 20 cm away while the measurement (a broken sensor) says centre
    r = plate_rollout(np.zeros(T + 1), np.zeros(T + 1))
    r.extras["true_state"][:, 0] = 0.2
    assert not is_success(r, spec)
    # a rollout that ended early never succeeds
    short = plate_rollout(np.zeros(T), np.zeros(T))
    assert not is_success(short, spec)


def test_success_spec_rejects_bad_indices():
    data = load_spec(SPEC_1D).model_dump(mode="json")
    data["stop"]["success"]["final_dims"] = [3]
    with pytest.raises(SpecError, match="final_dims"):
        parse_spec(data)
    data["stop"]["success"]["final_dims"] = [1]
    data["stop"]["success"]["final_tolerance"] = [0.05, 0.05]
    with pytest.raises(SpecError, match="final_tolerance"):
        parse_spec(data)


# ------------------------------------------------------------------ fence contact
def run_to_the_fence(velocity_estimate: str = "difference"):
    """A real PyBullet rollout built to hit the fence: the rigid ball starts 0.6 m out and
    the plate tilts towards the +x fence at the rate limit, then levels out."""
    from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig
    from pirem.systems.base import run_episode

    cfg = BulletConfig(dims=1, ball="rigid", start_mean=(0.6, 0.0, 0.0), noise_std=0.002,
                       velocity_estimate=velocity_estimate)
    plant = BulletBallPlate(cfg)
    lim = cfg.rate_limit * cfg.dt

    def policy(x, t):
        return np.array([lim if t < 40 else -lim if t < 80 else 0.0])

    try:
        r = run_episode(plant, policy, 120, np.random.default_rng(3), -np.full(1, lim), np.full(1, lim))
    finally:
        plant.close()
    return r, cfg


@pytest.fixture(scope="module")
def fence_rollout():
    return run_to_the_fence()


def test_contact_flags_match_the_geometry(fence_rollout):
    """Contact is decided from the measured state alone, and no true contact is missed."""
    r, cfg = fence_rollout
    contact = np.asarray(r.extras["fence_contact"], bool)
    x_true = np.asarray(r.extras["true_state"])[:, 0]
    v_true = np.asarray(r.extras["true_state"])[:, 1]
    assert r.ok and contact.any() and not contact.all()
    # closed form: the fence (height h < r) meets the ball at its top edge, reached when the
    # centre is within sqrt(r^2 - (r - h)^2) of the fence face (the tilt <= 6 deg changes it < 1 mm)
    reach = np.sqrt(cfg.radius**2 - (cfg.radius - cfg.fence_height) ** 2)
    d = cfg.half_extent - np.abs(x_true)
    assert np.all(contact[d < reach - 2e-3])                      # overlapping at the end of a step: contact
    # the flag is the measured rule: measured gap below reach + margin + measured travel in a step
    x_meas, v_meas = r.x[1:, 0], r.x[1:, 1]
    rule = cfg.half_extent - np.abs(x_meas) < reach + FENCE_MARGIN + np.abs(v_meas) * DT
    np.testing.assert_array_equal(contact, rule)
    travel = np.abs(v_true).max() * DT                            # within a step the ball moves <= this
    d_prev = np.concatenate([[cfg.half_extent - 0.6], d[:-1]])
    noise = 4 * cfg.noise_std
    assert np.all(np.minimum(d, d_prev)[contact] < reach + FENCE_MARGIN + 2 * travel + noise)


def test_fence_contact_transitions_stay_out_of_the_training_set(fence_rollout):
    r, cfg = fence_rollout
    free = Rollout(x=r.x[:31], u=r.u[:30], t=r.t[:31],
                   extras={k: v[:30] for k, v in r.extras.items()})   # before the ball reaches the fence
    rollouts = [free, r]
    margin = 2
    excluded = contact_exclusions(rollouts, margin)
    assert [e["iteration"] for e in excluded] == [1]
    steps = np.asarray(excluded[0]["steps"])
    contact = np.flatnonzero(np.asarray(r.extras["fence_contact"], bool))   # contact at state x_{t+1}
    # every transition that starts or ends in contact, and the `margin` after each, is out
    expected = set()
    for c in contact:
        s = c + 1                              # the state index in contact
        expected |= {t for t in range(s - 1, s + margin + 1) if 0 <= t < r.steps}
    assert set(steps.tolist()) == expected
    X, Y, record = training_set(rollouts, "transition", margin)
    assert X.shape[0] == free.steps + r.steps - len(expected)
    # no row of the training set starts at a state in contact (brute force over the rows)
    in_contact = r.x[1:][np.asarray(r.extras["fence_contact"], bool)]
    for row in in_contact:
        assert not np.any(np.all(np.isclose(X[:, :3], row[None], atol=0.0, rtol=0.0), axis=1))
    # the record names them and the reason, and rebuilds the same data
    assert record["excluded"] == [{"iteration": 1, "steps": sorted(expected), "reason": "fence contact"}]
    X2, Y2 = dataset_from_record(record, {0: free, 1: r})
    np.testing.assert_array_equal(X, X2)
    np.testing.assert_array_equal(Y, Y2)
    # null margin keeps everything
    X3, _, rec3 = training_set(rollouts, "transition", None)
    assert X3.shape[0] == free.steps + r.steps and rec3["excluded"] == []
    # the residual set leaves out the same transitions
    x_a = np.zeros((r.steps + 1, 3))
    u_a = np.zeros((r.steps, 1))
    Xr, _, rec_r = training_set(rollouts, "residual", margin, x_a=x_a, u_a=u_a)
    assert Xr.shape[0] == X.shape[0] and rec_r["excluded"] == record["excluded"]


def test_auto_margin_keeps_no_transition_with_the_bounce_in_its_velocity():
    """The constant-acceleration filter rings for about 1 s after the bounce: with the 2-step
    margin some kept transitions carry a velocity error above 0.2 m/s (against the simulator's
    true velocity); with ``auto`` (its settling time) every kept transition is within 0.1 m/s,
    as the filter is on free rolling (its RMS error there is about 0.02 m/s)."""
    r, cfg = run_to_the_fence("kalman_ca")
    v_true = np.asarray(r.extras["true_state"])[:, 1]            # true_state[t]: the state x_{t+1}
    err = np.concatenate([[0.0], np.abs(r.x[1:, 1] - v_true)])
    spec = load_spec(SPEC_2D)
    spec = spec.model_copy(update={"gp": spec.gp.model_copy(update={"contact_margin_steps": "auto"})})
    assert spec.system.velocity_estimate == "kalman_ca"
    auto = contact_margin(spec)
    worst = {}
    for margin in (2, auto):
        out = set(contact_exclusions([r], margin)[0]["steps"])
        kept = np.array([t for t in range(r.steps) if t not in out])
        worst[margin] = np.maximum(err[kept], err[kept + 1]).max()
    assert auto > 2 and worst[2] > 0.2 and worst[auto] < 0.1


def test_auto_margin_is_the_settling_time_of_the_spec_estimate():
    spec = load_spec(SPEC_1D)
    for estimate, std, order in (("kalman", 0.7, 2), ("kalman_ca", 1.5, 3)):
        s = spec.model_copy(update={
            "system": spec.system.model_copy(update={"velocity_estimate": estimate, "kalman_accel_std": 0.7,
                                                     "kalman_jerk_std": 1.5, "position_noise_std": 0.003}),
            "gp": spec.gp.model_copy(update={"contact_margin_steps": "auto"})})
        assert contact_margin(s) == velocity.settling_steps(spec.dt, std, 0.003, order)
    s = spec.model_copy(update={"system": spec.system.model_copy(update={"velocity_estimate": "difference"}),
                                "gp": spec.gp.model_copy(update={"contact_margin_steps": "auto"})})
    assert contact_margin(s) == 1
    assert contact_margin(spec) == spec.gp.contact_margin_steps == 2      # an explicit margin is kept
    data = spec.model_dump(mode="json")
    for bad in ("sometimes", -1):
        data["gp"]["contact_margin_steps"] = bad
        with pytest.raises(SpecError, match="contact_margin_steps"):
            parse_spec(data)


def test_gp_snapshot_records_the_excluded_transitions(fence_rollout):
    r, _ = fence_rollout
    X, Y, record = training_set([r], "transition", 2)
    gp = ExactGP.from_log_hyp(X, Y, np.tile([0.0, 0.0, -3.0, 0.0, -2.0, -6.0], (3, 1)))
    snap = gp_snapshot(gp, record, X)
    assert snap["data"]["excluded"][0]["reason"] == "fence contact"
    assert snap["n_data"] == r.steps - len(snap["data"]["excluded"][0]["steps"])


# ------------------------------------------------------------------ per-output input subsets
def toy_data(seed=0, N=120):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, 4))
    Y = np.column_stack([np.sin(X[:, 0]) + 0.3 * X[:, 1], np.cos(X[:, 2]) * X[:, 3]])
    return X, Y + 0.01 * rng.standard_normal(Y.shape)


ACTIVE = np.array([[1, 1, 0, 0], [0, 0, 1, 1]], dtype=bool)


def test_subset_of_everything_is_the_full_input_gp():
    X, Y = toy_data()
    full = ExactGP.fit(X, Y, np.random.default_rng(1), restarts=1)
    every = ExactGP.fit(X, Y, np.random.default_rng(1), restarts=1, active=np.ones((2, 4), bool))
    np.testing.assert_array_equal(full.log_hyp, every.log_hyp)


def test_inactive_inputs_give_the_gp_on_the_active_ones():
    """Oracle: a GP fitted on the active columns alone, per output."""
    X, Y = toy_data()
    masked = ExactGP.fit(X, Y, np.random.default_rng(1), restarts=0, active=ACTIVE)
    Xs = np.random.default_rng(2).normal(size=(30, 4))
    m, v = masked.predict(Xs)
    for e in range(2):
        cols = np.flatnonzero(ACTIVE[e])
        alone = ExactGP.fit(X[:, cols], Y[:, [e]], np.random.default_rng(1), restarts=0)
        # same hyperparameters on the active columns: the same predictor to rounding
        h = masked.log_hyp[e]
        same = ExactGP.from_log_hyp(X[:, cols], Y[:, [e]], np.concatenate([h[cols], h[-2:]])[None])
        ms, vs = same.predict(Xs[:, cols])
        np.testing.assert_allclose(m[:, e], ms[:, 0], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(v[:, e], vs[:, 0], rtol=1e-5, atol=1e-9)
        # and the evidence maximisation finds the same optimum
        ma, _ = alone.predict(Xs[:, cols])
        np.testing.assert_allclose(m[:, e], ma[:, 0], atol=5e-3 * np.std(Y[:, e]))
    # moment matching: the masked GP of a Gaussian input equals the subset GP of its marginal
    mu = np.array([0.2, -0.1, 0.3, 0.1])
    S = np.diag([0.1, 0.2, 0.05, 0.1]) + 0.02
    M, _, _ = propagate(masked, mu, S)
    for e in range(2):
        cols = np.flatnonzero(ACTIVE[e])
        h = masked.log_hyp[e]
        same = ExactGP.from_log_hyp(X[:, cols], Y[:, [e]], np.concatenate([h[cols], h[-2:]])[None])
        Me, _, _ = propagate(same, mu[cols], S[np.ix_(cols, cols)])
        np.testing.assert_allclose(M[e], Me[0], rtol=1e-6, atol=1e-8)


def test_fitc_with_inactive_inputs_matches_fitc_on_the_active_ones():
    X, Y = toy_data(N=300)
    sp = SparseGP.fit(X, Y, 25, np.random.default_rng(1), restarts=0, max_iter=60, active=ACTIVE)
    U = np.asarray(sp.inducing)
    for e in range(2):
        cols = np.flatnonzero(ACTIVE[e])
        h = sp.log_hyp[e]
        f_full, _, _, _ = fitc_nlml(X, Y[:, [e]], h[None], U)
        f_sub, _, _, _ = fitc_nlml(X[:, cols], Y[:, [e]], np.concatenate([h[cols], h[-2:]])[None], U[:, cols])
        np.testing.assert_allclose(f_full, f_sub, rtol=1e-6)
    # the inactive length-scales were not optimised
    assert sp.fit_info["active"] == ACTIVE.astype(int).tolist()


def test_input_groups_map_to_columns():
    groups = [InputGroup(states=[0, 2, 4], controls=[0]), InputGroup(states=[1, 3, 5], controls=[1])]
    cols = transition_columns(6, 2)
    mask = active_inputs(cols, groups, 6)
    assert [c for c, a in zip(cols, mask[0]) if a] == ["x0", "x2", "x4", "u0"]
    assert [c for c, a in zip(cols, mask[3]) if a] == ["x1", "x3", "x5", "u1"]
    rmask = active_inputs(residual_columns(6, 2), groups, 6)
    assert [c for c, a in zip(residual_columns(6, 2), rmask[4]) if a] == ["xa0", "xa2", "xa4", "ua0",
                                                                            "dx0", "dx2", "dx4", "du0"]
    assert active_inputs(cols, None, 6) is None
    # angles: sin/cos features belong to their state
    cols = transition_columns(2, 1, (1,))
    mask = active_inputs(cols, [InputGroup(states=[0], controls=[]), InputGroup(states=[1], controls=[0])], 2)
    assert [c for c, a in zip(cols, mask[1]) if a] == ["x1", "sin(x1)", "cos(x1)", "u0"]


def test_input_groups_must_cover_every_state_once():
    data = load_spec(SPEC_2D).model_dump(mode="json")
    data["gp"]["input_groups"] = [{"states": [0, 2, 4], "controls": [0]}, {"states": [1, 3], "controls": [1]}]
    with pytest.raises(SpecError, match="every state index"):
        parse_spec(data)
    data["gp"]["input_groups"] = [{"states": [0, 2, 4], "controls": [0]}, {"states": [1, 3, 5], "controls": [2]}]
    with pytest.raises(SpecError, match="control indices"):
        parse_spec(data)
    data["gp"]["input_groups"] = [{"states": [0, 1, 2, 3, 4, 5], "control": [0]}]
    with pytest.raises(SpecError, match="unknown key"):
        parse_spec(data)


def test_measurement_noise_does_not_accumulate_in_the_belief():
    """``gp.noise: measurement``: one belief step adds the latent predictive covariance only;
    with ``process`` it adds the learned noise variances sn^2 on top (PILCO, thesis 2.3)."""
    from pirem.algorithms.belief_ilqr import GPBeliefDynamics
    from pirem.gaussian import pack, unpack

    X, Y = toy_data()
    Y3 = np.column_stack([Y, 0.5 * Y[:, 0]])[:, :3]
    gp = ExactGP.fit(X, Y3, np.random.default_rng(1), restarts=0)    # 3 states + 1 control
    m, s = np.array([0.1, -0.2, 0.3]), np.diag([0.02, 0.03, 0.01])
    u = np.array([0.2])
    m_p, s_p = unpack(GPBeliefDynamics(gp, 3)(pack(m, s)[None], u[None])[0])
    m_m, s_m = unpack(GPBeliefDynamics(gp, 3, process_noise=False)(pack(m, s)[None], u[None])[0])
    np.testing.assert_allclose(m_p, m_m, rtol=1e-12)
    np.testing.assert_allclose(s_p - s_m, np.diag(np.exp(2 * np.asarray(gp.log_hyp)[:, -1])), rtol=1e-9, atol=1e-14)


def test_input_groups_with_explicit_inputs():
    groups = [InputGroup(states=[0], inputs=[1]), InputGroup(states=[1], inputs=[1, 2], controls=[0]),
              InputGroup(states=[2], inputs=[2], controls=[0])]
    cols = transition_columns(3, 1)
    mask = active_inputs(cols, groups, 3)
    assert [[c for c, a in zip(cols, row) if a] for row in mask] == [["x1"], ["x1", "x2", "u0"], ["x2", "u0"]]
    data = load_spec(SPEC_1D).model_dump(mode="json")
    data["gp"]["input_groups"] = [{"states": [0, 1, 2], "inputs": [3]}]
    with pytest.raises(SpecError, match="inputs must be state indices"):
        parse_spec(data)
