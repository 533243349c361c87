"""PyBullet ball-and-plate plant: physics oracles, soft balls, sensing, failures, KUKA."""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from sponge_mesh import settling  # noqa: E402
from pirem.spec import parse_spec, spec_data  # noqa: E402
from pirem.systems import make_system, run_episode  # noqa: E402
from pirem.systems.ball_plate import GRAVITY, BallPlateModel  # noqa: E402
from pirem.systems.bullet import balls  # noqa: E402
from pirem.systems.bullet.mesh import geodesic_frequency, geodesic_sphere  # noqa: E402
from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig, tilt_from_rotation, tilt_rotation  # noqa: E402

DT = 1.0 / 40.0


def plant(**kw) -> BulletBallPlate:
    base = dict(dims=2, noise_std=0.0, lag_s=0.0)
    base.update(kw)
    return BulletBallPlate(BulletConfig(**base))


def hold(pl: BulletBallPlate, steps: int, u=None):
    """Run ``steps`` controls (default zero); returns true states, infos."""
    xs, infos = [], []
    for k in range(steps):
        uk = np.zeros(pl.control_dim) if u is None else np.asarray(u(k), dtype=float)
        _, info = pl.step(uk)
        infos.append(info)
        if info["status"] != "ok":
            break
        xs.append(info["true_state"])
    return np.asarray(xs), infos


def fitted_acceleration(xs: np.ndarray, col: int = 0) -> float:
    t = np.arange(1, len(xs) + 1) * DT
    return 2.0 * np.polyfit(t, xs[:, col], 2)[0]


def test_tilt_convention_roundtrip():
    for tx, ty in [(0.1, 0.0), (0.0, -0.2), (0.05, 0.07)]:
        np.testing.assert_allclose(tilt_from_rotation(tilt_rotation(tx, ty)), [tx, ty], atol=1e-12)
    n = tilt_rotation(0.1, 0.0)[:, 2]
    assert n[0] > 0  # normal leans to +x: the +x edge is lower


#: The rigid ball's fitted acceleration is within 0.03 % of 5/7 g sin(theta) (measured:
#: -0.029 % at 2 deg, -0.006 % at 10 deg); 0.1 % leaves room for the fit, not for physics.
ROLLING_REL_TOL = 1e-3


@pytest.mark.parametrize("deg", [2.0, 4.0, 6.0, 8.0, 10.0])
def test_rigid_ball_rolls_at_five_sevenths_g_sin(deg):
    th = np.deg2rad(deg)
    pl = plant(ball="rigid", start_mean=(-0.5, 0.0, 0.0, 0.0, th, 0.0))
    try:
        pl.reset(np.random.default_rng(0))
        xs, infos = hold(pl, 40)
    finally:
        pl.close()
    assert len(xs) == 40 and all(i["status"] == "ok" for i in infos)
    a = fitted_acceleration(xs)
    assert a == pytest.approx(5.0 / 7.0 * GRAVITY * np.sin(th), rel=ROLLING_REL_TOL)
    assert np.max(np.abs(xs[:, 1])) < 1e-3


def test_rigid_ball_y_axis_sign():
    th = np.deg2rad(5.0)
    pl = plant(ball="rigid", start_mean=(0.0, 0.0, 0.0, 0.0, 0.0, -th))
    try:
        pl.reset(np.random.default_rng(0))
        xs, _ = hold(pl, 30)
    finally:
        pl.close()
    assert fitted_acceleration(xs, 1) == pytest.approx(-5.0 / 7.0 * GRAVITY * np.sin(th), rel=ROLLING_REL_TOL)


def test_rigid_plant_matches_model_under_ramp():
    """Measured tilt ramps with the command; positions follow the rolling model closely."""
    pl = plant(ball="rigid", dims=1, start_mean=(0.6, 0.0, 0.0))
    model = BallPlateModel(dims=1, dt=DT)
    lim = model.u_max[0]
    us = np.array([[-lim]] * 30 + [[lim]] * 30)
    try:
        x = pl.reset(np.random.default_rng(1))
        xs = [x]
        for u in us:
            x, info = pl.step(u)
            xs.append(info["true_state"])
    finally:
        pl.close()
    xm = model.rollout(xs[0], us)
    xs = np.asarray(xs)
    np.testing.assert_allclose(xs[:, 2], xm[:, 2], atol=1e-5)
    assert np.max(np.abs(xs[:, 0] - xm[:, 0])) < 0.01


