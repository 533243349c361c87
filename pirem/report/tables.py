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

from ..registry import learns, report_label, report_rank, thesis_values
from ..spec import SpecError, flat_settings, parse_spec, settings_hash, settings_of
from ..store import RunReader, StoreError
from ..store.reader import ITER_RE, META_FILE, TMP_SUFFIX, has_unfinished_meta, iter_file_name
from ..systems import angle_dims
from .calibration import calibration_2sigma, final_true_state, read_iteration
from .hold import hold_markdown
from .records import RunRecord, _float, _markdown, _mean_std, per_iteration_medians, robot_ball  # noqa: F401
from .robot import robot_csv_columns, robot_markdown

@dataclass
class UnreadableRun:
    """A run folder whose metadata cannot be read: where, why, and how to recover."""

    path: str
    reason: str
    repair: str = ""


@dataclass
class Collection:
    """What :func:`collect_runs` found: the records of the readable runs (counted or not) and the
    unreadable run folders."""

    records: list[RunRecord]
    unreadable: list[UnreadableRun] = field(default_factory=list)

    def not_counted(self) -> list[tuple[str, str, str]]:
        """``(path, reason, repair command)`` of every run the tables leave out."""
        return ([(r.path, r.not_counted, r.repair) for r in self.records if r.not_counted]
                + [(u.path, u.reason, u.repair) for u in self.unreadable])


def find_runs(runs_dir: Path) -> list[Path]:
    """Run folders below ``runs_dir``, sorted: those holding a ``meta.mcap``, or only an
    unfinished ``meta.mcap.tmp``."""
    return sorted({p.parent for pattern in (META_FILE, META_FILE + TMP_SUFFIX) for p in Path(runs_dir).rglob(pattern)})


def wrap_angles(x, target, dims) -> tuple[list[float], list[float]]:
    """``x`` with the angles ``dims`` wrapped to within pi of ``target``, and their distances to
    the target on the circle (the success test's angle error, :func:`pirem.algorithms.loop.is_success`)."""
    wrapped = [float(v) for v in x]
    distance = []
    for d in dims:
        if d < len(wrapped) and d < len(target) and np.isfinite(wrapped[d]):
            error = float(np.angle(np.exp(1j * (wrapped[d] - target[d]))))
            wrapped[d] = float(target[d]) + error
            distance.append(abs(error))
        else:
            distance.append(float("nan"))
    return wrapped, distance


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


def _complete(spec: dict, summaries: list[dict]) -> bool:
    """Whether the loop ended by itself after the last stored iteration (runs stored before
    summaries carried ``run_complete``: success, or as many iterations as allowed)."""
    last = summaries[-1]
    if "run_complete" in last:
        return bool(last["run_complete"])
    allowed = int(spec.get("stop", {}).get("max_rollouts", 10)) if learns(str(spec.get("algorithm"))) else 1
    return bool(last.get("success")) or len(summaries) >= allowed


def _settings(spec: dict) -> tuple[str, dict, list[int]]:
    """Settings hash, flat settings (no seed) and angle indices of a stored spec, validated by
    today's :mod:`pirem.spec` (a spec that no longer validates: its stored keys as they are)."""
    try:
        parsed = parse_spec(spec)
    except SpecError:
        flat = flat_settings({k: v for k, v in spec.items() if k != "seed"})
        return settings_hash(flat), flat, []
    flat = flat_settings(settings_of(parsed))
    return settings_hash(flat), flat, list(angle_dims(parsed))


def _missing_iterations(summaries: list[dict], damaged: set[int]) -> list[int]:
    """Iteration indices below the last stored one with neither an intact nor a damaged file."""
    stored = {int(s["iteration"]) for s in summaries}
    return sorted(set(range(max(stored) + 1)) - stored - damaged)


