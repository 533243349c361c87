"""Result tables over stored runs, beside the thesis' values (thesis tables 3.1-3.6).

Everything here is computed from what the run store holds: the resolved spec in
``meta.mcap``, the per-iteration summaries, and for the true final state and the
calibration the train rollouts and predictions (:mod:`pirem.report.calibration`).
Rendering to Markdown, CSV or JSON is pure string work; the CLI decides where the
text goes.
"""
from __future__ import annotations

import csv
import io
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..store import RunReader
from .calibration import calibration_2sigma, final_true_state, read_iteration
from .hold import hold_markdown

#: Thesis table 3.1 (pendulum): real rollouts and policy-search time [s].
THESIS_PENDULUM = {
    "pilco": {"real_rollouts": 3, "policy_search_s": 67.0, "theta_deg": 1.4, "dtheta_deg_s": 180.1},
    "pirem": {"real_rollouts": 3, "policy_search_s": 118.0, "theta_deg": 1.3, "dtheta_deg_s": 179.6},
    "pilco-ilqr": {"real_rollouts": 3, "policy_search_s": 62.0, "theta_deg": 1.4, "dtheta_deg_s": 180.2},
    "pirem-ilqr-open": {"real_rollouts": 3, "policy_search_s": 52.0, "theta_deg": 2.4, "dtheta_deg_s": 179.5},
    "pirem-ilqr-closed": {"real_rollouts": 2, "policy_search_s": 20.0, "theta_deg": 1.6, "dtheta_deg_s": 179.8},
}
#: Thesis tables 3.3 (2D) and 3.5 (1D): real rollouts and policy-search time [s].
THESIS_BALL_PLATE = {
    2: {"pilco": (10, 128 * 60.0), "pirem": (10, 320 * 60.0), "pilco-ilqr": (10, 168 * 60.0),
        "pirem-ilqr-open": (10, 181 * 60.0), "pirem-ilqr-closed": (2, 10 * 60.0)},
    1: {"pilco": (4, 11 * 60.0), "pirem": (4, 45 * 60.0), "pilco-ilqr": (4, 21 * 60.0),
        "pirem-ilqr-open": (5, 26 * 60.0), "pirem-ilqr-closed": (2, 3 * 60.0)},
}


@dataclass
class RunRecord:
    """One stored run, reduced to what the tables show.

    ``complete``: the run ended as its spec says (success or its last allowed
    iteration); an interrupted or failed run is not complete and not counted in the
    tables.  ``damaged_files`` maps damaged file names to what is wrong with them.
    ``final_state`` is the measured last state; ``final_true_state`` the true one
    (``None`` when the rollout stored no ``true_state``).  Per finished iteration, in
    order: ``policy_search_s_per_iteration`` (seconds) and ``calibration_2sigma``, the
    fraction of (step, dimension) pairs of the true trajectory inside the predicted
    mean ± 2σ (:func:`pirem.report.calibration.within_band_fraction`; ``None`` without a
    prediction or a true state).
    """

    name: str
    path: str
    system: str
    algorithm: str
    seed: int
    success: bool
    complete: bool
    iterations: int
    real_rollouts: int
    policy_search_s: float
    final_state: list[float]
    final_cost: float
    total_cost: float
    status: str
    policy_search_s_per_iteration: list[float] = field(default_factory=list)
    final_true_state: list[float] | None = None
    calibration_2sigma: list[float | None] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    damaged_files: dict[str, str] = field(default_factory=dict)
    #: the spec's horizon in steps and its control step [s]
    horizon: int | None = None
    dt: float | None = None
    #: ``stop.success.judged_by`` of the spec: ``rollout`` (also specs without the key) or ``evaluation_mean``
    success_judged_by: str = "rollout"


def find_runs(runs_dir: Path) -> list[Path]:
    """Run folders (those holding a ``meta.mcap``) below ``runs_dir``, sorted."""
    return sorted(p.parent for p in Path(runs_dir).rglob("meta.mcap"))


def system_label(spec: dict) -> str:
    """``pendulum``; ``ball_plate_1d``/``ball_plate_2d`` for the sponge ball on the plate (the
    thesis' Bullet study of a deformable ball, tables 3.3-3.6), with the ball appended for the
    other balls (``ball_plate_1d_rigid``: the control study) and the ball and the mount on the
    robot (``ball_plate_1d_sponge_kuka``)."""
    system = spec.get("system", {})
    if system.get("kind") == "ball_plate":
        label = f"ball_plate_{system.get('dims', 2)}d"
        ball = system.get("ball", "sponge")
        if ball != "sponge" or system.get("mount", "plate") != "plate":
            label += f"_{ball}"
        if system.get("mount", "plate") != "plate":
            label += f"_{system['mount']}"
        return label
    return str(system.get("kind", "?"))