def test_actuator_delay_and_lag():
    lim = np.deg2rad(6.0) * DT
    tilts = {}
    for lag, delay in ((0.0, 0), (0.0, 2), (0.1, 0)):
        pl = plant(ball="rigid", dims=1, lag_s=lag, delay_steps=delay, start_mean=(0.0, 0.0, 0.0))
        try:
            pl.reset(np.random.default_rng(0))
            _, infos = hold(pl, 30, u=lambda k: [lim] if k < 10 else [0.0])
        finally:
            pl.close()
        tilts[lag, delay] = np.array([i["tilt"][0] for i in infos])
        np.testing.assert_allclose(infos[-1]["command"][0], 10 * lim)
    ideal = tilts[0.0, 0]
    np.testing.assert_allclose(ideal[:10], lim * np.arange(1, 11), atol=1e-5)
    np.testing.assert_allclose(tilts[0.0, 2][2:], ideal[:-2], atol=1e-5)  # pure delay: shifted by 2 steps
    assert np.all(tilts[0.0, 2][:2] == pytest.approx(0.0, abs=1e-6))
    lagged = tilts[0.1, 0]
    assert np.all(lagged[:10] < ideal[:10]) and lagged[-1] == pytest.approx(10 * lim, rel=0.01)


def step_response(mount: str, lag: float, delay: int, size: float, steps: int = 40) -> np.ndarray:
    """Measured tilt after each control step when the command steps by ``size`` in step 0."""
    pl = plant(ball="rigid", dims=1, mount=mount, lag_s=lag, delay_steps=delay, rate_limit=np.deg2rad(120.0),
               start_mean=(0.0, 0.0, 0.0))
    try:
        pl.reset(np.random.default_rng(0))
        _, infos = hold(pl, steps, u=lambda k: [size] if k == 0 else [0.0])
    finally:
        pl.close()
    return np.array([i["tilt"][0] for i in infos])


def test_a_step_command_appears_delay_steps_later_then_follows_the_lag():
    """Plate mount: nothing moves for ``delay`` control steps; the command's ramp then goes
    through the first-order lag, y(t) = (s/dt)(t - tau(1 - exp(-t/tau))) during it and
    s - (s - y(dt)) exp(-(t - dt)/tau) after it (closed forms of a first-order lag)."""
    s, lag, delay = np.deg2rad(2.0), 0.1, 4
    tilt = step_response("plate", lag, delay, s)
    assert np.all(tilt[:delay] == 0.0)
    y_dt = s / DT * (DT - lag * (1.0 - np.exp(-DT / lag)))
    t_after = np.arange(0, len(tilt) - delay) * DT
    closed = s - (s - y_dt) * np.exp(-t_after / lag)
    # the 1 kHz discrete lag sees the ramp's end value of each 1 ms: ~h/2 early, 2 % of s at most
    np.testing.assert_allclose(tilt[delay:], closed, atol=0.02 * s)
    # after the ramp the lag decays exactly (while the remaining error is well above the ~1e-8 rad
    # resolution of the tilt read back from the plate's pose)
    ratios = (s - tilt[delay + 2:delay + 12]) / (s - tilt[delay + 1:delay + 11])
    np.testing.assert_allclose(ratios, np.exp(-DT / lag), rtol=1e-5)


def test_kuka_step_command_appears_delay_steps_later_and_follows_the_arm_lag():
    """KUKA mount: the delay is exact; the arm then tracks like a first-order lag of time
    constant ``lag_s`` (the per-step decay of the remaining error within 2 % of exp(-dt/lag))."""
    s, lag, delay = np.deg2rad(2.0), 0.1, 4
    tilt = step_response("kuka", lag, delay, s)
    rest = tilt[0]                                        # the arm's sag under the plate: ~0.01 deg
    assert np.all(np.abs(tilt[:delay] - rest) < np.deg2rad(0.005))
    assert tilt[delay] - rest > 0.1 * s
    err = tilt[-1] - tilt[delay + 2:delay + 10]
    np.testing.assert_allclose(err[1:] / err[:-1], np.exp(-DT / lag), rtol=0.02)
    assert tilt[-1] == pytest.approx(s + rest, abs=np.deg2rad(0.03))


def test_rigid_fence_contact_reported():
    pl = plant(ball="rigid", dims=1, fence_height=0.1, start_mean=(0.5, 0.0, np.deg2rad(5.0)))
    try:
        pl.reset(np.random.default_rng(0))
        xs, infos = hold(pl, 60)
    finally:
        pl.close()
    fc = np.array([i["fence_contact"] for i in infos])
    assert not fc[0] and fc[-1] and all(i["status"] == "ok" for i in infos)
    assert xs[-1, 0] == pytest.approx(1.0 - 0.1, abs=0.01)  # resting against the fence


