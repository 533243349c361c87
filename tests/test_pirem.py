"""PIREM (Algorithm 2): residual set, residual prediction and gradients, policy, CLI run."""
import dataclasses

import numpy as np
import pytest

from pirem.spec import spec_data
from pirem.algorithms.dataset import residual_columns, residual_dataset
from pirem.algorithms.policy_search import (ResidualTask, deterministic_cost_and_grad, expected_cost,
                                            predict_trajectory)
from pirem.control.trig_cost import TrigSaturatingCost
from pirem.control.policies import RBFPolicy, ResidualPolicy, policy_from_dict
from pirem.control.squash import squash
from pirem.gp import ExactGP
from pirem.systems import Rollout
from pirem.systems.pendulum import Pendulum

from .cli_runner import train
from .reference import random_rbf_policy
from .test_pilco import ROOT, _write_spec


def test_residual_dataset_by_hand():
    x_a = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 1.5]])
    u_a = np.array([[1.0], [2.0]])
    r = Rollout(x=np.array([[0.1, 0.0], [0.8, 0.6], [1.5, 1.4]]), u=np.array([[1.5], [1.0]]), t=np.arange(3) * 0.1)
    X, Y = residual_dataset([r], x_a, u_a)
    # Dx = [[0.1, 0], [-0.2, 0.1], [-0.5, -0.1]], Du = [[0.5], [-1.0]]
    expected_X = np.array([
        [0.0, 0.0, 1.0, 0.1, 0.0, 0.5],
        [1.0, 0.5, 2.0, -0.2, 0.1, -1.0],
    ])
    expected_Y = np.array([[-0.3, 0.1], [-0.3, -0.2]])
    np.testing.assert_allclose(X, expected_X, atol=1e-15)
    np.testing.assert_allclose(Y, expected_Y, atol=1e-15)
    assert residual_columns(2, 1) == ["xa0", "xa1", "ua0", "dx0", "dx1", "du0"]
    # a rollout that ended after one step contributes one row
    short = Rollout(x=r.x[:2], u=r.u[:1], t=r.t[:2], status="nan")
    X2, Y2 = residual_dataset([short], x_a, u_a)
    np.testing.assert_allclose(X2, expected_X[:1])
    np.testing.assert_allclose(Y2, expected_Y[:1])


def test_residual_dataset_on_the_real_state_by_hand():
    """``gp.residual_inputs: state``: the inputs are the real ``[x, u]``, the targets those of
    the prior ``G_t``; on a plant that is a linear model plus a constant mismatch ``c`` the
    targets are ``c`` exactly (the model's response to the deviation is its linearisation)."""
    A, B, c = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.2]]), np.array([0.03, -0.05])
    x_a, u_a = np.zeros((4, 2)), np.array([[1.0], [-0.5], [0.2]])
    for t in range(3):
        x_a[t + 1] = A @ x_a[t] + B @ u_a[t]
    u = np.array([[0.7], [0.1], [-0.4]])
    x = np.zeros((4, 2))
    x[0] = [0.05, -0.02]
    for t in range(3):
        x[t + 1] = A @ x[t] + B @ u[t] + c
    G = np.tile(np.concatenate([A - np.eye(2), B], axis=1), (3, 1, 1))
    X, Y = residual_dataset([Rollout(x=x, u=u, t=np.arange(4) * 0.1)], x_a, u_a, G, inputs="state")
    np.testing.assert_allclose(X, np.concatenate([x[:3], u], axis=1), atol=1e-15)
    np.testing.assert_allclose(Y, np.tile(c, (3, 1)), atol=1e-14)
    assert residual_columns(2, 1, "state") == ["x0", "x1", "u0"]
    with pytest.raises(ValueError, match="expected 'nominal' or 'state'"):
        residual_dataset([Rollout(x=x, u=u, t=np.arange(4) * 0.1)], x_a, u_a, G, inputs="real")


