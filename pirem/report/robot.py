"""The robot study (thesis 3.2.2, 3.2.3): figures 3.7-3.10 and 3.12 and its table, over KUKA runs.

A robot run is a 1D ball-and-plate run on the KUKA mount (the thesis' robot study is 1D):
:func:`pirem.report.tables.system_label` gives it ``ball_plate_1d_<ball>_kuka``.  Everything
is computed from what the runs stored:
the true state (``true_state`` extra, never the measured one) of the training rollout
(``kind: train``) and of the evaluation episodes (``kind: eval``, the thesis' 7 executions
of one policy), the commanded and measured plate tilt (``command``, ``tilt`` extras), the
planned feed-forward controls (``/ilqr/trajectory``) and the iteration summaries.
Iteration ``k`` is the policy search before real rollout ``k + 1`` and that rollout.

Each ``*_series`` function returns the numbers its figure plots; a figure whose data is
absent is not written (no file, no error).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..registry import algorithm_entry, report_label, report_rank  # noqa: E402
from ..store import RunReader  # noqa: E402
from .calibration import read_iteration  # noqa: E402
from .records import RunRecord, _markdown, _mean_std, per_iteration_medians, robot_ball  # noqa: E402

#: The thesis' success band: the ball within 5 cm of the centre and below 5 cm/s (tables 3.4, 3.6).
SUCCESS_POSITION_M = 0.05
SUCCESS_VELOCITY_M_S = 0.05
#: The iterations whose policy-search times are compared, counted from 1 (the 10th and the 3rd:
#: indices k = 9 and k = 2; flat growth: ratio <= GROWTH_TARGET).
GROWTH_LATE, GROWTH_EARLY, GROWTH_TARGET = 10, 3, 2.0
THESIS_TIME = ("Thesis: 8.5 h of policy search in 10 iterations on average over the robot runs, "
               "2 h for the 11th iteration alone (growth with the number of GP data points).")
_RAD_TO_DEG = 180.0 / np.pi


def robot_records(records: list[RunRecord]) -> dict[str, list[RunRecord]]:
    """The robot runs by ball, each list ordered by algorithm (the registry's order, :mod:`pirem.registry`:
    fig. 3.10 shows PILCO-iLQR left, PIREM-iLQR right) and seed."""
    out: dict[str, list[RunRecord]] = {}
    for r in sorted(records, key=_order):
        ball = robot_ball(r.system)
        if ball is not None:
            out.setdefault(ball, []).append(r)
    return dict(sorted(out.items()))


def _order(r: RunRecord) -> tuple:
    return report_rank(r.algorithm), r.algorithm, r.seed, r.name


def _eval_rollouts(reader: RunReader, k: int) -> list[dict]:
    return sorted(reader.rollouts(iteration=k, kind="eval", damaged=False), key=lambda r: r["episode"])


def _true_states(rollout: dict) -> np.ndarray | None:
    """The true states ``(T, n)`` after each step of a stored rollout, or ``None`` without them."""
    true = rollout["extras"].get("true_state")
    if true is None or len(true) == 0:
        return None
    return np.asarray(true, float).reshape(len(rollout["t"]) - 1, -1)


def _final_true(rollout: dict) -> np.ndarray | None:
    """The true state after a stored rollout's last step, or ``None`` without one."""
    true = _true_states(rollout)
    return None if true is None else true[-1]


# --- fig. 3.7 -------------------------------------------------------------------------------------------

def final_state_series(run_dir: Path) -> dict:
    """Fig. 3.7: per finished iteration the true final position and velocity [m, m/s] of its
    training rollout; NaN where the rollout stored no true state.
    ``{"iteration" (K,), "x" (K,), "vx" (K,)}``."""
    reader = RunReader(run_dir)
    ks = reader.iterations()
    finals = []
    for k in ks:
        true = read_iteration(reader, k).true
        finals.append(true[-1, :2] if true is not None and len(true) else np.full(2, np.nan))
    finals = np.asarray(finals, float).reshape(len(ks), 2)
    return {"iteration": np.asarray(ks, int), "x": finals[:, 0], "vx": finals[:, 1]}


