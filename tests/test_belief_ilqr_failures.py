"""Belief-space iLQR when a candidate's covariance is indefinite or a warm start diverges."""
import numpy as np
import pytest

from pirem.algorithms.belief_ilqr import BeliefCost, GPBeliefDynamics, belief_ilqr_restarts, rowwise
from pirem.control.ilqr import NonFiniteRolloutError
from pirem.control.trig_cost import TrigSaturatingCost
from pirem.gaussian import pack
from pirem.gp import ExactGP
from pirem.spec import IlqrSpec


def _gp(rng, N=30, D=3, E=2):
    X = rng.normal(size=(N, D))
    Y = 0.3 * np.column_stack([np.sin(X @ rng.normal(size=D)) for _ in range(E)])
    lh = np.tile(np.r_[np.zeros(D), np.log(0.6), np.log(0.05)], (E, 1))
    return ExactGP.from_log_hyp(X, Y, lh)


def test_rowwise_turns_only_the_failing_rows_into_nan():
    def fn(a):
        np.linalg.cholesky(a)  # raises for the whole batch if one matrix is indefinite
        return a[:, 0, :] * 2.0

    good = np.eye(2)
    bad = np.array([[1.0, 0.0], [0.0, -1.0]])
    failures: list[str] = []
    out = rowwise(fn, np.stack([good, bad, 3 * good]), failures=failures)
    np.testing.assert_array_equal(out[0], [2.0, 0.0])
    assert np.all(np.isnan(out[1]))
    np.testing.assert_array_equal(out[2], [6.0, 0.0])
    assert len(failures) == 1
    with pytest.raises(np.linalg.LinAlgError):
        rowwise(fn, np.stack([bad, bad]))


def test_gp_belief_dynamics_rejects_an_indefinite_candidate_and_keeps_the_others():
    rng = np.random.default_rng(0)
    gp = _gp(rng)
    dyn = GPBeliefDynamics(gp, 2)
    m = np.array([0.1, -0.2])
    b_ok = pack(m, 0.05 * np.eye(2))
    b_bad = pack(m, -50.0 * np.eye(2))  # s + Lambda is indefinite: its Cholesky fails
    u = np.array([[0.3], [0.3]])
    out = dyn(np.stack([b_ok, b_bad]), u)
    np.testing.assert_allclose(out[0], dyn(b_ok[None], u[:1])[0], rtol=1e-13)
    assert np.all(np.isnan(out[1]))
    assert len(dyn.failures) == 1


def test_warm_start_with_a_non_finite_rollout_falls_back_to_the_fresh_start():
    rng = np.random.default_rng(1)
    gp = _gp(rng)
    dyn = GPBeliefDynamics(gp, 2)
    cost = BeliefCost(TrigSaturatingCost([0.0, 0.0], None, 1.0), 2)

    class Diverging:
        """The GP dynamics, but a control above 0.9 makes the belief non-finite."""

        failures = dyn.failures

        def __call__(self, b, u, t=None):
            out = dyn(b, u, t)
            out[np.asarray(u)[:, 0] > 0.9] = np.nan
            return out

        def derivatives(self, b, u, t=None):
            return dyn.derivatives(b, u, t)

    spec = IlqrSpec(max_iter=3)
    b0 = pack(np.array([0.5, 0.5]), 0.01 * np.eye(2))
    T = 5
    warm, fresh = np.full((T, 1), 0.95), np.zeros((T, 1))
    with pytest.raises(NonFiniteRolloutError):
        belief_ilqr_restarts(Diverging(), cost, b0, warm, np.array([1.0]), spec, rng, False)
    plan = belief_ilqr_restarts(Diverging(), cost, b0, warm, np.array([1.0]), spec, rng, False, fresh_u=fresh)
    assert plan.warm_start_failed
    assert np.all(np.isfinite(plan.result.x))


@pytest.mark.parametrize("centre", ["warm", "zero"])
def test_restarts_of_a_stalled_plan_perturb_their_centre(centre):
    """A stalled plan (one iteration) after a failed rollout is restarted twice from
    ``clip(c + N(0, (u_max/2)^2))``, c the warm start or zero; the lowest predicted cost wins
    (the same runs made by hand from the same draws)."""
    from pirem.algorithms.belief_ilqr import belief_ilqr

    rng = np.random.default_rng(2)
    gp = _gp(rng)
    dyn = GPBeliefDynamics(gp, 2)
    cost = BeliefCost(TrigSaturatingCost([0.0, 0.0], None, 1.0), 2)
    spec = IlqrSpec(max_iter=1, belief_restarts=2, belief_restart_centre=centre)
    b0 = pack(np.array([0.5, 0.5]), 0.01 * np.eye(2))
    u_max = np.array([1.0])
    warm = np.full((6, 1), 0.6)
    plan = belief_ilqr_restarts(dyn, cost, b0, warm, u_max, spec, np.random.default_rng(7), True)
    draws = np.random.default_rng(7)
    c = warm if centre == "warm" else np.zeros_like(warm)
    runs = [belief_ilqr(dyn, cost, b0, warm, u_max, spec)]
    runs += [belief_ilqr(dyn, cost, b0, np.clip(c + 0.5 * draws.standard_normal(warm.shape), -1.0, 1.0), u_max, spec)
             for _ in range(2)]
    best = min(runs, key=lambda r: r.result.cost)
    assert plan.restarts == 2
    assert plan.result.cost == best.result.cost
    np.testing.assert_array_equal(plan.result.u, best.result.u)