def residual_problem(seed=0, N=20, nb=4, T=5):
    rng = np.random.default_rng(seed)
    x_a = np.column_stack([np.linspace(0, 2, T + 1), np.linspace(0, 3, T + 1)])
    p_a = rng.normal(0, 0.7, (T, 1))
    u_a = squash(p_a, 3.0)
    Xin = np.column_stack([rng.normal(1, 1, N), rng.normal(1.5, 1, N), rng.uniform(-3, 3, N),
                           rng.normal(0, 0.3, (N, 2)), rng.normal(0, 0.5, N)])
    Y = np.column_stack([-0.1 * Xin[:, 3] + 0.2 * Xin[:, 5], 0.1 * Xin[:, 3]]) + 0.01 * rng.standard_normal((N, 2))
    lh = np.tile(np.r_[np.log([2.0, 2.0, 3.0, 0.5, 0.5, 1.0]), np.log(0.3), np.log(0.02)], (2, 1))
    gp = ExactGP.from_log_hyp(Xin, Y, lh)
    pol = random_rbf_policy(nb, [0.0, 0.0], [0.3, 0.3], [3.0], rng)
    cost = TrigSaturatingCost([0.0, np.pi], [0.1, 1.0], 1.0, (1,))
    return gp, pol, cost, ResidualTask(x_a=x_a, u_a=u_a, p_a=p_a)


def state_input_problem(seed=0, N=25, nb=4, T=4):
    """A residual task whose GP reads the real ``[x, u]`` with a linear prior ``G_t``."""
    gp, pol, cost, task = residual_problem(seed=seed, N=N, nb=nb, T=T)
    rng = np.random.default_rng(seed + 100)
    Xin = np.column_stack([rng.normal(1, 1, N), rng.normal(1.5, 1, N), rng.uniform(-3, 3, N)])
    Y = np.column_stack([0.05 * np.sin(Xin[:, 1]), -0.1 * Xin[:, 0] + 0.05 * Xin[:, 2]])
    Y = Y + 0.01 * rng.standard_normal(Y.shape)
    lh = np.tile(np.r_[np.log([1.5, 1.5, 2.0]), np.log(0.2), np.log(0.02)], (2, 1))
    G = rng.normal(0, 0.1, (T, 2, 3))
    return (ExactGP.from_log_hyp(Xin, Y, lh), pol, cost,
            dataclasses.replace(task, prior=G, state_inputs=True))


def residual_variant(variant: str, seed: int):
    """The residual problem of thesis eq. 2.61 (``nominal``), with the linear prior ``G_t``
    (``prior``), and with the GP on the real state (``state``)."""
    if variant == "state":
        return state_input_problem(seed=seed)
    gp, pol, cost, task = residual_problem(seed=seed, N=25 if variant == "prior" else 20,
                                           T=4 if variant == "prior" else 5)
    if variant == "prior":
        task = dataclasses.replace(task, prior=np.random.default_rng(seed + 100).normal(0, 0.1, (4, 2, 3)))
    return gp, pol, cost, task


@pytest.mark.parametrize("variant, proximal_weight", [("nominal", 0.0), ("nominal", 3.0), ("prior", 0.0),
                                                      ("state", 0.0), ("state", 3.0)])
def test_residual_gradient_matches_central_differences(variant, proximal_weight):
    gp, pol, cost, task = residual_variant(variant, seed=2)
    task = dataclasses.replace(task, proximal_weight=proximal_weight)
    T = task.u_a.shape[0]
    m0, s0 = np.array([0.02, -0.01]), np.diag([0.01, 0.02])
    J, g = expected_cost(pol, gp, m0, s0, T, cost, residual=task)
    th = pol.get_params()
    h = 1e-5
    fd = np.empty_like(th)
    for i in range(th.size):
        e = np.zeros_like(th)
        e[i] = h
        pol.set_params(th + e)
        a = expected_cost(pol, gp, m0, s0, T, cost, residual=task, gradient=False)
        pol.set_params(th - e)
        b = expected_cost(pol, gp, m0, s0, T, cost, residual=task, gradient=False)
        fd[i] = (a - b) / (2 * h)
    pol.set_params(th)
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) <= 1e-5


