"""PIREM with ``policy.restarts``: the approximate-model policy and the residual policy search
keep the lowest cost of independent searches."""
import dataclasses

import numpy as np
import pytest

from pirem.algorithms.costs import saturating_cost
from pirem.algorithms.pilco import (fit_dynamics_gp, init_rbf_policy, optimise_policy, search_from_previous,
                                    start_distribution)
from pirem.algorithms.pirem_rbf import Pirem, optimise_approximate_policy, policy_on_plan, sigma_points
from pirem.algorithms.policy_search import deterministic_cost_and_grad, expected_cost, prepare_gp
from pirem.dataset import training_set
from pirem.spec import parse_spec, spec_data
from pirem.systems import contact_margin, control_limit, make_system, run_episode

from .test_pilco import ROOT


def small_spec(restarts: int, workers: int = 1):
    """The shipped PIREM pendulum spec, shortened: 1.5 s, 5 centres, few iterations."""
    data = spec_data(ROOT / "experiments" / "pendulum" / "pirem.yaml").data
    data.update(horizon=15)
    data["policy"].update(n_basis=5, max_iter=6, approx_max_iter=4, restarts=restarts, search_workers=workers)
    data["gp"].update(restarts=0, max_iter=30)
    return parse_spec(data)


def first_rollout(spec):
    """Iteration 0 (pi^a) and its rollout on the real pendulum, and the algorithm."""
    plant, model = make_system(spec)
    alg = Pirem(spec, model, control_limit(spec))
    plan = alg.plan(0, [], np.random.default_rng([spec.seed, 0]))
    rollout = run_episode(plant, plan.policy, spec.horizon, np.random.default_rng(1),
                          -alg.u_max, alg.u_max)
    plant.close()
    return alg, rollout


def test_residual_restarts_keep_the_lowest_expected_cost():
    """Oracle: the residual searches run one after another by hand from the same generator
    (GP fit, then 1 + R random residual policies, each searched on its own): the plan keeps
    the lowest expected cost, recomputed for its policy, which on this seed is not the first
    search's (so the restarts are really searched); two worker processes give the same plan."""
    R, seed = 2, 4
    spec = small_spec(R)
    alg, rollout = first_rollout(spec)
    plan = alg.plan(1, [rollout], np.random.default_rng(seed))

    nom = alg.nominal
    rng = np.random.default_rng(seed)
    X, Y, data = training_set([rollout], "residual", contact_margin(spec), x_a=nom.x_a, u_a=nom.u_a)
    gp = prepare_gp(fit_dynamics_gp(spec, X, Y, rng, None, data["columns"]))
    dxs = rollout.x - nom.x_a[: rollout.x.shape[0]]
    draws = [init_rbf_policy(spec.policy.n_basis, dxs, alg.u_max, rng) for _ in range(R + 1)]
    m0, s0 = start_distribution(spec)
    task = dataclasses.replace(nom, proximal_weight=0.0)

    def cost_of(pol):
        return expected_cost(pol, gp, m0 - nom.x_a[0], s0, spec.horizon, alg.cost, residual=task, gradient=False)

    def objective(pol):
        return expected_cost(pol, gp, m0 - nom.x_a[0], s0, spec.horizon, alg.cost, residual=task)

    search_from_previous(draws[0], None, objective, spec.policy.max_iter)
    for pol in draws[1:]:
        optimise_policy(pol, objective, spec.policy.max_iter)
    costs = [cost_of(pol) for pol in draws]
    best = int(np.argmin(costs))
    assert best != 0 and costs[0] > costs[best] + 1e-6     # a fresh search wins on this seed
    np.testing.assert_array_equal(plan.policy.inner.get_params(), draws[best].get_params())
    assert cost_of(plan.policy.inner) == pytest.approx(costs[best], rel=1e-12)
    assert plan.record.predicted_cost == pytest.approx(costs[best], rel=1e-9)
    assert plan.record.restarts == R

    alg2, rollout2 = first_rollout(small_spec(R, workers=2))
    np.testing.assert_array_equal(rollout2.x, rollout.x)
    plan2 = alg2.plan(1, [rollout2], np.random.default_rng(seed))
    np.testing.assert_array_equal(plan2.policy.inner.get_params(), plan.policy.inner.get_params())


def model_cost(policy, spec, model, cost):
    """Mean closed-loop cost of ``policy`` on the model from the start's sigma points."""
    X0 = sigma_points(spec.start.mean, spec.start.std_vector())
    return deterministic_cost_and_grad(policy, model, X0, spec.horizon, cost, gradient=False)["J"]


def test_approximate_policy_restarts_keep_the_lowest_refinement():
    """Oracle: each draw of centres refined on its own, one after another, from the same
    generator; the returned policy is the one of lowest closed-loop model cost (recomputed by
    rollouts), here not the first draw (so the restarts are really searched), and two worker
    processes give the same policy bit for bit."""
    R, seed = 3, 3
    spec = small_spec(R)
    plant, model = make_system(spec)
    plant.close()
    u_max, cost = control_limit(spec), saturating_cost(spec)
    policy, res, lq = optimise_approximate_policy(spec, model, u_max, np.random.default_rng(seed), cost)

    X0 = sigma_points(spec.start.mean, spec.start.std_vector())
    rng = np.random.default_rng(seed)
    draws = [policy_on_plan(lq, spec.policy.n_basis, u_max, None, rng) for _ in range(R + 1)]

    def objective(pol):
        out = deterministic_cost_and_grad(pol, model, X0, spec.horizon, cost)
        return out["J"], out["grad"]

    costs = []
    for pol in draws:
        optimise_policy(pol, objective, spec.policy.approx_max_iter)
        costs.append(model_cost(pol, spec, model, cost))
    best = int(np.argmin(costs))
    assert best != 0 and costs[0] > costs[best] + 1e-3       # a later draw wins on this seed
    assert model_cost(policy, spec, model, cost) == pytest.approx(costs[best], rel=1e-12)
    assert res.cost == pytest.approx(costs[best], rel=1e-12)
    np.testing.assert_array_equal(policy.get_params(), draws[best].get_params())

    parallel = small_spec(R, workers=2)
    p2, res2, _ = optimise_approximate_policy(parallel, model, u_max, np.random.default_rng(seed), cost)
    np.testing.assert_array_equal(p2.get_params(), policy.get_params())
    assert res2.cost == res.cost


def test_no_restarts_is_the_single_refinement():
    """``restarts: 0`` draws and refines once: the first draw of the generator, refined."""
    spec = small_spec(0)
    plant, model = make_system(spec)
    plant.close()
    u_max, cost = control_limit(spec), saturating_cost(spec)
    policy, res, lq = optimise_approximate_policy(spec, model, u_max, np.random.default_rng(2), cost)
    first = policy_on_plan(lq, spec.policy.n_basis, u_max, None, np.random.default_rng(2))
    X0 = sigma_points(spec.start.mean, spec.start.std_vector())

    def objective(pol):
        out = deterministic_cost_and_grad(pol, model, X0, spec.horizon, cost)
        return out["J"], out["grad"]

    optimise_policy(first, objective, spec.policy.approx_max_iter)
    np.testing.assert_array_equal(policy.get_params(), first.get_params())
