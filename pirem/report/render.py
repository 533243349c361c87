"""The report of a set of runs in one format: the thesis tables (:mod:`pirem.report.tables`), the
evaluation episodes' hold counts (:mod:`pirem.report.hold`) and the robot study
(:mod:`pirem.report.robot`), as markdown, CSV or JSON."""
from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict

from .hold import hold_markdown
from .robot import robot_csv_columns, robot_markdown
from .tables import RunRecord, _finite, _groups, _label, group_rows, system_tables


def csv_rows(records: list[RunRecord]) -> list[dict]:
    """:func:`pirem.report.tables.group_rows` with the robot study's columns
    (:func:`pirem.report.robot.robot_csv_columns`) on the robot runs' rows."""
    robot = robot_csv_columns(records)
    return [{**row, **robot.get((row["system"], row["algorithm"]), {})} for row in group_rows(records)]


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
