"""The delay-compensated state (Smith predictor) against its closed form: on a plant that is the
model behind a pure input delay, the predicted state is exactly the delay-free system's."""
import numpy as np
import pytest

from pirem.spec import load_spec
from pirem.systems import make_system
from pirem.systems.ball_plate import BallPlateModel
from pirem.systems.delay import DelayCompensatedPlant

pytestmark = pytest.mark.fast


class DelayedModelPlant:
    """The model itself, each control acting ``delay`` steps after it is sent (zeros before)."""

    def __init__(self, model, x0, delay):
        self.model, self.x0, self.delay = model, np.asarray(x0, float), delay
        self.state_dim, self.control_dim, self.dt = model.state_dim, model.control_dim, model.dt

    def reset(self, rng):
        self.x = self.x0.copy()
        self.sent = [np.zeros(self.control_dim)] * self.delay
        return self.x.copy()

    def step(self, u):
        self.sent.append(np.asarray(u, float))
        self.x = self.model.step(self.x[None], self.sent.pop(0)[None])[0]
        return self.x.copy(), {"status": "ok", "true_state": self.x.copy()}

    def close(self):
        pass


@pytest.mark.parametrize("dims,delay", [(1, 4), (2, 3), (1, 1)])
def test_predicted_state_is_the_delay_free_system(dims, delay):
    """``x~_{t+1} = f(x~_t, u_t)`` to rounding, and the measurement is kept beside it."""
    model = BallPlateModel(dims=dims, kind="rolling")
    x0 = np.zeros(3 * dims)
    x0[:dims] = 0.3
    plant = DelayCompensatedPlant(DelayedModelPlant(model, x0, delay), model, delay)
    rng = np.random.default_rng(delay)
    x = plant.reset(rng)
    np.testing.assert_allclose(x, x0, rtol=0, atol=0)        # nothing in flight: the measurement
    lim = model.u_max
    for _ in range(40):
        u = rng.uniform(-lim, lim)
        x_next, info = plant.step(u)
        np.testing.assert_allclose(x_next, model.step(x[None], u[None])[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(info["measured_state"], info["true_state"], rtol=0, atol=0)
        x = x_next
    # the measured state lags the predicted one by the delay: different while the ball moves
    assert np.max(np.abs(info["measured_state"] - x)) > 1e-3


def test_spec_key_wraps_the_plate_plant_only(tmp_path):
    """``system.delay_compensation_steps`` gives the compensated plant; 0 the plant itself."""
    base = tmp_path / "s.yaml"
    base.write_text("name: d\nalgorithm: pirem-ilqr-open\ndt: 0.025\nhorizon: 10\n"
                    "system: {kind: ball_plate, dims: 1, ball: rigid, delay_compensation_steps: 3}\n"
                    "start: {mean: [0.3, 0.0, 0.0]}\ntarget: [0.0, 0.0, 0.0]\ncost: {kind: saturating}\n")
    plant, model = make_system(load_spec(base))
    try:
        assert isinstance(plant, DelayCompensatedPlant) and plant.steps == 3
        assert plant.state_dim == model.state_dim == 3
    finally:
        plant.close()


def test_admission_times_the_prediction_with_the_policy():
    """A served plant's admission test sees the policy behind the prediction; a plant without
    one admits everything (0 s)."""
    model = BallPlateModel(dims=1, kind="rolling")
    seen = []

    class Served(DelayedModelPlant):
        def admit(self, policy, x, horizon):
            seen.append(policy(x, 0))
            return 0.01

    x0 = np.array([0.3, 0.0, 0.0])
    served = DelayCompensatedPlant(Served(model, x0, 2), model, 2)
    served.reset(np.random.default_rng(0))
    served.step(model.u_max)
    served.step(model.u_max)
    x = np.array([0.3, 0.1, 0.02])
    assert served.admit(lambda xp, t: xp, x, 10) == 0.01
    np.testing.assert_allclose(seen[0], model.rollout(x, np.repeat(model.u_max[None], 2, axis=0))[-1], atol=1e-15)
    bare = DelayCompensatedPlant(DelayedModelPlant(model, x0, 2), model, 2)
    assert bare.admit(lambda xp, t: xp, x, 10) == 0.0


def test_a_failed_step_is_handed_on_unpredicted():
    """A NaN measurement (a failed episode) is returned as it is, not run through the model."""
    model = BallPlateModel(dims=1, kind="rolling")

    class Failing(DelayedModelPlant):
        def step(self, u):
            return np.full(3, np.nan), {"status": "nan"}

    plant = DelayCompensatedPlant(Failing(model, np.array([0.3, 0.0, 0.0]), 1), model, 1)
    plant.reset(np.random.default_rng(0))
    x, info = plant.step(np.zeros(1))
    assert np.all(np.isnan(x)) and np.all(np.isnan(info["measured_state"])) and info["status"] == "nan"
