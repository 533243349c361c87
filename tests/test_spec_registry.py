"""The algorithm registry: an algorithm registered there alone validates, trains and is reported."""
from dataclasses import dataclass

import numpy as np
import pytest

from pirem import registry
from pirem.algorithms.loop import Plan
from pirem.control.policies import TimeVaryingAffinePolicy
from pirem.spec import SpecError, parse_spec

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier

SPEC = {
    "name": "toy-pendulum", "algorithm": "toy",
    "system": {"kind": "pendulum"}, "dt": 0.1, "horizon": 10, "start": {"mean": [0.0, 0.0], "std": 0.0},
    "target": [0.0, 3.14], "u_max": [5.0], "cost": {"kind": "quadratic", "Q": [0.01, 0.1], "R": [0.01],
                                                   "Qf": [100.0, 1000.0]},
    "stop": {"max_rollouts": 1, "initial_random_rollouts": 0, "success": {"dims": [1]}},
}


@dataclass
class ToyAlgorithm:
    """Holds a constant torque of ``level * u_max``: the test's own algorithm, known to nothing but the registry."""

    spec: object
    model: object
    u_max: np.ndarray
    level: float
    name: str = "toy"
    learns: bool = True

    def plan(self, iteration, history, rng) -> Plan:
        T, n, m = self.spec.horizon, len(self.spec.target), self.u_max.size
        u = np.full((T, m), self.level) * self.u_max
        return Plan(policy=TimeVaryingAffinePolicy(np.zeros((T + 1, n)), u, np.zeros((T, m, n)), -self.u_max,
                                                   self.u_max))


@pytest.fixture
def toy(monkeypatch):
    entry = registry.AlgorithmEntry("toy", f"{__name__}:ToyAlgorithm", "model", options={"level": 0.5},
                                    label="toy (constant torque)")
    monkeypatch.setattr(registry, "ALGORITHMS", {**registry.ALGORITHMS, "toy": entry})
    return entry


def test_an_unregistered_name_is_a_spec_error():
    with pytest.raises(SpecError) as e:
        parse_spec(SPEC)
    assert e.value.lines == [f"algorithm: unknown algorithm; one of {', '.join(registry.ALGORITHMS)} (got 'toy')"]


def test_a_registered_algorithm_validates_trains_and_is_reported(toy, tmp_path):
    from pirem.report.tables import collect, group_rows, render
    from pirem.store import RunReader

    from .stored_runs import trained

    spec = parse_spec(SPEC)
    assert spec.algorithm == "toy"
    run = trained(tmp_path, spec, "toy-s0")
    (rollout,) = RunReader(run).rollouts(iteration=0)
    np.testing.assert_array_equal(np.asarray(rollout["u"], float), np.full((10, 1), 2.5))   # 0.5 * u_max held
    records = collect(tmp_path)
    (row,) = group_rows(records)
    assert (row["system"], row["algorithm"], row["runs"]) == ("pendulum", "toy", 1)
    assert row["thesis_real_rollouts"] == ""                              # the thesis never ran it
    table = render(records, "md")
    assert "| toy (constant torque) | 1 |" in table                       # the registry's label names the row


def test_report_order_is_the_registry_order(toy):
    assert [registry.report_rank(a) for a in ("ilqr", "pilco", "pirem", "pilco-ilqr", "pirem-ilqr-open",
                                              "pirem-ilqr-closed", "toy", "unknown")] == list(range(7)) + [7]


def test_every_registered_builder_builds_its_algorithm():
    """Each shipped entry names a callable whose algorithm carries the entry's name and ``learns``."""
    from pathlib import Path

    from pirem.algorithms.learning import builder_of
    from pirem.spec import load_spec
    from pirem.systems import control_limit, make_system

    spec = load_spec(Path(__file__).resolve().parents[1] / "experiments" / "pendulum" / "pilco.yaml")
    for name, entry in registry.ALGORITHMS.items():
        assert entry.builder.startswith("pirem.algorithms."), entry     # built in the algorithms' layer
        run_spec = spec.model_copy(update={"algorithm": name})
        _, model = make_system(run_spec)
        algorithm = builder_of(entry)(run_spec, model, control_limit(run_spec), **entry.options)
        assert (algorithm.name, algorithm.learns) == (name, entry.learns)
