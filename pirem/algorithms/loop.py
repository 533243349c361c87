"""The learning loop shared by every algorithm (docs/architecture.md, section 2).

Each iteration: the algorithm improves its policy from the rollouts seen so far
(``Algorithm.plan``), the policy is executed once on the real plant, everything is
written to that iteration's MCAP file, and the success test decides whether to stop.
Iteration ``k`` draws its randomness from ``default_rng([seed, k])``, so a resumed
run continues exactly as an uninterrupted one would.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from ..spec import ExperimentSpec
from ..systems import Model, Plant, Rollout, angle_dims, control_limit, run_episode

#: Progress callback: receives small dicts such as ``{"stage": "plan", "iteration": 2}``.
Progress = Callable[[dict[str, Any]], None]


@dataclass
class Plan:
    """What one policy improvement produced.

    ``policy`` is callable ``(x, t) -> u`` with ``to_dict()``; ``policy_search_s`` is
    the wall time of model learning plus policy improvement (thesis table 3.1).  The
    optional artefacts are stored beside the rollout: the iLQR trace and trajectory,
    the L-BFGS trace (``optimizer_trace``), the predicted state distribution
    ``(mean (T+1,n), cov (T+1,n,n))`` in real-state coordinates, the GP snapshot.
    """

    policy: Any
    policy_search_s: float = 0.0
    ilqr_trace: list[dict] | None = None
    optimizer_trace: list[dict] | None = None
    trajectory: dict[str, np.ndarray] | None = None
    prediction: tuple[np.ndarray, np.ndarray] | None = None
    gp_snapshot: dict | None = None
    record: "PlanRecord" = field(default_factory=lambda: PlanRecord("random"))


@dataclass
class PlanRecord:
    """How a plan came about; one key set for every algorithm (stored as the summary's
    ``plan``).  ``kind``: ``random``, ``model-ilqr``, ``approximate-policy``, ``pilco``,
    ``pirem`` or ``belief-ilqr``.  Times in seconds (wall); ``iterations`` of L-BFGS or
    iLQR; ``failed_evaluations``: numerical failures the policy search tolerated;
    ``converged``: whether iLQR met its tolerance (``None`` where nothing iterates to one)."""

    kind: str
    gp_fit_s: float | None = None
    improve_s: float | None = None
    n_data: int | None = None
    initial_cost: float | None = None
    predicted_cost: float | None = None
    iterations: int | None = None
    evaluations: int | None = None
    failed_evaluations: int | None = None
    converged: bool | None = None
    restarts: int | None = None
    message: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class Algorithm(Protocol):
    """An algorithm knows how to turn the rollouts seen so far into a policy.

    An algorithm that warm-starts from its previous iteration may also define
    ``restore(policy, gp_snapshot)``: on ``--resume`` the loop hands it the stored
    policy and GP snapshot of the last finished iteration, so the resumed run
    continues exactly as an uninterrupted one.
    """

    name: str
    learns: bool

    def plan(self, iteration: int, history: list[Rollout], rng: np.random.Generator) -> Plan: ...


@dataclass
class IterationSummary:
    iteration: int
    success: bool
    real_rollouts: int
    policy_search_s: float
    final_state: list[float]
    final_cost: float
    total_cost: float
    status: str
    message: str = ""
    plan_converged: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def state_error(x: np.ndarray, target: np.ndarray, angles: tuple[int, ...]) -> np.ndarray:
    """``x - target`` with angle dimensions wrapped to ``(-pi, pi]``."""
    err = np.asarray(x, float) - target
    for d in angles:
        err[..., d] = np.angle(np.exp(1j * err[..., d]))
    return err


def is_success(rollout: Rollout, spec: ExperimentSpec) -> bool:
    """The last ``last_steps`` states within ``tolerance`` of the target on ``dims``."""
    crit = spec.stop.success
    if not rollout.ok or rollout.steps < spec.horizon:
        return False
    dims = crit.dims or list(range(rollout.x.shape[1]))
    tol = np.broadcast_to(np.asarray(crit.tolerance, float), (len(dims),))
    err = state_error(rollout.x[-crit.last_steps:], np.asarray(spec.target, float), angle_dims(spec))
    return bool(np.all(np.abs(err[:, dims]) <= tol))


@dataclass
class Experiment:
    """The built pieces of one experiment."""

    spec: ExperimentSpec
    plant: Plant
    model: Model
    algorithm: Algorithm
    step_cost: Callable[[np.ndarray, np.ndarray | None, int], np.ndarray]

    @property
    def u_max(self) -> np.ndarray:
        return control_limit(self.spec)


def rollout_cost(exp: Experiment, rollout: Rollout) -> np.ndarray:
    """Per-step cost ``(T+1,)`` of a real rollout (the final step has no control)."""
    T = rollout.steps
    costs = np.empty(T + 1)
    if T:
        costs[:T] = exp.step_cost(rollout.x[:T], rollout.u, np.arange(T))
    costs[T] = exp.step_cost(rollout.x[T:T + 1], None, T)[0]
    return costs


def execute(exp: Experiment, policy: Any, rng: np.random.Generator) -> Rollout:
    """Run ``policy`` once on the real plant with the experiment's limits."""
    u_max = exp.u_max
    return run_episode(exp.plant, policy, exp.spec.horizon, rng, -u_max, u_max)