def plate_layout(system: str) -> str | None:
    """``ball_plate_1d`` or ``ball_plate_2d`` of any ball-and-plate label (every ball and
    mount: the state layout), else None."""
    match = re.match(r"ball_plate_([12])d", system)
    return f"ball_plate_{match.group(1)}d" if match else None


def _float(value) -> float:
    """A stored number; ``null`` (a NaN or inf the store could not keep) reads as NaN."""
    return float("nan") if value is None else float(value)


def _complete(spec: dict, summaries: list[dict]) -> bool:
    """Whether the loop ended by itself after the last stored iteration (runs stored before
    summaries carried ``run_complete``: success, or as many iterations as allowed)."""
    last = summaries[-1]
    if "run_complete" in last:
        return bool(last["run_complete"])
    allowed = 1 if spec.get("algorithm") == "ilqr" else int(spec.get("stop", {}).get("max_rollouts", 10))
    return bool(last.get("success")) or len(summaries) >= allowed


def read_run(run_dir: Path) -> RunRecord | None:
    """The record of one run, or ``None`` if it holds no finished iteration."""
    reader = RunReader(run_dir)
    meta = reader.metadata()
    spec = meta.get("spec", {})
    summaries = reader.summaries()
    damaged = {p.name: reason for p, reason in reader.damaged_files().items()}
    if not summaries:
        return None
    last = summaries[-1]
    truths = [read_iteration(reader, int(s["iteration"])) for s in summaries]
    per_iteration = [_float(s.get("policy_search_s", 0.0)) for s in summaries]
    return RunRecord(
        name=Path(run_dir).name, path=str(run_dir), system=system_label(spec),
        algorithm=str(spec.get("algorithm", "?")), seed=int(meta.get("run", {}).get("seed", spec.get("seed", 0))),
        success=bool(last.get("success", False)), complete=_complete(spec, summaries) and not damaged,
        iterations=len(summaries), real_rollouts=int(last.get("real_rollouts", len(summaries))),
        policy_search_s=float(sum(per_iteration)),
        final_state=[_float(v) for v in last.get("final_state", [])],
        final_cost=_float(last.get("final_cost")), total_cost=_float(last.get("total_cost")),
        status=str(last.get("status", "")), policy_search_s_per_iteration=per_iteration,
        final_true_state=final_true_state(truths[-1]), calibration_2sigma=[calibration_2sigma(t) for t in truths],
        warnings=[w for s in summaries for w in s.get("warnings", [])],
        damaged_files=damaged, horizon=spec.get("horizon"), dt=spec.get("dt"),
        success_judged_by=str(spec.get("stop", {}).get("success", {}).get("judged_by", "rollout")))


def collect(runs_dir: Path) -> list[RunRecord]:
    """The records of every run below ``runs_dir`` that holds a finished iteration."""
    return [r for r in (read_run(p) for p in find_runs(runs_dir)) if r is not None]


def _mean_std(values: list[float]) -> str:
    a = np.asarray(values, float)
    if a.size == 1:
        return f"{a[0]:.3g}"
    return f"{a.mean():.3g} ± {a.std(ddof=1):.2g}"


def _std(values) -> float:
    a = np.asarray(values, float)
    return float(a.std(ddof=1)) if a.size > 1 else float("nan")


def group_rows(records: list[RunRecord]) -> list[dict]:
    """One row per (system, algorithm) over its complete runs: counts, mean and std as
    numbers, medians, thesis values; ``unfinished`` counts the runs left out.  Robot runs
    also get the columns of :func:`pirem.report.robot.robot_csv_columns`."""
    from .robot import robot_csv_columns   # robot builds on this module

    robot = robot_csv_columns(records)
    rows = []
    for (system, algorithm), every in _groups(records).items():
        rs = [r for r in every if r.complete]
        if not rs:
            continue
        rollouts = [r.real_rollouts for r in rs]
        search = [r.policy_search_s for r in rs]
        row = {
            "system": system, "algorithm": algorithm, "runs": len(rs), "unfinished": len(every) - len(rs),
            "successes": sum(r.success for r in rs),
            "real_rollouts_mean": float(np.mean(rollouts)), "real_rollouts_std": _std(rollouts),
            "median_real_rollouts": float(np.median(rollouts)),
            "policy_search_s_mean": float(np.mean(search)), "policy_search_s_std": _std(search),
            "median_policy_search_s": float(np.median(search)),
        }
        for i, col in enumerate(zip(*[r.final_state for r in rs])):
            row[f"final_state_{i}_mean"] = float(np.mean(col))
            row[f"final_state_{i}_std"] = _std(col)
        row.update(_thesis_columns(system, algorithm))
        if plate_layout(system):
            row.update(_ball_plate_columns(system, algorithm, rs))
        row.update(robot.get((system, algorithm), {}))
        rows.append(row)
    return rows


