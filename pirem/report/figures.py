"""Figures from stored runs: predicted state trajectories against the real rollout (thesis fig. 3.2)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..store import RunReader  # noqa: E402
from .tables import FINAL_STATE_COLUMNS, RunRecord  # noqa: E402


def trajectories(run_dir: Path, iteration: int | None = None) -> dict:
    """Prediction and real rollout of one iteration (default: the last) of a run.

    Returns ``{"t", "real" (T+1,n), "mean" (T+1,n) or None, "std" (T+1,n) or None,
    "iteration"}``; without a GP prediction (plain iLQR) the planned trajectory
    stands in for the mean, with no band.
    """
    reader = RunReader(run_dir)
    k = reader.iterations()[-1] if iteration is None else iteration
    (real,) = [r for r in reader.rollouts(iteration=k, kind="train")][:1] or [None]
    if real is None:
        raise ValueError(f"{run_dir}: iteration {k} holds no training rollout")
    pred = [m.data for m in reader.messages("/prediction", iteration=k)]
    mean = std = None
    if pred:
        mean = np.asarray([p["mean"] for p in pred], float)
        std = np.asarray([p["std"] for p in pred], float)
    else:
        plans = [m.data for m in reader.messages("/ilqr/trajectory", iteration=k)]
        if plans:
            mean = np.asarray(plans[-1]["x"], float)
    return {"t": np.asarray(real["t"], float), "real": np.asarray(real["x"], float), "mean": mean, "std": std,
            "iteration": k}


def trajectory_figure(records: list[RunRecord], path: Path) -> Path:
    """One row per run (algorithm), one column per displayed state: prediction ± 2σ vs real."""
    if not records:
        raise ValueError("no runs to plot")
    cols = FINAL_STATE_COLUMNS.get(records[0].system) or [(f"x{i}", i, 1.0) for i in range(len(records[0].final_state))]
    fig, axes = plt.subplots(len(records), len(cols), figsize=(4.2 * len(cols), 2.6 * len(records)),
                             squeeze=False, sharex=True)
    for row, rec in zip(axes, records):
        tr = trajectories(Path(rec.path))
        for ax, (label, i, f) in zip(row, cols):
            if tr["mean"] is not None:
                t_pred = np.arange(len(tr["mean"])) * (tr["t"][1] - tr["t"][0] if len(tr["t"]) > 1 else 1.0)
                ax.plot(t_pred, tr["mean"][:, i] * f, color="tab:blue", label="predicted mean")
                if tr["std"] is not None:
                    lo = (tr["mean"][:, i] - 2 * tr["std"][:, i]) * f
                    hi = (tr["mean"][:, i] + 2 * tr["std"][:, i]) * f
                    ax.fill_between(t_pred, lo, hi, color="tab:blue", alpha=0.2, label="± 2σ")
            ax.plot(tr["t"], tr["real"][:, i] * f, color="tab:red", label="real rollout")
            ax.set_ylabel(label)
            ax.set_title(f"{rec.algorithm} seed {rec.seed}, rollout {tr['iteration'] + 1}", fontsize=9)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0][0].legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(records: list[RunRecord], out_dir: Path) -> list[Path]:
    """``trajectories_<system>.png`` per system: the lowest seed of every algorithm."""
    written = []
    for system in sorted({r.system for r in records}):
        chosen: dict[str, RunRecord] = {}
        for r in sorted((r for r in records if r.system == system), key=lambda r: r.seed):
            chosen.setdefault(r.algorithm, r)
        written.append(trajectory_figure(list(chosen.values()), Path(out_dir) / f"trajectories_{system}.png"))
    return written
