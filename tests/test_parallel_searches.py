"""Policy searches in forked workers (``policy.search_workers``) against the same searches
run one after another in this process: the oracle is the sequential loop, and the results
must agree bit for bit (each search is a deterministic function of its inputs)."""
import numpy as np
import pytest

from .test_pilco import ANG, small_problem

from pirem.algorithms.parallel_searches import parallel_available, run_searches
from pirem.algorithms.pilco import optimise_policy
from pirem.algorithms.policy_search import PolicySearchError, expected_cost

pytestmark = pytest.mark.skipif(not parallel_available(), reason="needs fork")


def _searches(n, seed=0):
    gp, pol, cost = small_problem(seed=seed)
    m0, s0 = np.array([0.0, 0.1]), np.diag([0.05, 0.05])
    rng = np.random.default_rng(seed)
    starts = [pol.get_params() + 0.3 * rng.standard_normal(pol.get_params().size) for _ in range(n)]

    def search(theta):
        pol.set_params(theta)
        res = optimise_policy(pol, lambda p: expected_cost(p, gp, m0, s0, 6, cost, ANG), 8)
        return res.theta, res.cost, res.evaluations

    return [lambda th=th: search(th) for th in starts], pol


def test_workers_give_the_sequential_results():
    tasks, pol = _searches(3)
    before = pol.get_params().copy()
    parallel = run_searches(tasks, workers=2)
    np.testing.assert_array_equal(pol.get_params(), before)     # the searches ran in the workers
    sequential = run_searches(tasks, workers=1)
    assert len(parallel) == 3
    for (th_p, J_p, n_p), (th_s, J_s, n_s) in zip(parallel, sequential):
        np.testing.assert_array_equal(th_p, th_s)
        assert J_p == J_s and n_p == n_s
    assert len({J for _, J, _ in sequential}) == 3                 # three different searches


def test_a_failing_search_raises_in_the_caller():
    def fails():
        raise PolicySearchError("policy search: the first evaluation of the expected cost failed (test)")

    tasks, _ = _searches(1)
    with pytest.raises(PolicySearchError, match="first evaluation"):
        run_searches([tasks[0], fails], workers=2)


def test_a_worker_that_dies_raises_instead_of_hanging():
    import os
    from concurrent.futures.process import BrokenProcessPool

    tasks, _ = _searches(1)
    with pytest.raises(BrokenProcessPool):
        run_searches([tasks[0], lambda: os._exit(1)], workers=2)


def test_pilco_plan_is_the_same_with_two_workers():
    """A whole PILCO iteration (GP fit, warm-started search and one restart) plans the same
    policy whether its two searches run in turn or at once."""
    from pirem.algorithms.build import build_experiment
    from pirem.spec import load_spec
    from pirem.systems import control_limit
    from pirem.systems.base import run_episode
    from .test_pilco import ROOT

    base = load_spec(ROOT / "experiments" / "pendulum" / "pilco.yaml")
    plans = []
    for workers in (1, 2):
        spec = base.model_copy(update={
            "horizon": 12,
            "gp": base.gp.model_copy(update={"restarts": 0, "max_iter": 20}),
            "policy": base.policy.model_copy(update={"n_basis": 5, "max_iter": 6, "restarts": 1,
                                                     "search_workers": workers})})
        exp = build_experiment(spec)
        u_max = control_limit(spec)
        rng = np.random.default_rng(0)
        random = exp.algorithm.plan(0, [], rng).policy
        history = [run_episode(exp.plant, random, spec.horizon, rng, -u_max, u_max)]
        plans.append(exp.algorithm.plan(1, history, rng))
    one, two = plans
    np.testing.assert_array_equal(one.policy.get_params(), two.policy.get_params())
    assert one.record.predicted_cost == two.record.predicted_cost
    assert one.record.restarts == two.record.restarts == 1