def read_run(run_dir: Path) -> RunRecord | None:
    """The record of one run, or ``None`` if it holds no finished iteration.  Runs with a
    damaged or missing iteration file, or that are unfinished, get ``not_counted``."""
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
    final_state = [_float(v) for v in last.get("final_state", [])]
    digest, _, angles = _settings(spec)
    wrapped, distance = wrap_angles(final_state, spec.get("target", []), angles)
    damaged_iterations = {int(m.group(1)) for name in damaged if (m := ITER_RE.match(name))}
    missing = _missing_iterations(summaries, damaged_iterations)
    complete = _complete(spec, summaries) and not damaged_iterations and not missing
    resume = f"pirem train --resume {run_dir}"
    if damaged_iterations:
        names = ", ".join(n for n in damaged if ITER_RE.match(n))
        not_counted, repair = f"damaged file {names}", resume
    elif missing:
        not_counted = f"missing iteration {', '.join(map(str, missing))} ({', '.join(map(iter_file_name, missing))})"
        repair = ""
    elif not _complete(spec, summaries):
        not_counted = f"unfinished: {len(summaries)} finished iteration{'s' * (len(summaries) != 1)}"
        repair = resume
    else:
        not_counted, repair = "", ""
    return RunRecord(
        name=Path(run_dir).name, path=str(run_dir), system=system_label(spec),
        algorithm=str(spec.get("algorithm", "?")), seed=int(meta.get("run", {}).get("seed", spec.get("seed", 0))),
        success=bool(last.get("success", False)), complete=complete,
        iterations=len(summaries), real_rollouts=int(last.get("real_rollouts", len(summaries))),
        policy_search_s=float(sum(per_iteration)),
        final_state=final_state,
        final_cost=_float(last.get("final_cost")), total_cost=_float(last.get("total_cost")),
        status=str(last.get("status", "")), policy_search_s_per_iteration=per_iteration,
        final_true_state=final_true_state(truths[-1]), calibration_2sigma=[calibration_2sigma(t) for t in truths],
        warnings=[w for s in summaries for w in s.get("warnings", [])],
        damaged_files=damaged, horizon=spec.get("horizon"), dt=spec.get("dt"),
        success_judged_by=str(spec.get("stop", {}).get("success", {}).get("judged_by", "rollout")),
        angle_dims=angles, final_state_wrapped=wrapped, final_angle_distance=distance,
        settings_hash=digest, created=str(meta.get("run", {}).get("created", "")),
        not_counted=not_counted, repair=repair)


def _read_or_unreadable(run_dir: Path) -> RunRecord | UnreadableRun:
    """:func:`read_run`, or what keeps the run from being read."""
    if has_unfinished_meta(run_dir):
        return UnreadableRun(str(run_dir), f"{META_FILE} was never finished (only {META_FILE}{TMP_SUFFIX})",
                             f"delete {run_dir} and train the run anew")
    try:
        record = read_run(run_dir)
    except StoreError as e:
        return UnreadableRun(str(run_dir), str(e).replace(f"{run_dir}/", "").replace(str(run_dir), "the run"))
    if record is None:
        damaged = [p.name for p in RunReader(run_dir).damaged_files() if ITER_RE.match(p.name)]
        reason = f"damaged file {', '.join(damaged)}" if damaged else "no finished iteration"
        return UnreadableRun(str(run_dir), reason, f"pirem train --resume {run_dir}")
    return record


def _label_variants(records: list[RunRecord], settings: dict[str, dict]) -> None:
    """Set ``variant`` where one system and algorithm has runs of several settings: the keys
    whose values differ between them, with this run's values."""
    by_algorithm: dict[tuple[str, str], set[str]] = {}
    for r in records:
        by_algorithm.setdefault((r.system, r.algorithm), set()).add(r.settings_hash)
    for r in records:
        hashes = sorted(by_algorithm[(r.system, r.algorithm)])
        if len(hashes) < 2:
            continue
        keys = sorted({k for h in hashes for k in settings[h]})
        differ = [k for k in keys if len({json.dumps(settings[h].get(k), sort_keys=True) for h in hashes}) > 1]
        mine = settings[r.settings_hash]
        r.variant = ", ".join(f"{k}={json.dumps(mine[k]) if k in mine else 'unset'}" for k in differ)


