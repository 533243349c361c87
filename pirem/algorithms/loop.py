"""The learning loop shared by every algorithm (docs/architecture.md, section 2).

Each iteration: the algorithm improves its policy from the rollouts seen so far
(``Algorithm.plan``), the policy is executed once on the real plant, everything is
written to that iteration's MCAP file, and the success test decides whether to stop.
Iteration ``k`` draws its randomness from ``default_rng([seed, k])``, so a resumed
run continues exactly as an uninterrupted one would.  With ``stop.evaluation_episodes``
the policy then runs that many more times (thesis fig. 3.8, own random streams); those
episodes are stored as kind ``eval`` and never become training data.

An exception inside an iteration ends the run as a :class:`RunFailure` that names the
iteration and the stage (GP fit, policy search, rollout, storing); finished iterations
stay stored.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Protocol

import numpy as np

from ..control.policies import policy_from_dict
from ..spec import ExperimentSpec
from ..store import RunReader, StoreError
from ..store.reader import rollout_from_record
from ..systems import DelayCompensatedPlant, Model, Plant, RemotePlant, Rollout, angle_dims, control_limit, run_episode
from .parallel_searches import run_searches

#: Progress callback: receives small dicts such as ``{"stage": "plan", "iteration": 2}``.
Progress = Callable[[dict[str, Any]], None]


class StageFailure(Exception):
    """An exception raised inside :func:`stage`, carrying the stage's name."""

    def __init__(self, stage: str, error: Exception):
        super().__init__(f"{stage}: {type(error).__name__}: {error}")
        self.stage = stage
        self.error = error

    def __reduce__(self):
        return type(self), (self.stage, self.error)


