"""The public implementations' pendulum tasks (issue 13): spec, physics, exploration, restarts."""
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from pirem.algorithms.dataset import transition_dataset
from pirem.algorithms.pilco import Pilco, random_policy, start_distribution
from pirem.algorithms.policy_search import predict_trajectory
from pirem.gp import ExactGP
from pirem.spec import SpecError, load_spec, parse_spec
from pirem.spec import spec_data as merged_spec_data
from pirem.systems import Rollout, make_system
from pirem.systems.pendulum import Pendulum, PendulumPlant

from .oracles import oscillation_period

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "experiments" / "pendulum"


def spec_data(task: str) -> dict:
    return yaml.safe_load((TASKS / f"pilco-{task}.yaml").read_text())


def test_per_state_measurement_noise_parses_and_scalar_still_works():
    ref = load_spec(TASKS / "pilco-reference.yaml")
    assert ref.system.measurement_noise_std == [0.1, 0.01]
    assert ref.system.noise_vector() == [0.1, 0.01]
    data = spec_data("reference")
    data["system"]["measurement_noise_std"] = 0.05
    assert parse_spec(data).system.noise_vector() == [0.05, 0.05]
    for bad, word in (([0.1], "one value per state"), ([0.1, -0.2], "non-negative"), (-1.0, "non-negative")):
        data["system"]["measurement_noise_std"] = bad
        with pytest.raises(SpecError, match=word):
            parse_spec(data)


def test_per_state_noise_has_the_given_std():
    """Monte Carlo: measured minus true state over many steps has the spec's per-state std."""
    plant, _ = make_system(load_spec(TASKS / "pilco-reference.yaml"))
    plant.reset(np.random.default_rng(0))
    err = []
    for _ in range(4000):
        y, info = plant.step(np.array([0.0]))
        err.append(y - info["true_state"])
    np.testing.assert_allclose(np.std(err, axis=0), [0.1, 0.01], rtol=0.05)
    assert np.all(np.abs(np.mean(err, axis=0)) < 4 * np.array([0.1, 0.01]) / np.sqrt(4000))


def test_plant_noise_scalar_and_zero():
    p = PendulumPlant(Pendulum(), np.zeros(2), np.zeros(2), noise_std=0.0)
    x0 = p.reset(np.random.default_rng(1))
    np.testing.assert_array_equal(x0, np.zeros(2))


def gym_rhs(g, m, l, u):
    """gym Pendulum: phi'' = 3 g / (2 l) sin(phi) + 3 / (m l^2) u, phi = 0 upright."""
    def f(t, y):
        dphi, phi = y
        return [3 * g / (2 * l) * np.sin(phi) + 3 / (m * l**2) * u, dphi]
    return f


def test_gym_task_is_the_gym_pendulum():
    """Our eq. 3.1 with the gym spec's parameters against gym's ODE in its own frame
    (phi = theta - pi), integrated independently."""
    spec = load_spec(TASKS / "pilco-gym.yaml")
    _, model = make_system(spec)
    real = Pendulum(**spec.system.real.model_dump(), dt=spec.dt)
    assert (real.gravity, real.mass, real.length, real.friction, real.dt) == (10.0, 1.0, 1.0, 0.0, 0.15)
    x = np.array([[0.0, 0.01], [1.5, 2.0], [-2.0, 3.0]])
    u = np.array([[2.0], [-2.0], [0.5]])
    got = x.copy()
    for _ in range(10):
        got = real.step(got, u)
    for i in range(3):
        y0 = [x[i, 0], x[i, 1] - np.pi]
        ref = solve_ivp(gym_rhs(10.0, 1.0, 1.0, u[i, 0]), (0, 1.5), y0, rtol=1e-11, atol=1e-12).y[:, -1]
        np.testing.assert_allclose(got[i], [ref[0], ref[1] + np.pi], atol=1e-6)


@pytest.mark.parametrize("task", ["reference", "gym"])
def test_task_small_angle_frequency(task):
    """Closed form: omega = sqrt(3 g / (2 l)) for a rod about its end (b = 0 for the check)."""
    spec = load_spec(TASKS / f"pilco-{task}.yaml")
    params = {**spec.system.real.model_dump(), "friction": 0.0, "substeps": 1}
    p = Pendulum(**params, dt=0.001)
    period = 2 * np.pi / np.sqrt(3 * params["gravity"] / (2 * params["length"]))
    assert abs(oscillation_period(p.step, [[0.0, 1e-3]], 0.001, 2.2 * period) - period) < 2e-3


