"""Build an :class:`~pirem.algorithms.loop.Experiment` from a spec."""
from __future__ import annotations

import numpy as np

from ..control.cost import QuadraticCost
from ..spec import CostSpec, ExperimentSpec, QuadraticCostSpec
from ..systems import angle_dims, control_limit, make_system
from .ilqr_plan import DeterministicCost, ModelIlqr
from .loop import Experiment
from .trig_cost import TrigSaturatingCost


def deterministic_cost(spec: ExperimentSpec, cost: CostSpec | None = None) -> DeterministicCost:
    """``cost`` (default: the spec's) as a batched running/final pair on states and controls.

    Quadratic: ``½(x-z)^T Q (x-z) + ½u^T R u`` with analytic derivatives.  Saturating:
    eq. 2.48 on the trig features of the state plus ``½ control_weight |u|^2``.
    """
    c = spec.cost if cost is None else cost
    target = np.asarray(spec.target, float)
    if isinstance(c, QuadraticCostSpec):
        q = QuadraticCost(np.diag(c.Q), np.diag(c.R), np.diag(c.Qf), target)
        return DeterministicCost(lambda x, u, t: q.running(x, u, t), q.final,
                                 lambda x, u, t: q.running_derivatives(x, u),
                                 q.final_derivatives)
    sat = TrigSaturatingCost(target, c.weights, c.width, angle_dims(spec))  # either side of an angle counts
    rw = c.control_weight

    def running(x, u, t):
        return sat(x) + 0.5 * rw * np.sum(np.asarray(u) ** 2, axis=-1)

    return DeterministicCost(running, sat)


def build_experiment(spec: ExperimentSpec) -> Experiment:
    """Plant, approximate model, cost and algorithm of ``spec``."""
    plant, model = make_system(spec)
    u_max = control_limit(spec)
    cost = deterministic_cost(spec)

    def step_cost(x, u, t):
        x = np.atleast_2d(x)
        if u is None:
            return cost.final(x)
        return cost.running(x, np.atleast_2d(u), np.asarray(t))

    if spec.algorithm == "ilqr":
        algorithm = ModelIlqr(spec, model, cost, u_max)
    else:
        from . import learning

        algorithm = learning.make_algorithm(spec, plant, model, u_max)
    return Experiment(spec=spec, plant=plant, model=model, algorithm=algorithm, step_cost=step_cost)


def scene_function(spec: ExperimentSpec):
    """For ball-and-plate runs, a function turning a rollout into a Foxglove scene.

    Uses the per-step ``ball_position`` (world, m) and ``tilt`` extras the PyBullet
    plant reports; the start of the rollout repeats the first reported step.
    Returns ``None`` for systems without a 3D scene.
    """
    from ..spec import BallPlateSystem

    system = spec.system
    if not isinstance(system, BallPlateSystem):
        return None
    from ..store.foxglove import BallPlateScene

    def scene_of(rollout):
        pos, tilt = rollout.extras.get("ball_position"), rollout.extras.get("tilt")
        if pos is None or tilt is None or len(pos) == 0:
            return None
        pos = np.concatenate([pos[:1], pos]).astype(float)
        tilt = np.concatenate([tilt[:1], tilt]).astype(float)
        return BallPlateScene(ball_radius=system.ball_radius,
                              plate_half_extents=(system.plate_half_extent, system.plate_half_extent),
                              fence_height=system.fence_height, ball_position=pos, plate_tilt=tilt)

    return scene_of