def _column_key(label: str) -> str:
    """``"vx [cm/s]"`` -> ``"vx_cm_s"``: a display label as a CSV column name."""
    return "_".join(label.replace("[", " ").replace("]", " ").replace("/", " ").split())


def _ball_plate_columns(system: str, algorithm: str, rs: list[RunRecord]) -> dict:
    """CSV columns of the ball-and-plate tables: the true final state in display units
    (mean, std over the runs that stored one, thesis value) and, per iteration index
    ``k``, the median policy-search time and the median calibration (blank: no value)."""
    truth = [r.final_true_state for r in rs if r.final_true_state is not None]
    thesis = THESIS_FINAL.get(system, {}).get(algorithm)
    row: dict = {"final_true_runs": len(truth)}
    for j, (label, i, f) in enumerate(FINAL_STATE_COLUMNS[plate_layout(system)]):
        key = _column_key(label)
        values = [t[i] * f for t in truth]
        row[f"final_true_{key}_mean"] = float(np.mean(values)) if values else ""
        row[f"final_true_{key}_std"] = _std(values) if values else ""
        row[f"thesis_final_{key}"] = thesis[j] if thesis else ""
    for name, per_run in (("policy_search_s", [r.policy_search_s_per_iteration for r in rs]),
                          ("calibration_2sigma", [r.calibration_2sigma for r in rs])):
        for k, (median, _) in enumerate(per_iteration_medians(per_run)):
            row[f"{name}_iter{k}_median"] = "" if median is None else median
    return row


def per_iteration_medians(per_run: list[list[float | None]]) -> list[tuple[float | None, int]]:
    """Per iteration index: the median over the runs that reached it and gave a value
    (``None`` values are left out), and how many did; ``(None, 0)`` when none did."""
    out = []
    for k in range(max((len(v) for v in per_run), default=0)):
        values = [v[k] for v in per_run if k < len(v) and v[k] is not None]
        out.append((float(np.median(values)) if values else None, len(values)))
    return out


def _thesis_columns(system: str, algorithm: str) -> dict:
    if system == "pendulum" and algorithm in THESIS_PENDULUM:
        t = THESIS_PENDULUM[algorithm]
        return {"thesis_real_rollouts": t["real_rollouts"], "thesis_policy_search_s": t["policy_search_s"]}
    for dims in (1, 2):
        if system == f"ball_plate_{dims}d" and algorithm in THESIS_BALL_PLATE[dims]:
            n, s = THESIS_BALL_PLATE[dims][algorithm]
            return {"thesis_real_rollouts": n, "thesis_policy_search_s": s}
    return {"thesis_real_rollouts": "", "thesis_policy_search_s": ""}