@pytest.mark.parametrize("variant", ["nominal", "prior", "state"])
def test_residual_prediction_against_monte_carlo(variant):
    """Sample residual trajectories ``dx' = dx + G_t [dx; du] + f(input)`` with ``u = u_max
    sigma(p_a + pi~(dx))``, the GP read at ``[x_a, u_a, dx, du]`` or (``state``) at the real
    ``[x_a + dx, u]``, ``G = 0`` without a prior: the moment-matched cost of ``x_a + dx`` and the
    predicted mean and covariance agree within sampling error."""
    gp, pol, cost, task = residual_variant(variant, seed=4)
    m0, s0 = np.zeros(2), np.diag([0.005, 0.005])
    T, S = 3, 40000
    rng = np.random.default_rng(1)
    dx = rng.multivariate_normal(m0, s0, size=S)
    sn2 = np.exp(2 * np.asarray(gp.log_hyp)[:, -1])
    total = np.zeros(S)
    for t in range(T):
        u = squash(task.p_a[t] + pol._prelim_eval(dx), 3.0)
        du = u - task.u_a[t]
        inp = (np.column_stack([task.x_a[t] + dx, u]) if task.state_inputs else
               np.column_stack([np.tile(task.x_a[t], (S, 1)), np.tile(task.u_a[t], (S, 1)), dx, du]))
        mu, var = gp.predict(inp)
        lin = 0.0 if task.prior is None else np.concatenate([dx, du], axis=1) @ task.prior[t].T
        dx = dx + lin + mu + np.sqrt(var + sn2) * rng.standard_normal(mu.shape)
        total += cost(task.x_a[t + 1] + dx)
    J = expected_cost(pol, gp, m0, s0, T, cost, residual=task, gradient=False)
    assert abs(J - total.mean()) <= 4 * total.std() / np.sqrt(S) + 2e-3 * abs(J)
    mean, cov, _ = predict_trajectory(pol, gp, m0, s0, T, cost, residual=task)
    np.testing.assert_allclose(mean[-1], task.x_a[T] + dx.mean(0), atol=4 * dx.std(0).max() / np.sqrt(S) + 2e-3)
    scale = np.sqrt(np.outer(np.diag(cov[-1]), np.diag(cov[-1])))   # sqrt(s_ii s_jj)
    np.testing.assert_array_less(np.abs(cov[-1] - np.cov(dx.T)), 0.03 * scale)


def test_deterministic_gradient_matches_central_differences():
    rng = np.random.default_rng(0)
    model = Pendulum(friction=0.1)
    pol = random_rbf_policy(4, [0.0, 1.0], [2.0, 1.5], [5.0], rng)
    cost = TrigSaturatingCost([0.0, np.pi], [0.1, 1.0], 3.0, (1,))  # wide: a well-scaled gradient
    X0 = np.array([[0.0, 0.0], [0.1, -0.1]])
    out = deterministic_cost_and_grad(pol, model, X0, 6, cost)
    th = pol.get_params()
    h = 1e-5
    fd = np.empty_like(th)
    for i in range(th.size):
        e = np.zeros_like(th)
        e[i] = h
        pol.set_params(th + e)
        a = deterministic_cost_and_grad(pol, model, X0, 6, cost, gradient=False)["J"]
        pol.set_params(th - e)
        b = deterministic_cost_and_grad(pol, model, X0, 6, cost, gradient=False)["J"]
        fd[i] = (a - b) / (2 * h)
    pol.set_params(th)
    assert np.linalg.norm(out["grad"] - fd) / np.linalg.norm(fd) <= 1e-5


def _sin_squash(p, u_max):
    """Eq. 2.40 written out: u_max (9 sin p + sin 3p) / 8."""
    return u_max * (9.0 * np.sin(p) + np.sin(3.0 * p)) / 8.0


def _rbf_mean(centres, targets, ell, x, noise=0.01):
    """Eqs. 2.41-2.42 from scratch: the GP mean through the pseudo-targets at the centres."""
    def k(a, b):
        return np.exp(-0.5 * np.sum(((a[:, None, :] - b[None, :, :]) / ell) ** 2, axis=-1))

    alpha = np.linalg.solve(k(centres, centres) + noise * np.eye(len(centres)), targets)
    return k(np.atleast_2d(x), centres) @ alpha


def test_residual_policy_superposition_and_roundtrip():
    rng = np.random.default_rng(0)
    centres, targets, ell = rng.normal(0, 0.2, (3, 2)), rng.normal(0, 1, (3, 1)), np.array([0.3, 0.5])
    inner = RBFPolicy(centres, targets, np.log(ell)[None, :], [5.0])
    x_ref = rng.normal(size=(4, 2))
    p_ref = rng.normal(size=(3, 1))
    pol = ResidualPolicy(inner, x_ref, p_ref, [5.0])
    x = x_ref[1] + np.array([0.05, -0.02])
    expected = _sin_squash(p_ref[1] + _rbf_mean(centres, targets, ell, x - x_ref[1])[0], 5.0)
    np.testing.assert_allclose(pol(x, 1), expected, rtol=1e-12)
    zero = RBFPolicy(centres, np.zeros_like(targets), np.log(ell)[None, :], [5.0])
    np.testing.assert_allclose(ResidualPolicy(zero, x_ref, p_ref, [5.0])(x, 2), _sin_squash(p_ref[2], 5.0),
                               rtol=1e-12)
    again = policy_from_dict(pol.to_dict())
    np.testing.assert_allclose(again(x, 1), pol(x, 1))
    assert np.all(np.abs(pol(x_ref[0] + 10.0, 0)) <= 5.0)


