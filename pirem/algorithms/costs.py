"""The costs of a spec as objects the algorithms and solvers use.

:func:`saturating_cost` is the spec's saturating cost (eq. 2.48) on the trig features of
the state (an angle target counts from either side); :func:`deterministic_cost` the
running/final pair that iLQR on a model and the report's step cost evaluate.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..control.cost import QuadraticCost
from ..control.trig_cost import TrigSaturatingCost
from ..spec import CostSpec, ExperimentSpec, QuadraticCostSpec, SaturatingCostSpec
from ..systems import angle_dims

__all__ = ["DeterministicCost", "saturating_cost", "deterministic_cost"]


@dataclass
class DeterministicCost:
    """A batched running/final cost pair for iLQR (with optional analytic derivatives)."""

    running: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    final: Callable[[np.ndarray], np.ndarray]
    running_derivatives: Callable | None = None
    final_derivatives: Callable | None = None


def saturating_cost(spec: ExperimentSpec, cost: SaturatingCostSpec | None = None) -> TrigSaturatingCost:
    """The saturating cost ``cost`` (default: the spec's; ``width``, ``weights``) on the
    trig features of the system's angles."""
    c = spec.cost if cost is None else cost
    if not isinstance(c, SaturatingCostSpec):
        raise ValueError("this algorithm needs cost.kind: saturating (eq. 2.50)")
    return TrigSaturatingCost(spec.target, c.weights, c.width, angle_dims(spec), c.final_weight)


def deterministic_cost(spec: ExperimentSpec, cost: CostSpec | None = None) -> DeterministicCost:
    """``cost`` (default: the spec's) as a batched running/final pair on states and controls.

    Quadratic: ``½(x-z)^T Q (x-z) + ½u^T R u`` with analytic derivatives.  Saturating:
    eq. 2.48 on the trig features of the state plus ``½ control_weight |u|^2``.
    """
    c = spec.cost if cost is None else cost
    if isinstance(c, QuadraticCostSpec):
        q = QuadraticCost(np.diag(c.Q), np.diag(c.R), np.diag(c.Qf), np.asarray(spec.target, float))
        return DeterministicCost(lambda x, u, t: q.running(x, u, t), q.final,
                                 lambda x, u, t: q.running_derivatives(x, u),
                                 q.final_derivatives)
    sat = saturating_cost(spec, c)
    rw = c.control_weight

    def running(x, u, t):
        return sat(x) + 0.5 * rw * np.sum(np.asarray(u) ** 2, axis=-1)

    return DeterministicCost(running, lambda x: sat.final_weight * sat(x))
