"""The hold rule (a policy counts when at least ``hold_successes`` of its evaluation episodes
end at rest at the centre), the incumbent policy of a run, and evaluation episodes run in
forked workers (bit for bit the episodes run in turn)."""
from pathlib import Path

import numpy as np
import pytest

from pirem.algorithms import build_experiment
from pirem.algorithms.loop import evaluate, evaluation_summary, incumbent, is_success
from pirem.spec import SpecError, load_spec, parse_spec, spec_data
from pirem.systems import Rollout

ROOT = Path(__file__).resolve().parents[1]
PLATE_1D = ROOT / "experiments" / "ball_plate_1d_rigid" / "pirem-ilqr-closed.yaml"
DT = 0.025


def plate_rollout(final_x: float, final_v: float, steps: int) -> Rollout:
    """A 1D plate rollout whose true ball ends at ``final_x`` moving at ``final_v``."""
    true = np.zeros((steps + 1, 3))
    true[:, 0] = final_x
    true[-1, 1] = final_v
    return Rollout(x=true.copy(), u=np.zeros((steps, 1)), t=np.arange(steps + 1) * DT, extras={"true_state": true[1:]})


def hold_spec(episodes: int = 7, need: int = 6):
    spec = load_spec(PLATE_1D)
    success = spec.stop.success.model_copy(update={"judged_by": "hold", "hold_successes": need})
    return spec.model_copy(update={"stop": spec.stop.model_copy(update={"evaluation_episodes": episodes,
                                                                        "success": success})})


@pytest.mark.fast
@pytest.mark.parametrize("at_rest", range(8))
def test_hold_counts_the_episodes_at_rest_one_by_one(at_rest):
    spec = hold_spec()
    T = spec.horizon
    # the misses: one stuck 6 cm off, one rolling through the centre at 8 cm/s, one 3 cm past it
    misses = [plate_rollout(0.06, 0.0, T), plate_rollout(0.0, 0.08, T), plate_rollout(-0.03, -0.06, T)]
    episodes = [plate_rollout(0.02 * (-1) ** i, 0.01, T) for i in range(at_rest)] + \
        [misses[i % 3] for i in range(7 - at_rest)]
    oracle = sum(is_success(r, spec) for r in episodes)        # the thesis' test on each episode
    assert oracle == at_rest
    summary = evaluation_summary(episodes, spec)
    assert summary["successes"] == at_rest and summary["hold"] == (at_rest >= 6)
    speeds = [0.01] * at_rest + [[0.0, 0.08, 0.06][i % 3] for i in range(7 - at_rest)]
    assert summary["final_speed_mean"] == pytest.approx(np.mean(speeds), abs=1e-12)
    assert summary["final_speed_std"] == pytest.approx(np.std(speeds), abs=1e-12)


@pytest.mark.fast
def test_hold_needs_enough_evaluation_episodes():
    data = spec_data(PLATE_1D).data
    data["stop"]["evaluation_episodes"] = 5
    data["stop"]["success"]["judged_by"] = "hold"
    with pytest.raises(SpecError, match="hold needs evaluation_episodes >= success.hold_successes"):
        parse_spec(data, "test")
    data["stop"]["success"]["hold_successes"] = 5
    assert parse_spec(data, "test").stop.success.hold_successes == 5


@pytest.mark.fast
def test_the_incumbent_is_replaced_only_by_a_policy_that_holds_as_often():
    rng = np.random.default_rng(0)
    for _ in range(200):
        counts = rng.integers(0, 8, size=rng.integers(1, 10)).tolist()
        best = incumbent(enumerate(counts))
        # brute force: the latest iteration among those with the most successes
        top = max(counts)
        assert best == (max(k for k, c in enumerate(counts) if c == top), top)
    assert incumbent([]) == (None, None)


def test_evaluation_workers_give_the_episodes_run_in_turn():
    """Two forked workers, each with its copy of the PyBullet world, against the sequential loop,
    on the sponge (a deformable world) from a spread start."""
    data = spec_data(PLATE_1D).data
    data["system"]["ball"] = "sponge"
    data["horizon"] = 30
    data["start"]["std"] = [0.02, 0.0, 0.0]
    data["stop"]["evaluation_episodes"] = 3
    data["stop"]["success"]["hold_successes"] = 3
    spec = parse_spec(data, "test")
    exp = build_experiment(spec)
    lim = exp.u_max

    def policy(x, t):       # a proportional-derivative tilt-rate law, enough to move the ball
        return np.clip(-0.02 * x[0] - 0.02 * x[1] - 0.2 * x[2], -lim, lim)

    try:
        in_turn = evaluate(exp, policy, 2)
        exp.spec = spec.model_copy(update={"stop": spec.stop.model_copy(update={"evaluation_workers": 2})})
        forked = evaluate(exp, policy, 2)
    finally:
        exp.plant.close()
    assert len(forked) == len(in_turn) == 3
    for a, b in zip(in_turn, forked):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)
        assert a.status == b.status == "ok"
        for key in a.extras:
            np.testing.assert_array_equal(np.asarray(a.extras[key]), np.asarray(b.extras[key]))
    # the episodes differ from each other (own random streams, a spread start)
    assert not np.array_equal(in_turn[0].x, in_turn[1].x)


@pytest.mark.fast
@pytest.mark.parametrize("key,value,algorithm,message", [
    ("cost.final_steps", 20, "pilco", "cost.final_steps weighs the states of belief-space iLQR"),
    ("cost.final_steps", 500, "pirem-ilqr-closed", "exceeds the horizon"),
    ("ilqr.model_feedback", "deviation", "pirem-ilqr-open", "model_feedback: deviation is closed-loop"),
    ("ilqr.model_feedback", "learned", "pilco-ilqr", "model_feedback: learned is closed-loop"),
])
def test_settings_that_an_algorithm_would_ignore_are_errors(key, value, algorithm, message):
    data = spec_data(ROOT / "experiments" / "ball_plate_1d" / "pirem-ilqr-closed.yaml").data
    section, name = key.split(".")
    data[section][name] = value
    data["algorithm"] = algorithm
    with pytest.raises(SpecError, match=message):
        parse_spec(data, "test")