def _finite(value):
    """``value`` with every non-finite float replaced by ``None`` (valid JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


#: How the final state is shown per system: (label, state index, factor to display units).
FINAL_STATE_COLUMNS = {
    "pendulum": [("theta [deg]", 1, 180.0 / np.pi), ("dtheta [deg/s]", 0, 180.0 / np.pi)],
    "ball_plate_1d": [("x [cm]", 0, 100.0), ("vx [cm/s]", 1, 100.0)],
    "ball_plate_2d": [("x [cm]", 0, 100.0), ("y [cm]", 1, 100.0), ("vx [cm/s]", 2, 100.0), ("vy [cm/s]", 3, 100.0)],
}
#: Thesis tables 3.2, 3.4 and 3.6 in the same columns.  Table 3.2 prints the final
#: angle as ~1.4 deg and the velocity as ~180 deg/s: the two columns are evidently
#: swapped (the pendulum ends upright, at ~180 deg, nearly at rest); shown corrected.
THESIS_FINAL = {
    "pendulum": {a: [v["dtheta_deg_s"], v["theta_deg"]] for a, v in THESIS_PENDULUM.items()},
    "ball_plate_2d": {"pilco": [3.2, -0.6, -1.3, -2.2], "pirem": [0.84, 0.9, -0.2, -0.5],
                      "pilco-ilqr": [1.2, 1.5, 1.6, -0.1], "pirem-ilqr-open": [1.0, 1.4, 0.45, 0.02],
                      "pirem-ilqr-closed": [0.76, 0.51, -0.03, -0.26]},
    "ball_plate_1d": {"pilco": [-1.28, 0.0], "pirem": [0.5, 0.3], "pilco-ilqr": [1.0, 0.8],
                      "pirem-ilqr-open": [-1.0, 0.1], "pirem-ilqr-closed": [0.4, 0.02]},
}
#: Angles shown as the equivalent angle nearest to this value (upright from either side is 180 deg).
WRAP_AROUND = {("pendulum", 1): np.pi}
THESIS_TABLES = {"pendulum": ("3.1", "3.2"), "ball_plate_2d": ("3.3", "3.4"), "ball_plate_1d": ("3.5", "3.6")}
#: Ball-and-plate systems (:func:`plate_layout`) show the true final state (``true_state``
#: extra), not the noisy measured one, and get the per-iteration tables.  The thesis text
#: captions table 3.6 like table 3.5 (rollouts and time); its columns are the final
#: velocity and position of the 1D case, the counterpart of table 3.4.


def display_value(system: str, index: int, value: float) -> float:
    """A final-state value as the report shows it: angles wrapped next to :data:`WRAP_AROUND`."""
    centre = WRAP_AROUND.get((system, index))
    if centre is None:
        return value
    return centre + float(np.angle(np.exp(1j * (value - centre))))


def _markdown(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(str, row)) + " |" for row in rows]
    return lines


def _thesis_num(v) -> str:
    return "" if v == "" else f"{v:g}"


def _horizon_note(records: list[RunRecord], system: str) -> str:
    """The horizons of a ball-and-plate system's runs beside the thesis' 100 steps."""
    spans = sorted({(r.horizon, r.dt) for r in records if r.system == system and r.horizon and r.dt})
    used = ", ".join(f"{T} steps ({T * dt:g} s at {1 / dt:g} Hz)" for T, dt in spans) or "not stored"
    return (f"Horizon: {used}. The thesis' 100 steps (2.5 s) cannot bring the ball from its start to rest "
            "at the centre with the plate level at 6 deg/s (jerk-limited reach 0.36 m; benchmarks/feasibility.py).")


def system_tables(system: str, records: list[RunRecord]) -> list[str]:
    """Markdown for one system: rollouts and policy-search time, then the final state;
    for the ball and plate also the policy-search time and the calibration per
    iteration, and the final state is the true one."""
    rows = [r for r in group_rows(records) if r["system"] == system]
    t_cost, t_final = THESIS_TABLES.get(system, ("", ""))
    title = f" (thesis table {t_cost})" if t_cost else ""
    out = [f"### {system}: real rollouts and policy-search time{title}", ""]
    from .robot import robot_ball   # robot builds on this module

    if plate_layout(system) and robot_ball(system) is None:   # the robot study starts at 0.30 m
        out += [_horizon_note(records, system), ""]
    body = []
    complete = [r for r in records if r.complete]
    for row in rows:
        rs = [r for r in complete if (r.system, r.algorithm) == (system, row["algorithm"])]
        thesis_s = row["thesis_policy_search_s"]
        ratio = "" if thesis_s == "" or row["median_policy_search_s"] == 0 else f"{thesis_s / row['median_policy_search_s']:.1f}x"
        body.append([row["algorithm"], row["runs"], row["successes"], f"{row['median_real_rollouts']:g}",
                     _mean_std([r.real_rollouts for r in rs]), _thesis_num(row["thesis_real_rollouts"]),
                     f"{row['median_policy_search_s']:.2f}", _mean_std([r.policy_search_s for r in rs]),
                     _thesis_num(thesis_s), ratio])
    out += _markdown(["algorithm", "runs", "successes", "median rollouts", "rollouts (mean ± std)", "thesis rollouts",
                      "median policy search [s]", "policy search [s] (mean ± std)", "thesis [s]", "speed-up"], body)
    groups = {a: rs for (sys_name, a), rs in _groups(complete).items() if sys_name == system}
    true_final = plate_layout(system) is not None
    if true_final:
        out += ["", f"### {system}: policy-search time per iteration [s]", "",
                "Column k: the policy search before real rollout k + 1, median over the seeds that reached it "
                "(n: only n seeds did).", ""]
        out += _per_iteration_table(groups, lambda r: r.policy_search_s_per_iteration)
    cols = FINAL_STATE_COLUMNS.get(plate_layout(system) or system)
    if cols:
        title = f" (thesis table {t_final})" if t_final else ""
        which = "true final state" if true_final else "final state"
        out += ["", f"### {system}: {which} of the last real rollout{title}", ""]
        body = []
        for algorithm, rs in groups.items():
            if true_final:
                rs = [r for r in rs if r.final_true_state is not None]
                ours = [_mean_std([r.final_true_state[i] * f for r in rs]) if rs else "" for _, i, f in cols]
                ours = [str(len(rs)), *ours]
            else:
                ours = [_mean_std([display_value(system, i, r.final_state[i]) * f for r in rs]) for _, i, f in cols]
            thesis = THESIS_FINAL.get(system, {}).get(algorithm)
            body.append([algorithm, *ours, *([f"{v:g}" for v in thesis] if thesis else [""] * len(cols))])
        header = ["algorithm", *(["runs with true state"] if true_final else []), *(c[0] for c in cols),
                  *(f"thesis {c[0]}" for c in cols)]
        out += _markdown(header, body)
    if true_final:
        out += ["", f"### {system}: calibration of the predicted mean ± 2σ per iteration", "",
                "Fraction of the (time step, state dimension) pairs of the true trajectory inside the predicted "
                "mean ± 2σ, median over seeds; –: no prediction stored (random rollout) or no true state; "
                "a deterministic prediction (zero covariance) covers nothing.", ""]
        out += _per_iteration_table(groups, lambda r: r.calibration_2sigma, "{:.2f}")
    return out + [""] + _notes([r for r in records if r.system == system], true_final)


def _per_iteration_table(groups: dict[str, list[RunRecord]], values, fmt: str = "{:.3g}") -> list[str]:
    """Markdown: one row per algorithm, one column per iteration index, the median of
    ``values(record)`` over the runs with a value; ``(n)`` when fewer runs than the
    algorithm has gave one, ``–`` when none did."""
    medians = {a: per_iteration_medians([values(r) for r in rs]) for a, rs in groups.items()}
    width = max((len(m) for m in medians.values()), default=0)
    body = []
    for algorithm, per_k in medians.items():
        runs = len(groups[algorithm])
        cells = ["–" if median is None else fmt.format(median) + ("" if n == runs else f" ({n})")
                 for median, n in per_k]
        body.append([algorithm, *cells, *[""] * (width - len(cells))])
    return _markdown(["algorithm", *map(str, range(width))], body)


def _notes(records: list[RunRecord], true_final: bool = False) -> list[str]:
    """Markdown lines on the runs the tables leave out, damaged files and warnings
    (``true_final``: also the complete runs that stored no true state)."""
    lines = []
    for r in records:
        if not r.complete:
            lines.append(f"- unfinished (not counted): {r.name}, {r.algorithm} seed {r.seed}, "
                         f"{r.iterations} finished iteration{'s' * (r.iterations != 1)}")
        elif true_final and r.final_true_state is None:
            lines.append(f"- no true state stored (left out of the final-state table, not replaced by the "
                         f"measured state): {r.name}, {r.algorithm} seed {r.seed}")
        lines += [f"- damaged file: {r.name}/{name}: {reason}" for name, reason in r.damaged_files.items()]
        lines += [f"- warning: {r.name}: {w}" for w in r.warnings]
    return lines + [""] if lines else []


def _groups(records: list[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for r in sorted(records, key=lambda r: (r.system, r.algorithm, r.seed)):
        groups.setdefault((r.system, r.algorithm), []).append(r)
    return groups


def render(records: list[RunRecord], fmt: str) -> str:
    """The report as ``md`` (thesis tables per system, then the robot study's section,
    :func:`pirem.report.robot.robot_markdown`), ``csv`` (one row per system and
    algorithm; the union of the systems' columns, blank where a system has none) or
    ``json`` (one object per run: the fields of :class:`RunRecord`)."""
    if fmt == "json":
        return json.dumps([_finite(asdict(r)) for r in records], indent=2, allow_nan=False)
    if fmt == "csv":
        rows = group_rows(records)
        buf = io.StringIO()
        if rows:
            writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for row in rows for k in row)), restval="")
            writer.writeheader()
            writer.writerows(rows)
        return buf.getvalue()
    if fmt != "md":
        raise ValueError(f"unknown format {fmt!r} (md, csv or json)")
    if not records:
        return "_no finished runs_\n"
    from .robot import robot_markdown   # robot builds on this module

    lines: list[str] = []
    for system in sorted({r.system for r in records}):
        lines += system_tables(system, records)
    lines += hold_markdown({key: [r.path for r in rs] for key, rs in _groups(records).items()})
    return "\n".join(lines + robot_markdown(records))
