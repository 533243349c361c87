"""The pendulum against closed forms and an independent integrator."""
import numpy as np
from scipy.integrate import solve_ivp

from pirem.systems.pendulum import Pendulum, PendulumPlant

from .oracles import oscillation_period


def rhs(b, u):
    def f(t, y):
        dtheta, theta = y
        return [(u - b * dtheta - 9.82 * np.sin(theta) / 2) / (1 / 3), dtheta]
    return f


def test_matches_independent_integrator_over_a_swing():
    p = Pendulum(friction=0.7, dt=0.1)
    x = np.array([[0.0, 0.3], [1.0, -2.0], [-3.0, 3.0]])
    u = np.array([[2.0], [-5.0], [0.0]])
    got = x.copy()
    for _ in range(20):
        got = p.step(got, u)
    for i in range(3):
        ref = solve_ivp(rhs(0.7, u[i, 0]), (0, 2.0), x[i], rtol=1e-11, atol=1e-12).y[:, -1]
        np.testing.assert_allclose(got[i], ref, atol=1e-7)


def test_small_oscillation_period():
    # theta'' = -(3 g / 2l) theta  ->  period 2 pi sqrt(2 l / (3 g))
    period = 2 * np.pi * np.sqrt(2 / (3 * 9.82))
    p = Pendulum(friction=0.0, dt=0.001, substeps=1)
    assert abs(oscillation_period(p.step, [[0.0, 1e-3]], 0.001, 2 * period) - period) < 2e-3


def test_energy_conserved_without_friction():
    p = Pendulum(friction=0.0)
    x = np.array([[2.0, 1.0]])
    energy = lambda x: 0.5 * x[:, 0] ** 2 / 3 + 9.82 * (1 - np.cos(x[:, 1])) / 2
    e0 = energy(x)
    for _ in range(40):
        x = p.step(x, np.zeros((1, 1)))
    np.testing.assert_allclose(energy(x), e0, rtol=1e-6)


def test_plant_is_seeded_and_noisy():
    plant = PendulumPlant(Pendulum(), np.zeros(2), np.full(2, 0.1), noise_std=0.01)
    a = plant.reset(np.random.default_rng(3))
    xa, _ = plant.step(np.array([1.0]))
    b = plant.reset(np.random.default_rng(3))
    xb, _ = plant.step(np.array([1.0]))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(xa, xb)
    c = plant.reset(np.random.default_rng(4))
    assert not np.allclose(a, c)
