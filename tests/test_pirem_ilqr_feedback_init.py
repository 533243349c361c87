"""PIREM-iLQR's first residual search with the model plan's gains (``ilqr.belief_feedback_init``)."""
from pathlib import Path

import numpy as np
import pytest

from pirem.algorithms.build import build_experiment
from pirem.algorithms.loop import execute
from pirem.spec import load_spec

SPEC = Path(__file__).resolve().parents[1] / "experiments" / "pendulum" / "pirem-ilqr-open.yaml"


def first_residual_prediction(init: str):
    base = load_spec(SPEC)
    spec = base.model_copy(update={"ilqr": base.ilqr.model_copy(update={"belief_feedback_init": init,
                                                                         "belief_max_iter": 2})})
    exp = build_experiment(spec)
    rng = np.random.default_rng([0, 0])
    rollout = execute(exp, exp.algorithm.plan(0, [], rng).policy, rng)
    return exp.algorithm.plan(1, [rollout], np.random.default_rng([0, 1])).prediction


@pytest.mark.parametrize("init", ["none", "model"])
def test_first_residual_search_covariance(init):
    """Under deterministic controls the predicted angle std of the first residual plan grows
    without bound past the upright (open-loop unstable); propagated with the model plan's
    gains K^a it stays below a radian over the whole 4 s."""
    mean, cov = first_residual_prediction(init)
    std_end = np.sqrt(cov[-1, 1, 1])
    assert np.all(np.isfinite(mean))
    if init == "none":
        assert std_end > 100.0
    else:
        assert np.max(np.sqrt(cov[:, 1, 1])) < 1.0
