"""Figures from stored runs: predicted state trajectories against the real rollout (thesis fig. 3.2).

``trajectories_<system>.png`` plots the measured rollout of every system;
``fig3_2_<system>.png`` (ball and plate) the true ball position against the prediction;
the robot study's figures 3.7-3.10 and 3.12 come from :mod:`pirem.report.robot`.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..store import RunReader  # noqa: E402
from .calibration import BAND_SIGMAS, calibration_2sigma, read_iteration  # noqa: E402
from .robot import write_robot_figures  # noqa: E402
from .tables import FINAL_STATE_COLUMNS, RunRecord, plate_layout  # noqa: E402

#: Position axes of the ball-and-plate state: (label, state index).
POSITION_AXES = {"ball_plate_1d": [("x", 0)], "ball_plate_2d": [("x", 0), ("y", 1)]}


def trajectories(run_dir: Path, iteration: int | None = None) -> dict:
    """Prediction and real rollout of one iteration (default: the last) of a run.

    Returns ``{"t", "real" (T+1,n), "mean" (T+1,n) or None, "std" (T+1,n) or None,
    "iteration"}``; without a GP prediction (plain iLQR) the planned trajectory
    stands in for the mean, with no band.
    """
    reader = RunReader(run_dir)
    k = reader.iterations()[-1] if iteration is None else iteration
    it = read_iteration(reader, k)
    if it.x is None:
        raise ValueError(f"{run_dir}: iteration {k} holds no training rollout")
    mean = it.mean
    if mean is None:
        plans = [m.data for m in reader.messages("/ilqr/trajectory", iteration=k)]
        if plans:
            mean = np.asarray(plans[-1]["x"], float)
    return {"t": it.t, "real": it.x, "mean": mean, "std": it.std, "iteration": k}


def trajectory_figure(records: list[RunRecord], path: Path) -> Path:
    """One row per run (algorithm), one column per displayed state: prediction ± 2σ vs real."""
    if not records:
        raise ValueError("no runs to plot")
    cols = FINAL_STATE_COLUMNS.get(plate_layout(records[0].system) or records[0].system) or [(f"x{i}", i, 1.0) for i in range(len(records[0].final_state))]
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


def true_position_figure(records: list[RunRecord], path: Path) -> Path:
    """Ball and plate (thesis fig. 3.2): one row per run (algorithm), one column per
    position axis; the last iteration's predicted mean ± 2σ against the true position
    (``true_state``) of its real rollout, in cm over time in s.  A band that reaches
    past the plate is cut at the plate's edges."""
    if not records:
        raise ValueError("no runs to plot")
    axes_of = POSITION_AXES[plate_layout(records[0].system)]
    fig, axes = plt.subplots(len(records), len(axes_of), figsize=(5.0 * len(axes_of), 2.8 * len(records)),
                             squeeze=False, sharex=True)
    for row, rec in zip(axes, records):
        reader = RunReader(Path(rec.path))
        tr = read_iteration(reader, reader.iterations()[-1])
        half = 100.0 * float(reader.metadata().get("spec", {}).get("system", {}).get("plate_half_extent", np.inf))
        dt = tr.t[1] - tr.t[0] if len(tr.t) > 1 else float(reader.metadata()["spec"]["dt"])
        cal = calibration_2sigma(tr)
        title = f"{rec.algorithm} seed {rec.seed}, rollout {tr.iteration + 1}"
        title += "" if cal is None else f", {cal:.0%} of (step, state) pairs in ± 2σ"
        for ax, (name, i) in zip(row, axes_of):
            if tr.mean is not None:
                t_pred = np.arange(len(tr.mean)) * dt
                m, band = 100.0 * tr.mean[:, i], 100.0 * BAND_SIGMAS * tr.std[:, i]
                ax.plot(t_pred, m, color="tab:blue", label="predicted mean")
                ax.fill_between(t_pred, np.maximum(m - band, -half), np.minimum(m + band, half), color="tab:blue",
                                alpha=0.2, label="predicted ± 2σ")
            if tr.true is not None:
                ax.plot(tr.t[1:len(tr.true) + 1], 100.0 * tr.true[:, i], color="tab:red", label="true (real rollout)")
            ax.set_ylabel(f"{name} [cm]")
            notes = [] if tr.mean is not None else ["no prediction stored"]
            notes += [] if tr.true is not None else ["no true state stored"]
            ax.set_title(title + "".join(f"; {n}" for n in notes), fontsize=9)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    for ax in axes.flat:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
            break
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(records: list[RunRecord], out_dir: Path) -> list[Path]:
    """``trajectories_<system>.png`` per system and ``fig3_2_<system>.png`` per
    ball-and-plate system: the lowest seed of every algorithm; then the robot study's figures
    (:func:`pirem.report.robot.write_robot_figures`)."""
    written = []
    for system in sorted({r.system for r in records}):
        chosen: dict[str, RunRecord] = {}
        for r in sorted((r for r in records if r.system == system), key=lambda r: r.seed):
            chosen.setdefault(r.algorithm, r)
        written.append(trajectory_figure(list(chosen.values()), Path(out_dir) / f"trajectories_{system}.png"))
        if plate_layout(system):
            written.append(true_position_figure(list(chosen.values()), Path(out_dir) / f"fig3_2_{system}.png"))
    return written + write_robot_figures(records, out_dir)