def test_energy_without_friction_at_gym_gravity():
    """E = (m l^2 / 3) w^2 / 2 + m g l (1 - cos theta) / 2 is conserved (g = 10, m = 2, l = 0.5)."""
    p = Pendulum(friction=0.0, mass=2.0, length=0.5, gravity=10.0, dt=0.15)
    x = np.array([[3.0, 1.0]])
    energy = lambda x: 0.5 * (2.0 * 0.25 / 3) * x[:, 0] ** 2 + 2.0 * 10.0 * 0.5 * (1 - np.cos(x[:, 1])) / 2
    e0 = energy(x)
    for _ in range(40):
        x = p.step(x, np.zeros((1, 1)))
    np.testing.assert_allclose(energy(x), e0, rtol=1e-5)


def test_reference_friction_drains_the_energy_as_b_w_squared():
    """dE/dt = -b w^2: the energy lost over one step is b times the integral of w^2."""
    spec = load_spec(TASKS / "pilco-reference.yaml")
    p = Pendulum(**{**spec.system.real.model_dump(), "substeps": 1}, dt=0.001)
    energy = lambda x: 0.5 * x[:, 0] ** 2 / 3 + 9.82 * (1 - np.cos(x[:, 1])) / 2
    x = np.array([[4.0, 0.5]])
    e0, lost = energy(x)[0], 0.0
    for _ in range(1000):
        x1 = p.step(x, np.zeros((1, 1)))
        lost += 0.01 * 0.001 * 0.5 * (x[0, 0] ** 2 + x1[0, 0] ** 2)
        x = x1
    assert e0 - energy(x)[0] == pytest.approx(lost, rel=1e-4)


@pytest.mark.parametrize("levels", ["uniform", "extremes"])
def test_random_exploration_levels_and_hold(levels):
    data = spec_data("gym")
    data["stop"].update(random_levels=levels, random_hold_s=0.45)
    spec = parse_spec(data)
    u_max = np.array([2.0])
    pol = random_policy(spec, u_max, np.random.default_rng(0))
    u = np.array([pol(np.zeros(2), t) for t in range(spec.horizon)])[:, 0]
    blocks = u.reshape(-1, 3) if spec.horizon % 3 == 0 else u[: spec.horizon - spec.horizon % 3].reshape(-1, 3)
    assert np.all(blocks == blocks[:, :1])          # held for 0.45 s = 3 steps of 0.15 s
    if levels == "extremes":
        assert set(np.abs(u)) == {2.0} and len(set(np.sign(u))) == 2
    else:
        assert np.all(np.abs(u) <= 2.0) and len(set(np.abs(u))) > 2


def test_default_exploration_is_unchanged():
    """The thesis' random rollout: U(-u_max, u_max) held for 0.5 s, the draws as before."""
    spec = load_spec(TASKS / "pilco.yaml")
    u_max = np.array([5.0])
    pol = random_policy(spec, u_max, np.random.default_rng([0, 0]))
    u = np.array([pol(np.zeros(2), t) for t in range(spec.horizon)])[:, 0]
    expected = np.repeat(np.random.default_rng([0, 0]).uniform(-1.0, 1.0, size=(8, 1)) * 5.0, 5, axis=0)[:, 0]
    np.testing.assert_array_equal(u, expected)


def test_policy_restarts_keep_the_lowest_expected_cost():
    """The returned policy's expected cost, evaluated afresh on the GP rebuilt from the stored
    snapshot, is the recorded one, and with restarts it is never worse than the warm-started
    search alone (same GP, same first search; the restarts draw their policies afterwards)."""
    data = spec_data("reference")
    data.update(horizon=12)
    data["policy"].update(n_basis=4, max_iter=4)
    base = parse_spec(data)
    plant, model = make_system(base)
    rng = np.random.default_rng(5)
    x = [plant.reset(rng)]
    us = random_policy(base, np.array([2.5]), rng)
    u = []
    for t in range(base.horizon):
        u.append(us(x[-1], t))
        x.append(plant.step(u[-1])[0])
    history = [Rollout(x=np.array(x), u=np.array(u), t=np.arange(len(x)) * base.dt)]
    costs = {}
    for restarts in (0, 3):
        spec = base.model_copy(update={"policy": base.policy.model_copy(update={"restarts": restarts})})
        algo = Pilco(spec, model, np.array([2.5]))
        plan = algo.plan(1, history, np.random.default_rng([0, 1]))
        X, Y = transition_dataset(history, algo.angle_idx)
        gp = ExactGP.from_log_hyp(X, Y, np.asarray(plan.gp_snapshot["log_hyp"]))
        m0, s0 = start_distribution(spec)
        J = predict_trajectory(plan.policy, gp, m0, s0, spec.horizon, algo.cost, algo.angle_idx)[2]
        assert J == pytest.approx(plan.record.predicted_cost, rel=1e-9)
        assert plan.record.restarts == (restarts or None)
        costs[restarts] = J
    assert costs[3] <= costs[0] + 1e-12


#: Seeds the shipped specs were not tuned on: tuned on seeds 0-4, frozen before these were run
#: (docs/pilco-tasks.md); the gym spec was tuned again after seeds 5-9 had been seen.
UNSEEN_SEEDS = {"reference": "5-9", "thesis": "5-9", "gym": "10-14"}