def _count_seeds_once(records: list[RunRecord]) -> None:
    """Among the counted runs of one settings hash and seed, count the newest only."""
    seen: dict[tuple[str, int], RunRecord] = {}
    for r in sorted((r for r in records if not r.not_counted), key=lambda r: (r.created, r.name), reverse=True):
        newer = seen.setdefault((r.settings_hash, r.seed), r)
        if newer is not r:
            r.not_counted = f"same settings and seed {r.seed} as {newer.name}: counted once (the newer)"


def collect_runs(runs_dir: Path) -> Collection:
    """Every run folder below ``runs_dir``: the records of the readable ones (rows grouped by
    settings, a seed counted once per settings) and the unreadable ones with the reason."""
    records, unreadable, settings = [], [], {}
    for path in find_runs(runs_dir):
        found = _read_or_unreadable(path)
        if isinstance(found, UnreadableRun):
            unreadable.append(found)
            continue
        records.append(found)
        digest, flat, _ = _settings(RunReader(path).metadata().get("spec", {}))
        settings[digest] = flat
    _label_variants(records, settings)
    _count_seeds_once(records)
    return Collection(records, unreadable)


def unfinished_runs(runs_dir: Path, spec: dict) -> list[Path]:
    """The run folders directly in ``runs_dir`` that hold an unfinished run (no finished
    iteration, or not ended by itself) of ``spec``'s settings and seed, oldest first;
    unreadable folders are left to :func:`collect_runs`."""
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        return []
    digest = _settings(spec)[0]
    found = []
    for path in sorted(p for p in runs_dir.iterdir() if (p / META_FILE).is_file()):
        try:
            reader = RunReader(path)
            meta = reader.metadata()
            if meta.get("run", {}).get("seed") != spec.get("seed") or _settings(meta.get("spec", {}))[0] != digest:
                continue
            summaries = reader.summaries()
        except StoreError:
            continue
        if not summaries or not _complete(meta["spec"], summaries):
            found.append((str(meta["run"].get("created", "")), path))
    return [path for _, path in sorted(found)]


def collect(runs_dir: Path) -> list[RunRecord]:
    """The records of every readable run below ``runs_dir`` that holds a finished iteration."""
    return collect_runs(runs_dir).records


def _std(values) -> float:
    a = np.asarray(values, float)
    return float(a.std(ddof=1)) if a.size > 1 else float("nan")


def group_rows(records: list[RunRecord]) -> list[dict]:
    """One row per system, algorithm and settings (:func:`pirem.spec.settings_hash`) over its
    counted runs: counts, mean and std as numbers, medians, thesis values, angles wrapped to
    the target and their distance to it; ``unfinished`` counts the runs left out, ``variant``
    names the settings that set the row apart (the robot study's columns are added by
    :func:`csv_rows`)."""
    rows = []
    for (system, algorithm, _), every in _groups(records).items():
        rs = [r for r in every if not r.not_counted]
        if not rs:
            continue
        rollouts = [r.real_rollouts for r in rs]
        search = [r.policy_search_s for r in rs]
        row = {
            "system": system, "algorithm": algorithm, "variant": rs[0].variant, "settings_hash": rs[0].settings_hash,
            "runs": len(rs), "unfinished": len(every) - len(rs),
            "successes": sum(r.success for r in rs),
            "real_rollouts_mean": float(np.mean(rollouts)), "real_rollouts_std": _std(rollouts),
            "median_real_rollouts": float(np.median(rollouts)),
            "policy_search_s_mean": float(np.mean(search)), "policy_search_s_std": _std(search),
            "median_policy_search_s": float(np.median(search)),
        }
        for i, col in enumerate(zip(*[r.final_state_wrapped for r in rs])):
            row[f"final_state_{i}_mean"] = float(np.mean(col))
            row[f"final_state_{i}_std"] = _std(col)
        for j, d in enumerate(rs[0].angle_dims):
            distances = [r.final_angle_distance[j] for r in rs]
            row[f"final_state_{d}_distance_to_target_mean"] = float(np.mean(distances))
            row[f"final_state_{d}_distance_to_target_std"] = _std(distances)
        row.update(_thesis_columns(system, algorithm))
        if plate_layout(system):
            row.update(_ball_plate_columns(system, algorithm, rs))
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
    thesis = _thesis_final(system, algorithm)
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



