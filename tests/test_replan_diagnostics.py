"""benchmarks/replan_diagnostics.py's mean residual step is the residual belief dynamics' mean from
a point (zero covariance: the GP's posterior mean, eq. 2.19, plus the prior mean), and its
Jacobians are the step's derivatives (central finite differences)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from replan_diagnostics import MeanResidual  # noqa: E402

from pirem.algorithms.belief_ilqr import ResidualBeliefDynamics  # noqa: E402
from pirem.control.ilqr import finite_difference_derivatives  # noqa: E402
from pirem.gaussian import pack, unpack  # noqa: E402
from pirem.gp import ExactGP  # noqa: E402

T, N, M = 6, 3, 1


def _problem(seed: int = 0):
    rng = np.random.default_rng(seed)
    D = 2 * N + 2 * M
    X = rng.normal(size=(40, D))
    Y = np.sin(X[:, :N]) * 0.1 + 0.05 * X[:, D - 1:] + 0.01 * rng.normal(size=(40, N))
    log_hyp = np.tile(np.r_[np.log(np.full(D, 1.5)), np.log(0.3), np.log(0.05)], (N, 1))
    gp = ExactGP.from_log_hyp(X, Y, log_hyp)
    x_a, u_a = rng.normal(size=(T + 1, N)), rng.normal(size=(T, M))
    G = 0.1 * rng.normal(size=(T, N, N + M))
    dx, u, t = 0.3 * rng.normal(size=(T, N)), rng.normal(size=(T, M)), np.arange(T)
    return gp, x_a, u_a, G, dx, u, t


@pytest.mark.fast
@pytest.mark.parametrize("with_prior", [True, False])
def test_mean_step_is_the_residual_belief_mean_at_zero_covariance(with_prior):
    gp, x_a, u_a, G, dx, u, t = _problem()
    G = G if with_prior else None
    belief = ResidualBeliefDynamics(gp, x_a, u_a, prior=G, process_noise=False)
    m_next, s_next = unpack(belief(pack(dx, np.zeros((T, N, N))), u, t))
    got = MeanResidual(gp, x_a, u_a, G).step(dx, u, t)
    assert np.allclose(got, m_next, rtol=0, atol=1e-12)
    # a point in: the belief's covariance is the GP's own predictive variance there (eq. 2.19)
    xi = np.concatenate([x_a[t], u_a[t], dx, u - u_a[t]], axis=1)
    _, var = gp.predict(xi)
    assert np.allclose(np.diagonal(s_next, axis1=1, axis2=2), var, rtol=1e-9, atol=1e-12)


@pytest.mark.fast
def test_mean_step_jacobians_match_finite_differences():
    gp, x_a, u_a, G, dx, u, t = _problem(1)
    dyn = MeanResidual(gp, x_a, u_a, G)
    fx, fu = dyn.jacobians(dx, u, t)
    fx_fd, fu_fd = finite_difference_derivatives(dyn.step, dx, u, 1e-6, time_varying=True)
    assert np.allclose(fx, fx_fd, rtol=0, atol=1e-8)
    assert np.allclose(fu, fu_fd, rtol=0, atol=1e-8)