def test_sponge_stable_at_15_degrees_short():
    pl = plant(ball="sponge", fence_height=0.15, start_mean=(-0.3, 0.0, 0.0, 0.0, np.deg2rad(15.0), 0.0))
    try:
        pl.reset(np.random.default_rng(0))
        xs, infos = hold(pl, 80)
    finally:
        pl.close()
    assert [i["status"] for i in infos] == ["ok"] * 80, infos[-1]["message"]
    assert np.all(np.isfinite(xs))
    assert any(i["fence_contact"] for i in infos)  # reached and leaned on the fence, still intact
    assert xs[-1, 0] > 0.7


def test_sponge_rolls_slower_than_rigid():
    th = np.deg2rad(5.0)
    acc = {}
    for kind in ("rigid", "sponge"):
        pl = plant(ball=kind, start_mean=(-0.5, 0.0, 0.0, 0.0, th, 0.0))
        try:
            pl.reset(np.random.default_rng(0))
            xs, _ = hold(pl, 40)
        finally:
            pl.close()
        acc[kind] = fitted_acceleration(xs)
    assert acc["rigid"] == pytest.approx(5.0 / 7.0 * GRAVITY * np.sin(th), rel=ROLLING_REL_TOL)
    assert 0.2 * acc["rigid"] < acc["sponge"] < 0.85 * acc["rigid"]


@pytest.mark.fast
def test_geodesic_frequency_inverts_the_mesh_vertex_count():
    for f in range(1, 6):
        assert geodesic_frequency(geodesic_sphere(f)[0].shape[0]) == f
    with pytest.raises(ValueError, match="no geodesic sphere has 100 vertices"):
        geodesic_frequency(100)


@pytest.mark.parametrize("frequency", [None, 2, 4])
def test_the_sponge_mesh_has_the_configured_vertices(frequency):
    """``soft_mesh_frequency`` f gives the geodesic sphere's 10 f^2 + 2 vertices (default 3: 92),
    on the ball's radius around its centre once settled (to 10 %: the contact flattens under
    the ball's weight)."""
    pl = plant(ball="sponge", soft_mesh_frequency=frequency, start_mean=(0.3, 0.0, 0.0, 0.0, 0.0, 0.0))
    try:
        pl.reset(np.random.default_rng(0))
        verts = balls.soft_vertices(pl.client, pl.ball)
    finally:
        pl.close()
    f = 3 if frequency is None else frequency
    assert verts.shape == (10 * f * f + 2, 3)
    r = np.linalg.norm(verts - verts.mean(axis=0), axis=1)
    np.testing.assert_allclose(r, pl.cfg.radius, rtol=0.10)
    assert np.median(r) == pytest.approx(pl.cfg.radius, rel=0.02)


def test_same_seed_same_rollout_other_seed_other_noise():
    def run(seed, kind):
        spec = _spec(dims=2, ball=kind, noise=0.002, horizon=12)
        pl, _ = make_system(spec)
        try:
            r = run_episode(pl, lambda x, t: np.array([0.002, -0.001]), 12, np.random.default_rng(seed))
        finally:
            pl.close()
        return r

    for kind in ("rigid", "sponge"):
        a, b, c = run(3, kind), run(3, kind), run(4, kind)
        assert a.ok and a.steps == 12
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.extras["true_state"], b.extras["true_state"])
        assert not np.allclose(a.x[:, :2], c.x[:, :2], atol=1e-6)
        # noise-free true positions agree across seeds: only the sensor differs
        np.testing.assert_allclose(a.extras["true_state"][:, :2], c.extras["true_state"][:, :2], atol=1e-9)
        assert np.max(np.abs(a.x[1:, :2] - a.extras["true_state"][:, :2])) < 0.01  # measured = true + 2 mm noise


def test_velocity_is_difference_of_measured_positions():
    spec = _spec(dims=1, ball="rigid", noise=0.003, horizon=10)
    pl, _ = make_system(spec)
    try:
        r = run_episode(pl, lambda x, t: np.array([0.002]), 10, np.random.default_rng(0))
    finally:
        pl.close()
    np.testing.assert_allclose(r.x[1:, 1], np.diff(r.x[:, 0]) / DT, atol=1e-12)
    assert r.x.shape == (11, 3)