def _thesis_columns(system: str, algorithm: str) -> dict:
    """The thesis' real rollouts and policy-search time [s] (tables 3.1, 3.3, 3.5; blank: none)."""
    t = thesis_values(algorithm, system)
    if t is None:
        return {"thesis_real_rollouts": "", "thesis_policy_search_s": ""}
    return {"thesis_real_rollouts": t.real_rollouts, "thesis_policy_search_s": t.policy_search_s}


def _thesis_final(system: str, algorithm: str) -> tuple[float, ...] | None:
    """The thesis' final state in :data:`FINAL_STATE_COLUMNS` (tables 3.2, 3.4, 3.6), or None."""
    t = thesis_values(algorithm, system)
    return t.final if t is not None else None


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
#: The thesis' final states are the registry's (:attr:`pirem.registry.ThesisValues.final`), in these columns.
THESIS_TABLES = {"pendulum": ("3.1", "3.2"), "ball_plate_2d": ("3.3", "3.4"), "ball_plate_1d": ("3.5", "3.6")}
#: Ball-and-plate systems (:func:`plate_layout`) show the true final state (``true_state``
#: extra), not the noisy measured one, and get the per-iteration tables.  The thesis text
#: captions table 3.6 like table 3.5 (rollouts and time); its columns are the final
#: velocity and position of the 1D case, the counterpart of table 3.4.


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
    if plate_layout(system) and robot_ball(system) is None:   # the robot study starts at 0.30 m
        out += [_horizon_note(records, system), ""]
    body = []
    counted = [r for r in records if not r.not_counted]
    for row in rows:
        rs = [r for r in counted if (r.system, r.algorithm, r.settings_hash) == (system, row["algorithm"],
                                                                                 row["settings_hash"])]
        thesis_s = row["thesis_policy_search_s"]
        ratio = "" if thesis_s == "" or row["median_policy_search_s"] == 0 else f"{thesis_s / row['median_policy_search_s']:.1f}x"
        body.append([_label(row["algorithm"], row["variant"]), row["runs"], row["successes"],
                     f"{row['median_real_rollouts']:g}",
                     _mean_std([r.real_rollouts for r in rs]), _thesis_num(row["thesis_real_rollouts"]),
                     f"{row['median_policy_search_s']:.2f}", _mean_std([r.policy_search_s for r in rs]),
                     _thesis_num(thesis_s), ratio])
    out += _markdown(["algorithm", "runs", "successes", "median rollouts", "rollouts (mean ± std)", "thesis rollouts",
                      "median policy search [s]", "policy search [s] (mean ± std)", "thesis [s]", "speed-up"], body)
    groups = {_label(a, rs[0].variant): rs for (sys_name, a, _), rs in _groups(counted).items() if sys_name == system}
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
        angles = [(label, i, f) for label, i, f in cols if not true_final and i in _angle_dims(records, system)]
        for label, rs in groups.items():
            if true_final:
                rs = [r for r in rs if r.final_true_state is not None]
                ours = [_mean_std([r.final_true_state[i] * f for r in rs]) if rs else "" for _, i, f in cols]
                ours = [str(len(rs)), *ours]
            else:
                ours = [_mean_std([r.final_state_wrapped[i] * f for r in rs]) for _, i, f in cols]
                ours += [_mean_std([r.final_angle_distance[r.angle_dims.index(i)] * f for r in rs])
                         for _, i, f in angles]
            thesis = _thesis_final(system, rs[0].algorithm if rs else label)
            body.append([label, *ours, *([f"{v:g}" for v in thesis] if thesis else [""] * len(cols))])
        header = ["algorithm", *(["runs with true state"] if true_final else []), *(c[0] for c in cols),
                  *(f"distance to target of {c[0]}" for c in angles), *(f"thesis {c[0]}" for c in cols)]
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
    """Markdown lines on damaged files and warnings (``true_final``: also the counted runs
    that stored no true state); the runs left out are listed by :func:`not_counted_lines`."""
    lines = []
    for r in records:
        if true_final and not r.not_counted and r.final_true_state is None:
            lines.append(f"- no true state stored (left out of the final-state table, not replaced by the "
                         f"measured state): {r.name}, {r.algorithm} seed {r.seed}")
        lines += [f"- damaged file: {r.name}/{name}: {reason}" for name, reason in r.damaged_files.items()]
        lines += [f"- warning: {r.name}: {w}" for w in r.warnings]
    return lines + [""] if lines else []


