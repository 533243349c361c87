"""Execute a stored policy again (``pirem rollout``): fresh start states, stored in the run.

:func:`rerun` loads the policy of one finished iteration from the run store, executes
it ``episodes`` times on the real plant and writes the rollouts to the run's next
``rollouts_XXX.mcap``.  Episode ``j`` of file ``i`` draws from
``SeedSequence([seed, 1_000_000 + i]).spawn(episodes)[j]``, apart from the training
iterations' ``[seed, k]``.  Ctrl-C ends the episodes early and keeps the finished ones.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..spec import parse_spec
from ..store import RunReader, RunWriter, StoreError
from ..store.reader import rollouts_file_name
from ..store.writer import Observer, interrupts_held
from .build import build_experiment, scene_function
from .loop import execute, is_success, policy_from_message, rollout_cost

#: Seed offset of the re-execution files, apart from the training iterations' ``[seed, k]``.
RERUN_SEED_OFFSET = 1_000_000


@dataclass
class Episode:
    """One re-execution: its final state, total cost, plant status and the success test."""

    episode: int
    final_state: list[float]
    total_cost: float
    status: str
    message: str
    success: bool


@dataclass
class Rerun:
    """What :func:`rerun` did: the file written, whose policy ran, the finished episodes."""

    file: Path
    policy_iteration: int
    episodes: list[Episode] = field(default_factory=list)
    interrupted: bool = False


def stored_policy_iteration(reader: RunReader, iteration: int | None) -> int:
    """``iteration`` (default: the last finished one), checked against the run's finished iterations."""
    done = reader.iterations()
    if not done:
        raise StoreError(f"{reader.path} holds no finished iteration")
    k = done[-1] if iteration is None else iteration
    if k not in done:
        raise StoreError(f"iteration {k} is not a finished iteration of {reader.path} (finished: {done})")
    return k


def rerun(run_dir: Path, iteration: int | None = None, episodes: int = 1,
          on_episode: Callable[[Episode], None] | None = None, observer: Observer | None = None) -> Rerun:
    """Execute the policy of ``iteration`` (default: the last) ``episodes`` times and store them.

    Raises :class:`~pirem.store.StoreError` when the run, the iteration or its policy is
    missing.  On Ctrl-C the finished episodes stay stored and ``interrupted`` is set
    (a file without any finished episode is removed).  ``observer`` sees every stored
    message (the live view).
    """
    writer = RunWriter.open(run_dir, observer)
    spec = parse_spec(writer.spec, f"stored in {run_dir}")
    reader = RunReader(run_dir)
    k = stored_policy_iteration(reader, iteration)
    policies = [m.data for m in reader.messages("/policy", iteration=k)]
    if not policies:
        raise StoreError(f"iteration {k} of {run_dir} stored no policy")
    policy = policy_from_message(policies[-1])
    index = writer.next_rollouts_index()
    result = Rerun(file=writer.run_dir / rollouts_file_name(index), policy_iteration=k)
    exp = build_experiment(spec)
    scene_of = scene_function(spec)
    try:
        with writer.extra_rollouts(index) as it:
            base = np.random.SeedSequence([spec.seed, RERUN_SEED_OFFSET + index])
            for j in range(episodes):
                (child,) = base.spawn(1)     # the j-th child of spawn(episodes), made when needed
                r = execute(exp, policy, np.random.default_rng(child))
                costs = rollout_cost(exp, r)
                with interrupts_held():   # stored and counted together: the count is what the file holds
                    it.write_rollout(r, kind="eval", episode=j, cost=costs, scene=scene_of(r) if scene_of else None,
                                     policy_iteration=k)
                    result.episodes.append(Episode(j, r.x[-1].tolist(), float(costs.sum()), r.status, r.message,
                                                   is_success(r, spec)))
                if on_episode is not None:
                    on_episode(result.episodes[-1])
    except KeyboardInterrupt:
        result.interrupted = True
        if not result.episodes:
            result.file.unlink(missing_ok=True)
    finally:
        exp.plant.close()
    return result