def train(exp: Experiment, writer: Any, progress: Progress | None = None,
          scene_of: Callable[[Rollout], Any] | None = None) -> list[IterationSummary]:
    """Run (or continue) the learning loop, writing each finished iteration to ``writer``.

    ``writer`` is a :class:`pirem.store.RunWriter`; iterations it already holds are
    read back as history instead of being repeated.  Returns all iteration summaries.
    """
    from ..store import RunReader

    notify = progress or (lambda event: None)
    spec = exp.spec
    max_iter = spec.stop.max_rollouts if exp.algorithm.learns else 1
    reader = RunReader(writer.run_dir)
    done = writer.finished_iterations()
    history = [rollout_from_record(r) for r in reader.rollouts(kind="train")]
    summaries = [_summary_from_dict(s) for s in reader.summaries()]
    if summaries and summaries[-1].success:
        return summaries
    if done and hasattr(exp.algorithm, "restore"):
        policies = [m.data for m in reader.messages("/policy", iteration=done[-1])]
        gps = [m.data for m in reader.messages("/gp", iteration=done[-1])]
        exp.algorithm.restore(policy_from_message(policies[-1]) if policies else None, gps[-1] if gps else None)
    start = done[-1] + 1 if done else 0
    for k in range(start, max_iter):
        rng = np.random.default_rng([spec.seed, k])
        notify({"stage": "plan", "iteration": k, "max_iterations": max_iter})
        plan = exp.algorithm.plan(k, history, rng)
        notify({"stage": "rollout", "iteration": k, "max_iterations": max_iter})
        rollout = execute(exp, plan.policy, rng)
        costs = rollout_cost(exp, rollout)
        history.append(rollout)
        summary = IterationSummary(
            iteration=k, success=is_success(rollout, spec), real_rollouts=len(history),
            policy_search_s=plan.policy_search_s, final_state=rollout.x[-1].tolist(),
            final_cost=float(costs[-1]), total_cost=float(costs.sum()), status=rollout.status,
            message=rollout.message, plan_converged=plan.record.converged)
        with writer.iteration(k) as it:
            if plan.trajectory is not None:
                it.write_ilqr_trajectory(**plan.trajectory)
            if plan.ilqr_trace:
                it.write_ilqr_trace(plan.ilqr_trace)
            for entry in plan.optimizer_trace or ():
                it.write("/policy_search/iteration", "pirem.OptimizerIteration", entry)
            if plan.prediction is not None:
                mean, cov = plan.prediction
                it.write_prediction(mean, cov, t=np.arange(len(mean)) * spec.dt)
            if plan.gp_snapshot is not None:
                it.write_gp_snapshot(plan.gp_snapshot)
            it.write_policy(policy_message(plan.policy))
            it.write_rollout(rollout, kind="train", episode=0, cost=costs,
                             scene=scene_of(rollout) if scene_of else None)
            it.write_summary({**summary.to_dict(), "plan": plan.record.to_dict()})
        summaries.append(summary)
        notify({"stage": "done", "iteration": k, "max_iterations": max_iter, "summary": summary.to_dict()})
        if summary.success:
            break
    return summaries


def policy_message(policy: Any) -> dict:
    """The ``/policy`` message of a policy: its kind and its parameters."""
    params = dict(policy.to_dict())
    return {"kind": params.pop("kind"), "params": params}


def policy_from_message(data: dict) -> Any:
    """Rebuild a policy from its ``/policy`` message (inverse of :func:`policy_message`)."""
    from ..control.policies import policy_from_dict

    return policy_from_dict({"kind": data["kind"], **data["params"]})


def rollout_from_record(rec: dict) -> Rollout:
    """The :class:`~pirem.systems.Rollout` of a stored rollout record (``RunReader.rollouts``)."""
    return Rollout(x=np.asarray(rec["x"], float), u=np.asarray(rec["u"], float).reshape(len(rec["x"]) - 1, -1),
                   t=np.asarray(rec["t"], float), status=rec.get("status", "ok"), message=rec.get("message", ""),
                   extras={k: np.asarray(v) for k, v in (rec.get("extras") or {}).items()})


def _summary_from_dict(d: dict) -> IterationSummary:
    fields = IterationSummary.__dataclass_fields__
    return IterationSummary(**{k: d[k] for k in fields if k in d})