def test_pirem_train_smoke(tmp_path):
    from .test_pilco import assert_policy_search_ran

    spec = _write_spec(tmp_path, "pirem", horizon=10,
                       policy={"n_basis": 4, "max_iter": 3, "approx_max_iter": 3},
                       gp={"restarts": 0, "max_iter": 20},
                       stop={"max_rollouts": 2, "success": {"last_steps": 5, "dims": [1], "tolerance": 1e-9}})
    proc = train(spec, tmp_path / "runs")
    assert proc.returncode == 0, proc.stderr[-2000:]
    (run,) = list((tmp_path / "runs").iterdir())
    plans = assert_policy_search_ran(run, 2)
    assert plans[0]["kind"] == "approximate-policy" and plans[1]["kind"] == "pirem"


@pytest.mark.slow
def test_pirem_pendulum_learns(tmp_path):
    from pirem.store import RunReader

    proc = train(ROOT / "experiments" / "pendulum" / "pirem.yaml", tmp_path / "runs")
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = next((tmp_path / "runs").iterdir())
    assert RunReader(run).summaries()[-1]["success"]


def test_approximate_policy_trains_on_the_sigma_points_of_approx_start_std():
    """With ``policy.approx_start_std`` the approximate-model policy is optimised on the
    2n+1 sigma points of that spread (the plate's start is deterministic): the optimiser's
    best cost is the mean closed-loop cost of the returned policy recomputed from those
    start states by hand, and a spread of zero is the single start."""
    from pirem.algorithms.costs import saturating_cost
    from pirem.algorithms.pirem_rbf import optimise_approximate_policy

    from pirem.spec import SpecError, parse_spec
    from pirem.systems import control_limit, make_system

    data = spec_data(ROOT / "experiments" / "ball_plate_1d_rigid" / "pirem.yaml").data
    data.update(horizon=40)
    data["policy"].update(n_basis=6, approx_max_iter=5, approx_start_std=[0.05, 0.05, 0.01])
    spec = parse_spec(data)
    plant, model = make_system(spec)
    plant.close()
    cost = saturating_cost(spec)
    u_max = control_limit(spec)
    pol, res, _ = optimise_approximate_policy(spec, model, u_max, np.random.default_rng(0), cost)
    m0 = np.array(spec.start.mean)
    d = np.sqrt(3) * np.diag([0.05, 0.05, 0.01])
    X0 = np.concatenate([m0[None], m0 + d, m0 - d])
    J = deterministic_cost_and_grad(pol, model, X0, spec.horizon, cost, gradient=False)["J"]
    assert J == pytest.approx(res.cost, rel=1e-12)
    J1 = deterministic_cost_and_grad(pol, model, m0[None], spec.horizon, cost, gradient=False)["J"]
    assert abs(J1 - res.cost) > 1e-6 * abs(res.cost)   # the spread is really used
    for bad, msg in (([0.05, 0.05], "3 entries"), (-1.0, "non-negative")):
        data["policy"]["approx_start_std"] = bad
        with pytest.raises(SpecError, match=msg):
            parse_spec(data)
    pil = spec_data(ROOT / "experiments" / "ball_plate_1d_rigid" / "pilco.yaml").data
    pil["policy"]["approx_start_std"] = 0.1
    with pytest.raises(SpecError, match="PIREM's"):
        parse_spec(pil)


def test_residual_trust_region_adds_the_squared_mean_control_change():
    """Oracle: the predicted residual beliefs, and the policy's control moments recomputed
    from them step by step: ``J(w) - J(0) = w/2 sum_t |E[u_t] - u_a,t|^2``."""
    gp, pol, cost, task = residual_problem(seed=3)
    m0, s0 = np.zeros(2), np.diag([0.01, 0.02])
    T, w = 5, 7.0
    J0 = expected_cost(pol, gp, m0, s0, T, cost, residual=task, gradient=False)
    Jw = expected_cost(pol, gp, m0, s0, T, cost, residual=dataclasses.replace(task, proximal_weight=w),
                       gradient=False)
    mean, cov, _ = predict_trajectory(pol, gp, m0, s0, T, cost, residual=task)
    pen = 0.0
    for t in range(T):
        Mu = pol.propagate(mean[t] - task.x_a[t], cov[t], offset=task.p_a[t])[0]
        pen += float(np.sum((Mu - task.u_a[t]) ** 2))
    assert pen > 1e-3
    assert Jw - J0 == pytest.approx(0.5 * w * pen, rel=1e-10)
