"""Whether the learned policies hold: the evaluation episodes of every iteration, per run and per
(system, algorithm).

A policy holds when at least ``stop.success.hold_successes`` of its ``stop.evaluation_episodes``
fresh episodes (never trained on) end at rest at the centre on the true state.  Beside the hold
count the section gives the thesis' own criterion (the training rollout alone), the model plan's
hold count (iteration 0 of the PIREM variants: the approximate model's plan before any learning)
against the run's incumbent policy (:func:`pirem.algorithms.loop.incumbent`), and the incumbent's
evaluation final distance and speed.  A PIREM variant that succeeds with its model-only plan
learned nothing: the row says "no learning: the model plan holds" (on the rigid ball the model is exact).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..algorithms.loop import incumbent
from ..registry import model_first
from ..store import RunReader
from .records import _float, _markdown, _mean_std


@dataclass
class HoldRun:
    """The evaluation outcome of one run, per iteration and for its incumbent policy."""

    seed: int
    episodes: int
    successes: list[int]                 # per iteration: evaluation episodes at rest
    hold_iteration: int | None           # first iteration that holds (judged_by: hold), else None
    hold_rollouts: int | None            # real rollouts up to it
    thesis_rollouts: int | None          # real rollouts up to the first training rollout that succeeds (the thesis' test)
    incumbent_iteration: int
    incumbent_successes: int
    distance_mean: float                 # the incumbent's evaluation episodes [m], [m/s]
    distance_std: float
    speed_mean: float
    speed_std: float


def hold_run(run_dir: Path) -> HoldRun | None:
    """The :class:`HoldRun` of a stored run, or ``None`` when no iteration has evaluation episodes."""
    reader = RunReader(Path(run_dir))
    summaries = [s for s in reader.summaries() if s.get("evaluation")]
    if not summaries:
        return None
    meta = reader.metadata()
    spec = meta.get("spec", {})
    need = int(spec.get("stop", {}).get("success", {}).get("hold_successes", 6))
    counts = [int(s["evaluation"]["successes"]) for s in summaries]
    best, top = incumbent((int(s["iteration"]), c) for s, c in zip(summaries, counts))
    ev = next(s["evaluation"] for s in summaries if int(s["iteration"]) == best)
    holds = [s for s, c in zip(summaries, counts) if c >= need]
    thesis = [s for s in summaries if s.get("rollout_success", s.get("success"))]
    return HoldRun(seed=int(meta.get("run", {}).get("seed", spec.get("seed", 0))),
                   episodes=int(ev["episodes"]), successes=counts,
                   hold_iteration=int(holds[0]["iteration"]) if holds else None,
                   hold_rollouts=int(holds[0]["real_rollouts"]) if holds else None,
                   thesis_rollouts=int(thesis[0]["real_rollouts"]) if thesis else None,
                   incumbent_iteration=best, incumbent_successes=top,
                   distance_mean=_float(ev.get("final_distance_mean")), distance_std=_float(ev.get("final_distance_std")),
                   speed_mean=_float(ev.get("final_speed_mean")), speed_std=_float(ev.get("final_speed_std")))


def _scaled_mean_std(values: list[float], scale: float, unit: str) -> str:
    """:func:`~pirem.report.records._mean_std` of the finite values times ``scale``, with ``unit``;
    ``–`` without any."""
    a = scale * np.asarray(values, float)
    a = a[np.isfinite(a)]
    return f"{_mean_std(list(a))} {unit}".rstrip() if a.size else "–"


def hold_markdown(groups: dict[tuple[str, str, str], list[str]]) -> list[str]:
    """The section "Policies that hold" for ``{(system, algorithm, row label): [run folder, ...]}``;
    empty when no run has evaluation episodes."""
    rows = []
    for (system, algorithm, label), paths in sorted(groups.items()):
        runs = sorted((r for r in (hold_run(Path(p)) for p in paths) if r is not None), key=lambda r: r.seed)
        if not runs:
            continue
        n = runs[0].episodes
        to_hold = ", ".join("✗" if r.hold_rollouts is None else str(r.hold_rollouts) for r in runs)
        thesis = ", ".join("✗" if r.thesis_rollouts is None else str(r.thesis_rollouts) for r in runs)
        model = model_first(algorithm)
        model_vs = ", ".join(f"{r.successes[0]}→{r.incumbent_successes}" for r in runs) if model else "–"
        flag = " (no learning: the model plan holds)" if model and any(r.hold_iteration == 0 for r in runs) else ""
        plate = system.startswith("ball_plate")           # positions in m (shown in cm), else the states' units
        scale, dist_unit, speed_unit = (100.0, "cm", "cm/s") if plate else (1.0, "", "")
        rows.append([system, label + flag, ", ".join(str(r.seed) for r in runs),
                     f"{sum(r.hold_iteration is not None for r in runs)}/{len(runs)}", to_hold, thesis,
                     " / ".join(",".join(map(str, r.successes)) for r in runs), model_vs,
                     _scaled_mean_std([r.distance_mean for r in runs], scale, dist_unit),
                     _scaled_mean_std([r.speed_mean for r in runs], scale, speed_unit)])
    if not rows:
        return []
    header = ["system", "algorithm", "seeds", "hold", "rollouts to hold", "rollouts to the thesis' success",
              f"at the target of {n} per iteration", "model plan → incumbent", "incumbent final distance",
              "incumbent final speed"]
    lines = ["", "## Policies that hold (evaluation episodes, true state)", "",
             "Hold: at least `stop.success.hold_successes` of the evaluation episodes (fresh start draws, never "
             "trained on) end at rest at the centre. The thesis' success is the training rollout's own test. "
             "Distance and speed: the incumbent policy's evaluation means (over stop.success.dims and "
             "final_dims), mean ± std over seeds.", ""]
    return lines + _markdown(header, rows) + [""]