def upright_to_the_end(true_states: np.ndarray, last_steps: int, tolerance: float) -> bool:
    """Oracle of a swing-up, from the plant's true states ``(T, 2)`` alone: the last
    ``last_steps`` angles lie within ``tolerance`` of upright, any odd multiple of pi."""
    theta = np.asarray(true_states, float)[-last_steps:, 1]
    return bool(np.all(np.abs(np.angle(np.exp(1j * (theta - np.pi)))) < tolerance))


@pytest.mark.slow
@pytest.mark.parametrize("task,median_rollouts", [("reference", 2), ("thesis", 3), ("gym", 5)])
def test_pilco_tasks_swing_up_on_unseen_seeds(tmp_path, task, median_rollouts):
    """The study of issue 30 through the CLI, on the seeds the specs were not tuned on: every
    run ends with a rollout whose true states stay upright (judged here from the stored states,
    not from the run's own success flag) within the spec's 10 rollouts, and the median of the
    real rollouts meets the issue's target (reference 2, gym 5, thesis 3)."""
    from pirem.store import RunReader

    from .cli_runner import run_cli

    path = TASKS / ("pilco.yaml" if task == "thesis" else f"pilco-{task}.yaml")
    spec = load_spec(path)
    proc = run_cli("train", path, "--out", tmp_path / "runs", "--seeds", UNSEEN_SEEDS[task], timeout=3600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rollouts = []
    for run in sorted((tmp_path / "runs").iterdir()):
        reader = RunReader(run)
        last = reader.summaries()[-1]
        final = reader.rollouts(last["iteration"], kind="train")[0]
        assert upright_to_the_end(final["extras"]["true_state"], spec.stop.success.last_steps,
                                  spec.stop.success.tolerance), run.name
        rollouts.append(last["real_rollouts"])
    assert len(rollouts) == 5 and max(rollouts) <= spec.stop.max_rollouts == 10
    assert np.median(rollouts) <= median_rollouts, rollouts


def test_degenerate_policy_kernel_is_detected():
    """Oracle: scipy's Cholesky rejects the kernel matrix of length-scales that underflow to
    zero or of NaN parameters; length-scales that overflow are flagged too (their squares are
    infinite); ordinary parameters pass."""
    from pirem.algorithms.pilco import degenerate_kernel, init_rbf_policy

    pol = init_rbf_policy(4, np.random.default_rng(0).normal(size=(30, 2)), np.array([2.0]), np.random.default_rng(1))
    theta = pol.get_params()
    assert not degenerate_kernel(pol, theta)
    for bad in (-400.0, np.nan):
        t = theta.copy()
        t[-1] = bad
        assert degenerate_kernel(pol, t)
        with pytest.raises(ValueError, match="infs or NaNs"), np.errstate(all="ignore"):
            pol.set_params(t)
    t = theta.copy()
    t[-1] = 400.0
    assert degenerate_kernel(pol, t) and 2 * t[-1] > np.log(np.finfo(float).max)


@pytest.mark.parametrize("change,message", [
    ({"algorithm": "pirem"}, "PILCO's"),
    ({"start": {"mean": [0.0, 0.0], "std": [0.1, 0.0]}}, "start.std > 0"),
])
def test_trig_policy_inputs_are_checked(change, message):
    """``policy.inputs: trig`` is PILCO's and needs a non-degenerate start (its input
    covariance is factorised); a plate spec has no angles for it."""
    data = {**spec_data("reference"), **change}
    with pytest.raises(SpecError, match=re.escape(message)):
        parse_spec(data)
    plate = merged_spec_data(ROOT / "experiments" / "ball_plate_1d_rigid" / "pilco.yaml").data
    plate["policy"]["inputs"] = "trig"
    with pytest.raises(SpecError, match="angles"):
        parse_spec(plate)


def test_trig_policy_run_stores_a_policy_that_replays(tmp_path):
    """A PILCO run with the policy on sin/cos stores it; the stored policy, rebuilt from the
    store, gives the stored rollout's controls from its measured states."""
    from pirem.algorithms.loop import policy_from_message
    from pirem.control.policies import TrigInputPolicy
    from pirem.store import RunReader

    from .stored_runs import trained

    data = spec_data("reference")
    data.update(horizon=15)
    data["policy"].update(n_basis=5, max_iter=5)
    data["stop"].update(max_rollouts=2)
    run = trained(tmp_path, parse_spec(data), "trig")
    reader = RunReader(run)
    policy = policy_from_message(next(reader.messages("/policy", iteration=1)).data)
    assert isinstance(policy, TrigInputPolicy)
    roll = reader.rollouts(1, kind="train")[0]
    u = np.array([policy(x, t) for t, x in enumerate(roll["x"][:-1])])
    np.testing.assert_allclose(u, roll["u"], rtol=1e-12, atol=1e-12)
