"""Result tables over stored runs, beside the thesis' values (thesis tables 3.1-3.6).

Everything here is computed from what the run store holds: the resolved spec in
``meta.mcap`` and the per-iteration summaries.  Rendering to Markdown, CSV or JSON is
pure string work; the CLI decides where the text goes.
"""
from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..store import RunReader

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
    """One stored run, reduced to what the tables show."""

    name: str
    path: str
    system: str
    algorithm: str
    seed: int
    success: bool
    iterations: int
    real_rollouts: int
    policy_search_s: float
    final_state: list[float]
    final_cost: float
    total_cost: float
    status: str


def find_runs(runs_dir: Path) -> list[Path]:
    """Run folders (those holding a ``meta.mcap``) below ``runs_dir``, sorted."""
    return sorted(p.parent for p in Path(runs_dir).rglob("meta.mcap"))


def system_label(spec: dict) -> str:
    system = spec.get("system", {})
    if system.get("kind") == "ball_plate":
        return f"ball_plate_{system.get('dims', 2)}d"
    return str(system.get("kind", "?"))


def read_run(run_dir: Path) -> RunRecord | None:
    """The record of one run, or ``None`` if it holds no finished iteration."""
    reader = RunReader(run_dir)
    meta = reader.metadata()
    spec = meta.get("spec", {})
    summaries = reader.summaries()
    if not summaries:
        return None
    last = summaries[-1]
    return RunRecord(
        name=Path(run_dir).name, path=str(run_dir), system=system_label(spec),
        algorithm=str(spec.get("algorithm", "?")), seed=int(meta.get("run", {}).get("seed", spec.get("seed", 0))),
        success=bool(last.get("success", False)), iterations=len(summaries),
        real_rollouts=int(last.get("real_rollouts", len(summaries))),
        policy_search_s=float(sum(s.get("policy_search_s", 0.0) for s in summaries)),
        final_state=[float(v) if v is not None else float("nan") for v in last.get("final_state", [])],
        final_cost=float(last.get("final_cost", float("nan"))),
        total_cost=float(last.get("total_cost", float("nan"))), status=str(last.get("status", "")))


def collect(runs_dir: Path) -> list[RunRecord]:
    return [r for r in (read_run(p) for p in find_runs(runs_dir)) if r is not None]


def _mean_std(values: list[float]) -> str:
    a = np.asarray(values, float)
    if a.size == 1:
        return f"{a[0]:.3g}"
    return f"{a.mean():.3g} ± {a.std(ddof=1):.2g}"


def group_rows(records: list[RunRecord]) -> list[dict]:
    """One row per (system, algorithm): counts over seeds, mean ± std, thesis values."""
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for r in records:
        groups.setdefault((r.system, r.algorithm), []).append(r)
    rows = []
    for (system, algorithm), rs in sorted(groups.items()):
        row = {
            "system": system, "algorithm": algorithm, "runs": len(rs),
            "successes": sum(r.success for r in rs),
            "real_rollouts": _mean_std([r.real_rollouts for r in rs]),
            "median_real_rollouts": float(np.median([r.real_rollouts for r in rs])),
            "policy_search_s": _mean_std([r.policy_search_s for r in rs]),
            "median_policy_search_s": float(np.median([r.policy_search_s for r in rs])),
            "final_state": "[" + ", ".join(_mean_std(list(col)) for col in zip(*[r.final_state for r in rs])) + "]",
        }
        row.update(_thesis_columns(system, algorithm))
        rows.append(row)
    return rows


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


def render(records: list[RunRecord], fmt: str) -> str:
    """The report as ``md`` (grouped table), ``csv`` (grouped rows) or ``json`` (one object per run)."""
    if fmt == "json":
        return json.dumps([_finite(asdict(r)) for r in records], indent=2, allow_nan=False)
    rows = group_rows(records)
    if fmt == "csv":
        buf = io.StringIO()
        if rows:
            writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        return buf.getvalue()
    if fmt != "md":
        raise ValueError(f"unknown format {fmt!r} (md, csv or json)")
    if not rows:
        return "_no finished runs_\n"
    cols = ["system", "algorithm", "runs", "successes", "real_rollouts", "thesis_real_rollouts",
            "policy_search_s", "thesis_policy_search_s", "final_state"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        lines.append("| " + " | ".join(str(row[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"