def _groups(records: list[RunRecord]) -> dict[tuple[str, str, str], list[RunRecord]]:
    """Records by system, algorithm and settings hash."""
    groups: dict[tuple[str, str, str], list[RunRecord]] = {}
    for r in sorted(records, key=lambda r: (r.system, report_rank(r.algorithm), r.algorithm, r.variant, r.seed)):
        groups.setdefault((r.system, r.algorithm, r.settings_hash), []).append(r)
    return groups


def _label(algorithm: str, variant: str) -> str:
    """A row's name: the algorithm's report label (:func:`pirem.registry.report_label`), with the
    settings that set it apart."""
    name = report_label(algorithm)
    return f"{name} ({variant})" if variant else name


def _angle_dims(records: list[RunRecord], system: str) -> set[int]:
    return {d for r in records if r.system == system for d in r.angle_dims}


def not_counted_lines(collection: Collection) -> list[str]:
    """One line per run the tables leave out: its folder, why, and the command that repairs it."""
    return [f"{path}: {reason}" + (f"; repair: {repair}" if repair else "")
            for path, reason, repair in collection.not_counted()]


def csv_rows(records: list[RunRecord]) -> list[dict]:
    """:func:`group_rows` with the robot study's columns
    (:func:`pirem.report.robot.robot_csv_columns`) on the robot runs' rows."""
    robot = robot_csv_columns(records)
    return [{**row, **robot.get((row["system"], row["algorithm"], row["settings_hash"]), {})}
            for row in group_rows(records)]


def render(records: list[RunRecord], fmt: str, not_counted: list[str] | None = None) -> str:
    """The report as ``md`` (thesis tables per system, then the robot study's section,
    :func:`pirem.report.robot.robot_markdown`, then ``not_counted``: the runs left out,
    :func:`not_counted_lines`), ``csv`` (one row per system, algorithm and settings; the union
    of the systems' columns, blank where a system has none) or ``json`` (one object per run:
    the fields of :class:`RunRecord`)."""
    if fmt == "json":
        return json.dumps([_finite(asdict(r)) for r in records], indent=2, allow_nan=False)
    if fmt == "csv":
        rows = csv_rows(records)
        buf = io.StringIO()
        if rows:
            writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for row in rows for k in row)), restval="")
            writer.writeheader()
            writer.writerows(rows)
        return buf.getvalue()
    if fmt != "md":
        raise ValueError(f"unknown format {fmt!r} (md, csv or json)")
    left_out = ["", "### Runs not counted", "", *(f"- {line}" for line in not_counted), ""] if not_counted else []
    if not records:
        return "\n".join(["_no finished runs_", *left_out]) + "\n"
    lines: list[str] = []
    for system in sorted({r.system for r in records}):
        lines += system_tables(system, records)
    counted = {(system, algorithm, _label(algorithm, rs[0].variant)): [r.path for r in rs if not r.not_counted]
               for (system, algorithm, _), rs in _groups(records).items()}
    lines += hold_markdown(counted)
    return "\n".join(lines + robot_markdown(records) + left_out)