class RunFailure(RuntimeError):
    """A learning run ended by an exception in iteration ``iteration``, stage ``stage``."""

    def __init__(self, iteration: int, stage: str, error: Exception):
        super().__init__(f"iteration {iteration}, {stage}: {type(error).__name__}: {error}")
        self.iteration = iteration
        self.stage = stage
        self.error = error

    def __reduce__(self):  # picklable, so that a worker process can hand it back
        return type(self), (self.iteration, self.stage, self.error)


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Label exceptions raised inside the block with the stage ``name`` (the innermost wins)."""
    try:
        yield
    except StageFailure:
        raise
    except Exception as exc:
        raise StageFailure(name, exc) from exc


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
    #: The loop stops after this iteration (success, or the last one allowed).
    run_complete: bool = False
    #: What went wrong without ending the run (a failed GP warm start, NaN/inf stored as null).
    warnings: list[str] = field(default_factory=list)
    #: The evaluation episodes' outcome (:func:`evaluation_summary`), when the spec asks for them.
    evaluation: dict[str, Any] | None = None
    #: The thesis' criterion (tables 3.1-3.6): the training rollout alone succeeds.
    rollout_success: bool | None = None
    #: The run's policy so far (:func:`incumbent`): the iteration whose evaluation episodes
    #: succeeded most often (the newer on a tie), and that count.
    incumbent_iteration: int | None = None
    incumbent_successes: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def state_error(x: np.ndarray, target: np.ndarray, angles: tuple[int, ...]) -> np.ndarray:
    """``x - target`` with angle dimensions wrapped to ``(-pi, pi]``."""
    err = np.asarray(x, float) - target
    for d in angles:
        err[..., d] = np.angle(np.exp(1j * err[..., d]))
    return err


def judged_states(rollout: Rollout, spec: ExperimentSpec, measured: bool = False) -> np.ndarray:
    """The states ``x_1 .. x_T`` the success test judges: the plant's true states when it
    reports them and ``stop.success.judged_on`` is ``true``, else (or with ``measured``: what
    a learner may see) the measured ones."""
    true = rollout.extras.get("true_state")
    if not measured and spec.stop.success.judged_on == "true" and true is not None and len(true) == rollout.steps:
        return np.asarray(true, float)
    return np.asarray(rollout.x[1:], float)


def final_errors(rollout: Rollout, spec: ExperimentSpec, measured: bool = False) -> np.ndarray | None:
    """The judged states' errors from the target over the last ``last_steps`` steps
    ``(last_steps, n)``, or ``None`` for an incomplete, failed or non-finite rollout."""
    crit = spec.stop.success
    if not rollout.ok or rollout.steps < spec.horizon:
        return None
    xs = judged_states(rollout, spec, measured)[-crit.last_steps:]
    if not np.all(np.isfinite(xs)):
        return None
    return state_error(xs, np.asarray(spec.target, float), angle_dims(spec))


def errors_succeed(err: np.ndarray, spec: ExperimentSpec) -> bool:
    """Whether final errors ``(last_steps, n)`` meet ``stop.success``: ``dims`` within
    ``tolerance`` over all of them, ``final_dims`` within ``final_tolerance`` at the last."""
    crit = spec.stop.success
    dims = crit.dims or list(range(err.shape[1]))
    tol = np.broadcast_to(np.asarray(crit.tolerance, float), (len(dims),))
    if not np.all(np.abs(err[:, dims]) <= tol):
        return False
    final_tol = np.broadcast_to(np.asarray(crit.final_tolerance, float), (len(crit.final_dims),))
    return bool(np.all(np.abs(err[-1, crit.final_dims]) <= final_tol))


def is_success(rollout: Rollout, spec: ExperimentSpec, measured: bool = False) -> bool:
    """A complete rollout whose last ``last_steps`` states lie within ``tolerance`` of the
    target on ``dims`` and whose last state lies within ``final_tolerance`` on
    ``final_dims`` (thesis tables 3.4/3.6: the ball at rest at the centre).  ``measured``:
    judged on the measured states, as an algorithm must (it never sees the true state)."""
    err = final_errors(rollout, spec, measured)
    return err is not None and errors_succeed(err, spec)


def _mean_errors_succeed(errs: list[np.ndarray | None], spec: ExperimentSpec) -> bool:
    """The success test on the mean over rollouts of the final errors' magnitudes (thesis fig.
    3.8: the mean final distance over 7 executions), so that balls stuck on one side and balls
    past the centre on the other do not cancel; a failed or incomplete rollout (``None``) fails it."""
    if not errs or any(e is None for e in errs):
        return False
    return errors_succeed(np.mean(np.abs(errs), axis=0), spec)


def _final_error_norm(rollout: Rollout, spec: ExperimentSpec, dims: list[int]) -> float:
    """Euclidean norm over ``dims`` of the last judged state's error from the target (``nan``
    for an empty rollout or no dims)."""
    xs = judged_states(rollout, spec)
    if not len(xs) or not dims:
        return float("nan")
    err = state_error(xs[-1], np.asarray(spec.target, float), angle_dims(spec))
    return float(np.linalg.norm(err[dims]))


def final_distance(rollout: Rollout, spec: ExperimentSpec) -> float:
    """Distance of the last judged state from the target over ``stop.success.dims`` (all states
    if empty): the final distance to the centre of thesis fig. 3.8."""
    return _final_error_norm(rollout, spec, spec.stop.success.dims or list(range(len(spec.target))))


def final_speed(rollout: Rollout, spec: ExperimentSpec) -> float:
    """Norm of the last judged state's error over ``stop.success.final_dims`` (the ball's final
    speed when those are its velocities); ``nan`` without final dims."""
    return _final_error_norm(rollout, spec, spec.stop.success.final_dims)


def evaluation_summary(rollouts: list[Rollout], spec: ExperimentSpec) -> dict[str, Any]:
    """What the evaluation episodes of one iteration show: how many, how many succeeded
    one by one, how many the plant ended early, the final distance's and speed's mean and std,
    the success test on their mean (``mean_success``: ``judged_by: evaluation_mean``) and whether
    at least ``stop.success.hold_successes`` succeeded (``hold``: ``judged_by: hold``)."""
    dist = np.array([final_distance(r, spec) for r in rollouts])
    speed = np.array([final_speed(r, spec) for r in rollouts])
    errs = [final_errors(r, spec) for r in rollouts]
    successes = int(sum(e is not None and errors_succeed(e, spec) for e in errs))
    return {"episodes": len(rollouts), "successes": successes,
            "failed": int(sum(not r.ok for r in rollouts)),
            "final_distance_mean": float(np.mean(dist)), "final_distance_std": float(np.std(dist)),
            "final_speed_mean": float(np.mean(speed)), "final_speed_std": float(np.std(speed)),
            "mean_success": _mean_errors_succeed(errs, spec),
            "hold": successes >= spec.stop.success.hold_successes}


def incumbent(evaluated: Iterable[tuple[int, int]]) -> tuple[int | None, int | None]:
    """The run's policy after the iterations ``(iteration, evaluation successes)``, in order: a
    new policy replaces the incumbent only when its evaluation episodes succeed at least as
    often, so learning never hands back a policy that holds less often than one it had
    (``(None, None)`` without evaluated iterations)."""
    best: tuple[int | None, int | None] = (None, None)
    for k, successes in evaluated:
        if best[1] is None or successes >= best[1]:
            best = (k, successes)
    return best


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
    """Run ``policy`` once on the real plant with the experiment's limits; a served plant first
    times the policy and refuses one that cannot keep its period (``RemotePlant.admit``, also
    through a ``DelayCompensatedPlant``)."""
    u_max = exp.u_max
    if isinstance(exp.plant, (RemotePlant, DelayCompensatedPlant)):
        exp.plant.admit(policy, np.asarray(exp.spec.start.mean, dtype=float), exp.spec.horizon)
    return run_episode(exp.plant, policy, exp.spec.horizon, rng, -u_max, u_max)


#: Stream of the evaluation episodes: episode ``e`` of iteration ``k`` draws from
#: ``default_rng([seed, k, EVALUATION_STREAM, e])``, apart from the iteration's own ``[seed, k]``.
EVALUATION_STREAM = 1


def evaluate(exp: Experiment, policy: Any, k: int) -> list[Rollout]:
    """Execute iteration ``k``'s policy ``stop.evaluation_episodes`` times (thesis fig. 3.8).

    Each episode is a function of its own random stream (the plant rebuilds its world at every
    reset), so ``stop.evaluation_workers`` forked processes, each with its copy of the plant's
    simulator, return bit for bit the episodes run one after another."""
    stop = exp.spec.stop

    def episode(e: int) -> Callable[[], Rollout]:
        return lambda: execute(exp, policy, np.random.default_rng([exp.spec.seed, k, EVALUATION_STREAM, e]))

    return run_searches([episode(e) for e in range(stop.evaluation_episodes)], stop.evaluation_workers)


def max_iterations(exp: Experiment) -> int:
    """Iterations a run may take: ``stop.max_rollouts``, or one for a plan without learning."""
    return exp.spec.stop.max_rollouts if exp.algorithm.learns else 1


def plan_warnings(plan: Plan) -> list[str]:
    """Problems a plan survived: a GP warm start that failed (refitted from the data)."""
    fit = (plan.gp_snapshot or {}).get("fit") or {}
    if fit.get("warm_start_failed"):
        return [f"GP warm start from the previous hyperparameters failed ({fit['warm_start_failed']}); "
                "fitted from the data initialisation instead"]
    return []


def nonfinite_warning(counts: dict[str, int]) -> list[str]:
    """The warning for NaN/inf values a file stored as null (``{topic: count}``)."""
    if not counts:
        return []
    where = ", ".join(f"{topic}: {n}" for topic, n in sorted(counts.items()))
    return [f"{sum(counts.values())} NaN/inf values stored as null ({where})"]


def train(exp: Experiment, writer: Any, progress: Progress | None = None,
          scene_of: Callable[[Rollout], Any] | None = None) -> list[IterationSummary]:
    """Run (or continue) the learning loop, writing each finished iteration to ``writer``.

    ``writer`` is a :class:`pirem.store.RunWriter`; iterations it already holds are
    read back as history instead of being repeated.  Returns all iteration summaries.
    Raises :class:`RunFailure` when an iteration fails.
    """
    notify = progress or (lambda event: None)
    max_iter = max_iterations(exp)
    reader = RunReader(writer.run_dir)
    done = writer.finished_iterations()
    if done != list(range(len(done))):
        raise StoreError(f"{writer.run_dir} holds iterations {done}, not 0 to {len(done) - 1}: "
                         "a damaged or missing iteration file must be set aside first")
    history = [rollout_from_record(r) for r in reader.rollouts(kind="train", damaged=False)]
    summaries = [_summary_from_dict(s) for s in reader.summaries()]
    if summaries and summaries[-1].success:
        return summaries
    if done and hasattr(exp.algorithm, "restore"):
        policies = [m.data for m in reader.messages("/policy", iteration=done[-1])]
        gps = [m.data for m in reader.messages("/gp", iteration=done[-1])]
        exp.algorithm.restore(policy_from_message(policies[-1]) if policies else None, gps[-1] if gps else None)
    start = done[-1] + 1 if done else 0
    for k in range(start, max_iter):
        try:
            summary = _iteration(exp, writer, k, max_iter, history, notify, scene_of, summaries)
        except StageFailure as failure:
            raise RunFailure(k, failure.stage, failure.error) from failure.error
        summaries.append(summary)
        notify({"stage": "done", "iteration": k, "max_iterations": max_iter, "summary": summary.to_dict()})
        if summary.success:
            break
    return summaries


def _iteration(exp: Experiment, writer: Any, k: int, max_iter: int, history: list[Rollout], notify: Progress,
               scene_of: Callable[[Rollout], Any] | None, previous: list[IterationSummary]) -> IterationSummary:
    """Plan, execute and store iteration ``k`` after the ``previous`` iterations' summaries;
    ``history`` gets its rollout."""
    spec = exp.spec
    rng = np.random.default_rng([spec.seed, k])
    notify({"stage": "plan", "iteration": k, "max_iterations": max_iter})
    with stage("policy search"):
        plan = exp.algorithm.plan(k, history, rng)
    notify({"stage": "rollout", "iteration": k, "max_iterations": max_iter})
    with stage("rollout"):
        rollout = execute(exp, plan.policy, rng)
        costs = rollout_cost(exp, rollout)
    history.append(rollout)
    evaluations: list[Rollout] = []
    eval_costs: list[np.ndarray] = []
    if spec.stop.evaluation_episodes:
        notify({"stage": "evaluation", "iteration": k, "max_iterations": max_iter})
        with stage("evaluation"):
            evaluations = evaluate(exp, plan.policy, k)
            eval_costs = [rollout_cost(exp, r) for r in evaluations]
    evaluation = evaluation_summary(evaluations, spec) if evaluations else None
    rollout_success = is_success(rollout, spec)
    judged_by = spec.stop.success.judged_by
    if judged_by == "rollout":
        success = rollout_success
    else:                                   # the spec guarantees evaluation episodes
        success = evaluation["mean_success" if judged_by == "evaluation_mean" else "hold"]
    summary = IterationSummary(
        iteration=k, success=success, real_rollouts=len(history),
        policy_search_s=plan.policy_search_s, final_state=rollout.x[-1].tolist(),
        final_cost=float(costs[-1]), total_cost=float(costs.sum()), status=rollout.status,
        message=rollout.message, plan_converged=plan.record.converged, run_complete=success or k == max_iter - 1,
        warnings=plan_warnings(plan),
        evaluation=evaluation, rollout_success=rollout_success)
    summary.incumbent_iteration, summary.incumbent_successes = incumbent(
        (s.iteration, s.evaluation["successes"]) for s in (*previous, summary) if s.evaluation is not None)
    with stage("storing"), writer.iteration(k) as it:
        if plan.trajectory is not None:
            it.write_ilqr_trajectory(**plan.trajectory)
        if plan.ilqr_trace:
            it.write_ilqr_trace(plan.ilqr_trace)
        for entry in plan.optimizer_trace or ():
            it.write("/policy_search/iteration", "pirem.OptimizerIteration", entry)
        if plan.gp_snapshot is not None:
            it.write_gp_snapshot(plan.gp_snapshot)
        it.write_policy(policy_message(plan.policy))
        if plan.prediction is not None:
            mean, cov = plan.prediction
            it.write_prediction(mean, cov, t=np.arange(len(mean)) * spec.dt, overlay=True)
        it.write_rollout(rollout, kind="train", episode=0, cost=costs,
                         scene=scene_of(rollout) if scene_of else None)
        for e, (r, c) in enumerate(zip(evaluations, eval_costs)):
            it.write_rollout(r, kind="eval", episode=e + 1, cost=c, scene=scene_of(r) if scene_of else None,
                             policy_iteration=k)
        summary.warnings += nonfinite_warning(it.nonfinite)
        it.write_summary({**summary.to_dict(), "plan": plan.record.to_dict()})
    return summary


def policy_message(policy: Any) -> dict:
    """The ``/policy`` message of a policy: its kind and its parameters."""
    params = dict(policy.to_dict())
    return {"kind": params.pop("kind"), "params": params}


def policy_from_message(data: dict) -> Any:
    """Rebuild a policy from its ``/policy`` message (inverse of :func:`policy_message`)."""
    return policy_from_dict({"kind": data["kind"], **data["params"]})


def _summary_from_dict(d: dict) -> IterationSummary:
    fields = IterationSummary.__dataclass_fields__
    return IterationSummary(**{k: d[k] for k in fields if k in d})