def test_info_keys_and_make_system_shapes():
    spec = _spec(dims=2, ball="rigid", noise=0.0, horizon=5)
    pl, model = make_system(spec)
    try:
        x = pl.reset(np.random.default_rng(0))
        x1, info = pl.step(np.array([1.0, -1.0]))  # clipped to the rate limit
    finally:
        pl.close()
    assert x.shape == (6,) and x1.shape == (6,) and model.state_dim == 6 and model.control_dim == 2
    np.testing.assert_allclose(info["command"], [model.u_max[0], -model.u_max[1]])
    for key in ("status", "message", "fence_contact", "true_state", "tilt", "ball_position", "plate_position"):
        assert key in info
    assert info["ball_position"].shape == (3,) and info["tilt"].shape == (2,)
    np.testing.assert_allclose(x[:2], [0.6, 0.7], atol=1e-3)


def test_ball_off_plate_ends_episode_without_raising():
    spec = _spec(dims=1, ball="rigid", noise=0.0, horizon=200, fence=0.0, start=(0.8, 0.0, np.deg2rad(8.0)))
    pl, _ = make_system(spec)
    try:
        r = run_episode(pl, lambda x, t: np.zeros(1), 200, np.random.default_rng(0))
    finally:
        pl.close()
    assert r.status == "ball_off_plate" and "left the plate" in r.message and r.steps < 200


def test_nan_control_and_ball_through_plate():
    pl = plant(ball="rigid")
    try:
        pl.reset(np.random.default_rng(0))
        x, info = pl.step(np.array([np.nan, 0.0]))
        assert info["status"] == "nan" and info["message"]
        pl.reset(np.random.default_rng(0))
        import pybullet as p

        p.resetBasePositionAndOrientation(pl.ball, [0.6, 0.7, -0.3], [0, 0, 0, 1], physicsClientId=pl.client)
        p.resetBaseVelocity(pl.ball, [0, 0, 0], [0, 0, 0], physicsClientId=pl.client)
        x, info = pl.step(np.zeros(2))
        assert info["status"] == "ball_through_plate" and "below" in info["message"]
        x, info = pl.step(np.zeros(2))  # a dead episode keeps reporting, never raises
        assert info["status"] != "ok"
    finally:
        pl.close()


