"""Build an :class:`~pirem.algorithms.loop.Experiment` from a spec, and run one: build, train, close."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..spec import BallPlateSystem, ExperimentSpec
from ..store.foxglove import BallPlateScene
from ..systems import control_limit, make_system
from .costs import deterministic_cost
from .ilqr_plan import ModelIlqr
from .learning import make_algorithm
from .loop import Experiment, IterationSummary, Progress, train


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

    algorithm = make_algorithm(spec, model, u_max)
    return Experiment(spec=spec, plant=plant, model=model, algorithm=algorithm, step_cost=step_cost)


def run_experiment(spec: ExperimentSpec, writer: Any, progress: Progress | None = None,
                   built: Callable[[Experiment], None] | None = None) -> list[IterationSummary]:
    """Build ``spec``'s experiment, run (or continue) its learning loop into ``writer`` (a
    :class:`pirem.store.RunWriter` of the spec's seed) with the ball-and-plate scene, and close the
    plant; ``built`` sees the experiment before the first iteration.  Returns every iteration summary."""
    exp = build_experiment(spec)
    try:
        if built is not None:
            built(exp)
        return train(exp, writer, progress, scene_function(spec))
    finally:
        exp.plant.close()


def model_ilqr(spec: ExperimentSpec, model, u_max: np.ndarray) -> ModelIlqr:
    """Algorithm ``ilqr``: one iLQR plan on the approximate model under the spec's deterministic cost."""
    return ModelIlqr(spec, model, deterministic_cost(spec), u_max)


def scene_function(spec: ExperimentSpec):
    """For ball-and-plate runs, a function turning a rollout into a Foxglove scene.

    Uses the per-step ``ball_position`` (world, m) and ``tilt`` extras the PyBullet
    plant reports; the start of the rollout repeats the first reported step.  On the KUKA
    mount the arm is drawn at the measured ``joint_angles`` (``systems.bullet.iiwa``).
    Returns ``None`` for systems without a 3D scene.
    """
    system = spec.system
    if not isinstance(system, BallPlateSystem):
        return None
    from ..systems.bullet.iiwa import arm_poses          # PyBullet is imported only where it is used
    from ..systems.bullet.plant import FENCE_THICKNESS, PLATE_THICKNESS

    def scene_of(rollout):
        pos, tilt = rollout.extras.get("ball_position"), rollout.extras.get("tilt")
        if pos is None or tilt is None or len(pos) == 0:
            return None
        pos = np.concatenate([pos[:1], pos]).astype(float)
        tilt = np.concatenate([tilt[:1], tilt]).astype(float)
        q, origin = rollout.extras.get("joint_angles"), rollout.extras.get("plate_position")
        if system.mount != "kuka" or q is None or origin is None:
            return BallPlateScene(ball_radius=system.ball_radius,
                                  plate_half_extents=(system.plate_half_extent, system.plate_half_extent),
                                  fence_height=system.fence_height, ball_position=pos, plate_tilt=tilt)
        arm = arm_poses(np.concatenate([q[:1], q]), np.concatenate([origin[:1], origin]), PLATE_THICKNESS)
        return BallPlateScene(ball_radius=system.ball_radius,
                              plate_half_extents=(system.plate_half_extent, system.plate_half_extent),
                              fence_height=system.fence_height, ball_position=pos, plate_tilt=tilt,
                              plate_thickness=PLATE_THICKNESS, fence_thickness=FENCE_THICKNESS, arm=arm)

    return scene_of