def seed_mean(series: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Per iteration index the mean of ``series[i][key]`` over the seeds that reached it with
    a finite value: ``(iterations, means)``, iterations without any value left out."""
    values: dict[int, list[float]] = {}
    for s in series:
        for k, v in zip(s["iteration"], s[key]):
            if np.isfinite(v):
                values.setdefault(int(k), []).append(float(v))
    ks = sorted(values)
    return np.asarray(ks, int), np.asarray([np.mean(values[k]) for k in ks], float)


def final_state_figure(runs: list[RunRecord], ball: str, path: Path) -> Path | None:
    """Fig. 3.7: final true position (cm) and velocity (cm/s) over the iteration index, one
    colour per algorithm: each seed faint, bold the mean over the seeds that reached the
    iteration (a seed that succeeded stops there); the 5 cm / 5 cm/s
    success band shaded.  ``None`` (nothing written) when no run stored a true state."""
    by_alg = _by_algorithm(runs)
    series = {a: [final_state_series(Path(r.path)) for r in rs] for a, rs in by_alg.items()}
    if not any(np.isfinite(s["x"]).any() for ss in series.values() for s in ss):
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 3.8))
    panels = (("x", "final position x [cm]", SUCCESS_POSITION_M), ("vx", "final velocity vx [cm/s]",
                                                                      SUCCESS_VELOCITY_M_S))
    for ax, (key, label, band) in zip(axes, panels):
        unit = label[label.index("[") + 1:-1]
        ax.axhspan(-100 * band, 100 * band, color="tab:green", alpha=0.15,
                   label=f"success band ± {100 * band:g} {unit}")
        for c, (algorithm, ss) in enumerate(series.items()):
            colour = f"C{c}"
            for s in ss:
                ax.plot(s["iteration"], 100 * s[key], color=colour, alpha=0.3, lw=0.8, marker=".")
            ks, mean = seed_mean(ss, key)
            ax.plot(ks, 100 * mean, color=colour, lw=2, marker="o",
                    label=f"{algorithm}: mean over the seeds at k (of {len(ss)})")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("iteration k (real rollout k + 1)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"Fig. 3.7 ({ball} ball, KUKA): true final state of the training rollout; faint: single seeds",
                 fontsize=10)
    return _save(fig, path)


# --- fig. 3.8 -------------------------------------------------------------------------------------------

def evaluation_distance_series(run_dir: Path) -> dict:
    """Fig. 3.8: per iteration with evaluation episodes, the final distance to the centre along
    x, ``|x_T|`` of the true state, over those episodes: mean, std (``ddof=0``, as the
    iteration summary's ``final_distance_std``) and the number of episodes with a finite true
    final state (the others, ended early by the plant, are left out).
    ``{"iteration", "mean", "std", "episodes"}`` (arrays)."""
    reader = RunReader(run_dir)
    ks, means, stds, counts = [], [], [], []
    for k in reader.iterations():
        finals = [_final_true(r) for r in _eval_rollouts(reader, k)]
        d = np.array([abs(f[0]) for f in finals if f is not None and np.isfinite(f[0])])
        if d.size:
            ks.append(k)
            means.append(d.mean())
            stds.append(d.std())
            counts.append(d.size)
    return {"iteration": np.asarray(ks, int), "mean": np.asarray(means, float), "std": np.asarray(stds, float),
            "episodes": np.asarray(counts, int)}


def evaluation_figure(runs: list[RunRecord], ball: str, path: Path) -> Path | None:
    """Fig. 3.8: one panel per algorithm with evaluation episodes; per seed the mean ± std
    (error bars) of the final |x| over the episodes against the iteration index (seeds
    shifted slightly apart), the 5 cm success limit drawn.  ``None`` without any evaluation
    episode."""
    panels = {}
    for algorithm, rs in _by_algorithm(runs).items():
        per_seed = [(r, evaluation_distance_series(Path(r.path))) for r in rs]
        per_seed = [(r, s) for r, s in per_seed if len(s["iteration"])]
        if per_seed:
            panels[algorithm] = per_seed
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), squeeze=False)
    for ax, (algorithm, per_seed) in zip(axes[0], panels.items()):
        for j, (r, s) in enumerate(per_seed):
            shift = 0.08 * (j - (len(per_seed) - 1) / 2)
            ax.errorbar(s["iteration"] + shift, 100 * s["mean"], yerr=100 * s["std"], marker="o", capsize=3,
                        label=f"seed {r.seed} ({s['episodes'].max()} episodes)")
        ax.axhline(100 * SUCCESS_POSITION_M, color="tab:green", ls="--",
                   label=f"success limit {100 * SUCCESS_POSITION_M:g} cm")
        ax.set_ylim(bottom=0.0)
        ax.set_xlabel("iteration k (policy of real rollout k + 1)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel("final |x| [cm], mean ± std over episodes")
        ax.set_title(algorithm, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"Fig. 3.8 ({ball} ball, KUKA): final distance to the centre along x\nover the evaluation "
                 "episodes (true state)", fontsize=10)
    return _save(fig, path)


# --- fig. 3.9 -------------------------------------------------------------------------------------------

def tilt_series(run_dir: Path, iteration: int) -> dict | None:
    """Fig. 3.9: commanded and measured plate tilt about the x-axis [deg] after each step of
    iteration ``iteration``'s training rollout, at the step's end time.  ``None`` when the
    rollout stored neither extra.  ``{"t" (T,), "command" (T,), "tilt" (T,)}``."""
    rollouts = RunReader(run_dir).rollouts(iteration=iteration, kind="train", damaged=False)
    if not rollouts or "command" not in rollouts[0]["extras"] or "tilt" not in rollouts[0]["extras"]:
        return None
    r = rollouts[0]
    steps = len(r["t"]) - 1
    command = np.asarray(r["extras"]["command"], float).reshape(steps, -1)[:, 0]
    tilt = np.asarray(r["extras"]["tilt"], float).reshape(steps, -1)[:, 0]
    return {"t": np.asarray(r["t"], float)[1:], "command": _RAD_TO_DEG * command, "tilt": _RAD_TO_DEG * tilt}


def tilt_run(runs: list[RunRecord]) -> RunRecord | None:
    """The run fig. 3.9 shows: closed-loop PIREM-iLQR of the lowest seed, else the first run
    (in the registry's order of algorithms and by seed)."""
    closed = [r for r in runs if r.algorithm == "pirem-ilqr-closed"]
    return (closed or runs or [None])[0]


def tilt_figure(runs: list[RunRecord], ball: str, path: Path) -> Path | None:
    """Fig. 3.9: commanded against measured plate tilt [deg] over time of the last training
    rollout of :func:`tilt_run`; ``None`` when that rollout stored no tilt."""
    run = tilt_run(runs)
    if run is None:
        return None
    k = RunReader(Path(run.path)).iterations()[-1]
    s = tilt_series(Path(run.path), k)
    if s is None:
        return None
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    ax.plot(s["t"], s["command"], color="tab:blue", drawstyle="steps-pre", label="commanded tilt")
    ax.plot(s["t"], s["tilt"], color="tab:red", label="measured tilt")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("plate tilt θx [deg]")
    ax.set_title(f"Fig. 3.9 ({ball} ball, KUKA): commanded vs measured tilt\n{run.name}\n{run.algorithm} "
                 f"seed {run.seed}, iteration {k} (training rollout {k + 1})", fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


# --- fig. 3.10 ------------------------------------------------------------------------------------------

def feedforward_series(run_dir: Path, dt: float) -> list[tuple[int, np.ndarray]]:
    """Fig. 3.10: per iteration that stored a plan, its feed-forward tilt rate [deg/s],
    ``u / dt`` of the plan's controls (``/ilqr/trajectory``, the last of the iteration).

    PILCO-iLQR's ``belief-plan`` holds its feed-forward controls.  PIREM-iLQR's ``model-plan``
    (iteration 0) holds ``u^a``; its ``residual-belief-plan`` holds the belief-iLQR control,
    which is the total nominal control ``w = u^a + Delta u_bar`` (the executed policy adds
    ``res.u - u^a`` to ``u^a``, :func:`pirem.algorithms.pirem_ilqr.superposed_policy`), so
    its ``u`` is already the total feed-forward ``u^a + Delta u_bar``.
    """
    reader = RunReader(run_dir)
    out = []
    for k in reader.iterations():
        plans = [m.data for m in reader.messages("/ilqr/trajectory", iteration=k, damaged=False)]
        if plans:
            u = np.asarray(plans[-1]["u"], float)
            out.append((k, _RAD_TO_DEG * u[:, 0] / dt))
    return out


def feedforward_runs(runs: list[RunRecord]) -> dict[str, RunRecord]:
    """The runs fig. 3.10 compares: PILCO-iLQR and closed-loop PIREM-iLQR, each of the lowest
    seed both have (else each its own lowest seed); only the algorithms present."""
    by_alg = {a: rs for a, rs in _by_algorithm(runs).items() if a in ("pilco-ilqr", "pirem-ilqr-closed")}
    common = sorted(set.intersection(*({r.seed for r in rs} for rs in by_alg.values()))) if by_alg else []
    return {a: next((r for r in rs if common and r.seed == common[0]), rs[0]) for a, rs in by_alg.items()}


def feedforward_figure(runs: list[RunRecord], ball: str, path: Path) -> Path | None:
    """Fig. 3.10: feed-forward controls of PILCO-iLQR (left) and closed-loop PIREM-iLQR (right),
    one line per iteration coloured by the iteration index.  With only one of the two runs
    present its panel alone is drawn; ``None`` when neither stored a plan."""
    panels = {}
    for algorithm, r in feedforward_runs(runs).items():
        series = feedforward_series(Path(r.path), float(r.dt))
        if series:
            panels[algorithm] = (r, series)
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 3.8), squeeze=False, sharey=True)
    last = max(k for _, series in panels.values() for k, _ in series)
    cmap = plt.get_cmap("viridis")
    for ax, (algorithm, (r, series)) in zip(axes[0], panels.items()):
        for k, rate in series:
            t = np.arange(len(rate)) * float(r.dt)
            ax.plot(t, rate, color=cmap(k / max(last, 1)), lw=1.0, label=f"iteration {k}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("feed-forward tilt rate [deg/s]")
        ax.set_title(f"{algorithm} seed {r.seed}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2)
    fig.suptitle(f"Fig. 3.10 ({ball} ball, KUKA): planned feed-forward controls u/dt per iteration", fontsize=10)
    return _save(fig, path)


# --- fig. 3.12 ------------------------------------------------------------------------------------------

def spread_series(run_dir: Path) -> dict | None:
    """Fig. 3.12: the iteration whose training rollout and evaluation episodes (one policy)
    end farthest apart (range of the true final x, ties: the earliest) and their true
    trajectories; ``None`` when no iteration has two rollouts with a true state.
    ``{"iteration", "spread" [m], "rollouts": [(label, t (T,), x (T,), vx (T,))]}``."""
    reader = RunReader(run_dir)
    best = None
    for k in reader.iterations():
        chosen = reader.rollouts(iteration=k, kind="train", damaged=False)[:1] + _eval_rollouts(reader, k)
        curves = []
        for r in chosen:
            true = _true_states(r)
            if true is None:
                continue
            label = "training rollout" if r["kind"] == "train" else f"evaluation episode {r['episode']}"
            curves.append((label, np.asarray(r["t"], float)[1:], true[:, 0], true[:, 1]))
        finals = np.array([c[2][-1] for c in curves if np.isfinite(c[2][-1])])
        if finals.size < 2:
            continue
        spread = float(finals.max() - finals.min())
        if best is None or spread > best["spread"]:
            best = {"iteration": k, "spread": spread, "rollouts": curves}
    return best


def spread_figure(runs: list[RunRecord], path: Path) -> Path | None:
    """Fig. 3.12 (rice ball): true x [cm] and vx [cm/s] over time of the training rollout and
    the evaluation episodes of one iteration (:func:`spread_series`) of the run of
    :func:`tilt_run`; ``None`` without such an iteration."""
    run = tilt_run(runs)
    s = None if run is None else spread_series(Path(run.path))
    if s is None:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 3.8))
    for ax, (j, label) in zip(axes, ((2, "x [cm]"), (3, "vx [cm/s]"))):
        for c, curve in enumerate(s["rollouts"]):
            ax.plot(curve[1], 100 * curve[j], color=f"C{c}", label=curve[0])
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"true {label}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"Fig. 3.12 (rice ball, KUKA): one policy, {len(s['rollouts'])} executions\n{run.name}, "
                 f"{run.algorithm} seed {run.seed}, iteration {s['iteration']} (final x spread "
                 f"{100 * s['spread']:.1f} cm)", fontsize=9)
    return _save(fig, path)


def write_robot_figures(records: list[RunRecord], out_dir: Path) -> list[Path]:
    """``fig3_7_<ball>.png``, ``fig3_8_<ball>.png``, ``fig3_9_<ball>.png``,
    ``fig3_10_<ball>.png`` per ball of the robot runs and ``fig3_12.png`` for the rice ball;
    each only when its data is stored."""
    written = []
    for ball, runs in robot_records(records).items():
        out = Path(out_dir)
        written += [final_state_figure(runs, ball, out / f"fig3_7_{ball}.png"),
                    evaluation_figure(runs, ball, out / f"fig3_8_{ball}.png"),
                    tilt_figure(runs, ball, out / f"fig3_9_{ball}.png"),
                    feedforward_figure(runs, ball, out / f"fig3_10_{ball}.png")]
        if ball == "rice":
            written.append(spread_figure(runs, out / "fig3_12.png"))
    return [p for p in written if p is not None]


# --- table ----------------------------------------------------------------------------------------------

@dataclass
class RobotRow:
    """One ball, algorithm and settings over its complete runs (seed order; ``variant``: the settings
    that set it apart from the ball's other runs of the algorithm, "" when alone).  ``rollouts_to_success``:
    per run the real rollouts of its successful iteration, ``None`` for a run that did not
    succeed; ``search_medians``: per iteration index the median policy-search time [s] over
    the seeds that reached it; ``growth``: ``search_medians[GROWTH_LATE] /
    search_medians[GROWTH_EARLY]`` of the 10th and 3rd iterations (``None``: not reached or a
    zero time)."""

    system: str
    ball: str
    algorithm: str
    variant: str
    settings_hash: str
    seeds: list[int]
    rollouts_to_success: list[int | None]
    policy_search_s: list[float]
    search_medians: list[float | None]
    growth: float | None
    judged_by: list[str]
    unfinished: int

    @property
    def successes(self) -> int:
        return sum(n is not None for n in self.rollouts_to_success)

    @property
    def median_rollouts_to_success(self) -> float | None:
        done = [n for n in self.rollouts_to_success if n is not None]
        return float(np.median(done)) if done else None


def growth_ratio(medians: list[float | None], late: int = GROWTH_LATE, early: int = GROWTH_EARLY) -> float | None:
    """The ``late``-th iteration's median over the ``early``-th's (counted from 1: indices
    ``late - 1``, ``early - 1``); ``None`` when either is missing or the early one is 0."""
    i, j = late - 1, early - 1
    if max(i, j) >= len(medians) or medians[i] is None or not medians[j]:
        return None
    return float(medians[i] / medians[j])


def robot_rows(records: list[RunRecord]) -> list[RobotRow]:
    """The table's rows: per ball, algorithm and settings of the robot runs, complete runs only."""
    rows = []
    for ball, runs in robot_records(records).items():
        for (algorithm, _), every in _by_settings(runs).items():
            rs = [r for r in every if not r.not_counted]
            if not rs:
                continue
            medians = [m for m, _ in per_iteration_medians([r.policy_search_s_per_iteration for r in rs])]
            rows.append(RobotRow(rs[0].system, ball, algorithm, rs[0].variant, rs[0].settings_hash, [r.seed for r in rs],
                                 [r.real_rollouts if r.success else None for r in rs],
                                 [r.policy_search_s for r in rs], medians, growth_ratio(medians),
                                 [r.success_judged_by for r in rs], len(every) - len(rs)))
    return rows


#: What ``stop.success.judged_by`` judges (specs without the key judge the training rollout).
JUDGED_TEXT = {"rollout": "the training rollout", "evaluation_mean": "the mean of the evaluation episodes",
               "hold": "whether the policy holds (evaluation episodes at rest)"}


def _judged_text(judged_by: list[str]) -> str:
    return ", ".join(JUDGED_TEXT.get(k, k) for k in sorted(set(judged_by)))


def _seconds(v: float | None) -> str:
    return "–" if v is None else f"{v:.3g}"


def robot_markdown(records: list[RunRecord]) -> list[str]:
    """Markdown section "Robot study (thesis 3.2.2)": per ball and algorithm successes,
    rollouts to success (✗: did not succeed), total policy-search time, the growth of the
    policy search from iteration 3 to 10 against the flat-growth target, how success was
    judged, the thesis' outcome; then per ball the policy-search time per iteration index.
    Empty without robot runs."""
    rows = robot_rows(records)
    if not rows:
        return []
    out = ["## Robot study (thesis 3.2.2)", "",
           "KUKA-mounted plate in PyBullet, 1D.  Rollouts to success: per seed the real rollouts of the successful "
           "iteration, ✗ for a run that never succeeded; the median is over the successful runs.  Policy search: "
           "GP fit and policy improvement, summed over the run.  Growth: median (over seeds) policy search of "
           f"the {GROWTH_LATE}th iteration (k = {GROWTH_LATE - 1}) over that of the {GROWTH_EARLY}rd (k = "
           f"{GROWTH_EARLY - 1}); flat-growth target ≤ {GROWTH_TARGET:g}.",
           "", THESIS_TIME, ""]
    body = []
    for row in rows:
        cells = ", ".join(f"s{s}: {'✗' if n is None else n}" for s, n in zip(row.seeds, row.rollouts_to_success))
        median = row.median_rollouts_to_success
        if row.growth is None:
            growth = f"– ({GROWTH_LATE}th iteration not reached)" if len(row.search_medians) < GROWTH_LATE else "–"
        else:
            verdict = "meets" if row.growth <= GROWTH_TARGET else f"misses by {row.growth - GROWTH_TARGET:.2g}"
            growth = f"{row.growth:.2f} ({verdict} ≤ {GROWTH_TARGET:g})"
        search = [row.search_medians[n - 1] if n <= len(row.search_medians) else None for n in (GROWTH_EARLY, GROWTH_LATE)]
        label = report_label(row.algorithm) + (f" ({row.variant})" if row.variant else "")
        body.append([row.ball, label, f"{row.successes} / {len(row.seeds)}", cells,
                     "✗" if median is None else f"{median:g}", _mean_std(row.policy_search_s),
                     _seconds(search[0]), _seconds(search[1]), growth, _judged_text(row.judged_by),
                     thesis_outcome(row.ball, row.algorithm)])
    out += _markdown(["ball", "algorithm", "successes / runs", "rollouts to success", "median rollouts to success",
                      "policy search [s] (mean ± std)", f"{GROWTH_EARLY}rd iteration [s]",
                      f"{GROWTH_LATE}th iteration [s]", f"growth {GROWTH_LATE}th/{GROWTH_EARLY}rd", "success judged on",
                      "thesis"], body)
    for ball in dict.fromkeys(r.ball for r in rows):
        ours = [r for r in rows if r.ball == ball]
        width = max(len(r.search_medians) for r in ours)
        out += ["", f"### Robot, {ball} ball: policy-search time per iteration [s] (median over seeds)", ""]
        body = [[r.algorithm + (f" ({r.variant})" if r.variant else ""), *map(_seconds, r.search_medians),
                 *[""] * (width - len(r.search_medians))]
                for r in ours]
        out += _markdown(["algorithm", *map(str, range(width))], body)
        judged = sorted({j for r in ours for j in r.judged_by})
        if ball == "rice" or "evaluation_mean" in judged:
            out += ["", _judged_sentence(ball, ours)]
        unfinished = sum(r.unfinished for r in ours)
        if unfinished:
            out += ["", f"{unfinished} unfinished {ball} run{'s' * (unfinished != 1)} not counted."]
    return out + [""]


def _judged_sentence(ball: str, rows: list[RobotRow]) -> str:
    """How success was judged for a ball's runs (``stop.success.judged_by``; older specs lack
    the key and judge the training rollout)."""
    parts = []
    for row in rows:
        n = len(row.judged_by)
        kinds = sorted(set(row.judged_by))
        if len(kinds) == 1:
            parts.append(f"{row.algorithm}: {'all' if n > 1 else 'the'} {n} run{'s' * (n != 1)} on "
                         + JUDGED_TEXT.get(kinds[0], kinds[0]))
        else:
            parts.append(f"{row.algorithm}: " + ", ".join(
                f"{row.judged_by.count(k)} of {n} runs on {JUDGED_TEXT.get(k, k)}" for k in kinds))
    return (f"Success ({ball} ball) is judged by `stop.success.judged_by`: `evaluation_mean` judges the mean over the "
            "evaluation episodes of the final distance from the target (fig. 3.8), `hold` whether at least "
            "`stop.success.hold_successes` evaluation episodes end at rest at the centre, `rollout` (also specs "
            "without the key) the training rollout.  " + "; ".join(parts) + ".")


def robot_csv_columns(records: list[RunRecord]) -> dict[tuple[str, str, str], dict]:
    """Extra CSV columns of the robot systems' rows, keyed by (system, algorithm, settings hash)."""
    out = {}
    for row in robot_rows(records):
        out[(row.system, row.algorithm, row.settings_hash)] = {
            "robot_rollouts_to_success": ";".join("x" if n is None else str(n) for n in row.rollouts_to_success),
            "robot_median_rollouts_to_success": "" if row.median_rollouts_to_success is None
            else row.median_rollouts_to_success,
            f"robot_search_growth_{GROWTH_LATE}_{GROWTH_EARLY}": "" if row.growth is None else row.growth,
            "robot_success_judged_by": ";".join(row.judged_by),
            "thesis_robot": thesis_outcome(row.ball, row.algorithm),
        }
    return out


def thesis_outcome(ball: str, algorithm: str) -> str:
    """What thesis 3.2.2 reports for ``algorithm`` on the robot with ``ball`` (the registry's ``robot``)."""
    entry = algorithm_entry(algorithm)
    return (entry.robot.get(ball) if entry else None) or "not run in the thesis"


def _grouped(runs: list[RunRecord], key, order=_order) -> dict:
    """``runs`` sorted by ``order`` and grouped by ``key``, in order of first appearance."""
    out: dict = {}
    for r in sorted(runs, key=order):
        out.setdefault(key(r), []).append(r)
    return out


def _by_algorithm(runs: list[RunRecord]) -> dict[str, list[RunRecord]]:
    return _grouped(runs, lambda r: r.algorithm)


def _by_settings(runs: list[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    """Runs by algorithm and settings hash (report order, then variant, then seed)."""
    return _grouped(runs, lambda r: (r.algorithm, r.settings_hash),
                    lambda r: (report_rank(r.algorithm), r.algorithm, r.variant, r.seed, r.name))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