def test_exploding_soft_ball_is_reported(monkeypatch):
    """A probe of PyBullet: stiffness 5000 at 1 kHz explodes; the first step reports it."""
    stiff = dataclasses.replace(balls.SOFT_BALLS["sponge"], stiffness=5000.0, damping=0.02)
    monkeypatch.setitem(balls.SOFT_BALLS, "sponge", stiff)
    pl = plant(ball="sponge", start_mean=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    try:
        r = run_episode(pl, lambda x, t: np.zeros(2), 40, np.random.default_rng(0))
    finally:
        pl.close()
    assert r.status == "exploded" and "exploded" in r.message and r.steps < 40


def test_kuka_plate_follows_command_with_lag_and_ball_rolls_right_way():
    pl = plant(ball="rigid", mount="kuka", lag_s=0.1, rate_limit=np.deg2rad(60.0),
               start_mean=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    step = np.deg2rad(1.0)
    try:
        pl.reset(np.random.default_rng(0))
        _, infos = hold(pl, 40, u=lambda k: [step, -step] if k < 4 else [0.0, 0.0])
    finally:
        pl.close()
    assert all(i["status"] == "ok" for i in infos)
    tilt = np.array([i["tilt"] for i in infos])
    cmd = np.array([i["command"] for i in infos])
    np.testing.assert_allclose(cmd[-1], [4 * step, -4 * step])
    assert np.all(np.abs(tilt[3] - cmd[3]) > np.deg2rad(0.3))  # lags behind the command
    assert np.all(np.abs(tilt[-1] - cmd[-1]) < np.deg2rad(0.2))  # reached within a second
    ts = np.array([i["true_state"] for i in infos])
    assert ts[-1, 0] > 0.05 and ts[-1, 1] < -0.05  # +theta_x -> +x, -theta_y -> -y


def _spec(dims, ball, noise, horizon, fence=0.05, mount="plate", start=None):
    n = 3 * dims
    mean = list(start) if start is not None else ([0.6] if dims == 1 else [0.6, 0.7]) + [0.0] * (n - dims)
    return parse_spec(dict(
        system=dict(kind="ball_plate", dims=dims, ball=ball, position_noise_std=noise, fence_height=fence,
                    mount=mount, actuator=dict(lag_s=0.05, delay_steps=1)),
        dt=DT, horizon=horizon, start=dict(mean=mean, std=0.0), target=[0.0] * n,
        cost=dict(kind="quadratic", Q=[1.0] * n, R=[1.0] * dims, Qf=[1.0] * n)))


@pytest.mark.slow
@pytest.mark.parametrize("deg", [10.0, 15.0])
def test_sponge_stable_for_ten_seconds(deg):
    """(The water ball, a rigid multibody: tests/test_water_ball.py.)"""
    pl = plant(ball="sponge", fence_height=0.15, start_mean=(0.0, 0.0, 0.0, 0.0, np.deg2rad(deg), np.deg2rad(deg / 3)))
    try:
        pl.reset(np.random.default_rng(0))
        xs, infos = hold(pl, 400)
    finally:
        pl.close()
    assert [i["status"] for i in infos] == ["ok"] * 400, infos[-1]["message"]
    assert np.all(np.isfinite(xs))


def robot_finals(ball: str, episodes: int = 7, deg: float = 6.0) -> np.ndarray:
    """Start and final true x of ``episodes`` executions of one policy (ramp the tilt to 6 deg
    towards the centre in 1 s, hold) on the robot study's KUKA plate, start 0.30 +- 0.01 m."""
    from pirem.algorithms import build_experiment
    from pirem.algorithms.loop import evaluate
    from pirem.spec import load_spec

    spec = load_spec(ROOT / "experiments" / "robot" / f"{ball}-pirem-ilqr-open.yaml")
    spec = spec.model_copy(update={"horizon": 100, "start": spec.start.model_copy(update={"std": [0.01, 0.0, 0.0]}),
                                   "stop": spec.stop.model_copy(update={"evaluation_episodes": episodes})})
    exp = build_experiment(spec)
    lim = float(exp.u_max[0])
    ramp = int(round(np.deg2rad(deg) / lim))
    try:
        rollouts = evaluate(exp, lambda x, t: np.array([-lim if t < ramp else 0.0]), 0)
    finally:
        exp.plant.close()
    assert all(r.status == "ok" for r in rollouts)
    return np.array([[r.extras["true_state"][0][0], r.extras["true_state"][-1][0]] for r in rollouts])


def test_one_policy_on_seven_rice_episodes_gives_different_outcomes_the_sponge_the_same():
    """Thesis fig. 3.12: under one policy and nearly the same start the rice balloon stays stuck
    in some episodes and rolls past the centre in others (its lumps, stiffness and friction are
    drawn per episode); the sponge's seven episodes end within a few centimetres (their starts
    spread by ~3 cm)."""
    rice, sponge = robot_finals("rice"), robot_finals("sponge")
    moved = rice[:, 0] - rice[:, 1]
    assert np.any(moved < 0.05), rice          # stuck: moved less than 5 cm in 2.5 s
    assert np.any(rice[:, 1] < -0.1), rice     # rolled past the centre
    assert np.ptp(rice[:, 1]) > 0.3
    assert np.ptp(sponge[:, 1]) < 0.08, sponge
    assert np.ptp(rice[:, 1]) > 4 * np.ptp(sponge[:, 1])
    assert np.all(sponge[:, 0] - sponge[:, 1] > 0.2)


@pytest.mark.slow
def test_kuka_sponge_runs():
    pl = plant(ball="sponge", mount="kuka", lag_s=0.1, start_mean=(0.3, 0.3, 0.0, 0.0, 0.0, 0.0))
    try:
        pl.reset(np.random.default_rng(0))
        xs, infos = hold(pl, 80, u=lambda k: [-0.0026, -0.0026] if k < 45 else [0.0, 0.0])
    finally:
        pl.close()
    assert all(i["status"] == "ok" for i in infos)
    assert xs[-1, 0] < 0.2 and xs[-1, 1] < 0.2


def test_pybullet_build_banner_does_not_reach_the_user():
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", "import pirem.systems.bullet.replay; print('imported')"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "imported\n" and res.stderr == ""


def test_the_shipped_sponge_comes_to_rest_where_the_92_vertex_shell_rocks():
    """The hold rule asks for 5 cm/s at the end.  Rolled in at 12 cm/s onto a level plate, the
    shipped specs' sponge (162 vertices) stays under it from its first reversal on; the
    92-vertex shell rocks on its facets above it for more than half a second
    (``benchmarks/sponge_mesh.py --settle``)."""
    shipped_specs = [ROOT / "experiments" / d / "_base.yaml" for d in ("ball_plate_1d", "ball_plate_2d")]
    shipped_specs += sorted((ROOT / "experiments" / "robot").glob("sponge-*.yaml"))
    assert len(shipped_specs) == 6
    for path in shipped_specs:
        assert spec_data(path).data["system"]["sponge_vertices"] == 162, path
    shipped, rest = settling(geodesic_frequency(162), 0.12, {}, rock_s=1.0)
    assert max(shipped) < 0.05 and rest == 0.0
    coarse, rest = settling(geodesic_frequency(92), 0.12, {}, rock_s=1.0)
    assert max(coarse) > 0.05 and rest > 0.5
