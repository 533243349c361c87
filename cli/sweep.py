"""``pirem sweep`` and ``pirem train --workers``: many runs in parallel with a live view.

``cli.main`` registers the command defined here; the consoles and exit codes come from
:mod:`cli.common`.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Iterator, Optional

import typer
from rich.console import Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from cli.common import (EXIT_TERMINATED, InputError, Terminated, clock_text, err, exit_codes, out, sigterm_as_interrupt,
                        write_report)

#: The live view is redrawn at most this often [s] (the parent should leave the cores to the runs).
REDRAW_S = 0.5


class SweepView:
    """State of a running sweep, drawn as a live view and summarised as a table."""

    def __init__(self, title: str, names: list[str], labels: dict[str, str]):
        self.title = title
        self.labels = labels
        self.status = {n: "pending" for n in names}
        self.stage: dict[str, str] = {}
        self.results: dict[str, dict] = {}
        self.t0 = time.monotonic()
        self.completed_now = 0  # runs trained or failed in this invocation (for the estimate)
        self.notes: list[str] = []  # damaged iteration files set aside on resuming

    def reuse(self, name: str, run_dir: Path, summaries: list[dict]) -> None:
        last = summaries[-1]
        self.status[name] = "reused"
        self.results[name] = {"run_dir": str(run_dir), "success": bool(last["success"]), "iterations": len(summaries),
                              "real_rollouts": int(last["real_rollouts"]), "wall_s": 0.0, "message": ""}

    def apply(self, event: dict) -> None:
        name = event["run"]
        if self.status[name] in ("done", "reused", "failed"):
            return  # a late progress event of a run already finished
        kind = event["event"]
        if kind == "started":
            self.notes.extend(f"{name}: {line}" for line in event["set_aside"])
            self.status[name] = "running"
            self.stage[name] = "resuming" if event["resumed"] else "starting"
        elif kind == "iteration":
            self.status[name] = "running"
            self.stage[name] = f"iteration {event['iteration']}/{event['max_iterations']} {event['stage']}"
        elif kind == "finished":
            r = event["result"]
            self.status[name] = r.status
            self.results[name] = {**{k: v for k, v in asdict(r).items() if k not in ("name", "status")}, "message": ""}
            self.completed_now += r.status == "done"
        elif kind == "failed":
            self.status[name] = "failed"
            self.results[name] = {"message": event["message"], "detail": event["detail"]}
            self.completed_now += 1

    def count(self, status: str) -> int:
        return sum(s == status for s in self.status.values())

    def render(self) -> Group:
        elapsed = time.monotonic() - self.t0
        left = self.count("pending") + self.count("running")
        eta = "?" if not self.completed_now else clock_text(left * elapsed / self.completed_now)
        head = Text(f"{self.title}: done {self.count('done')}, reused {self.count('reused')}, running "
                    f"{self.count('running')}, failed {self.count('failed')}, pending {self.count('pending')}"
                    f" | elapsed {clock_text(elapsed)}, remaining ~{eta}")
        grid = Table.grid(padding=(0, 2))
        for name, status in self.status.items():
            if status == "running":
                grid.add_row(name, self.stage.get(name, ""))
        return Group(head, grid)

    def summary(self) -> Table:
        table = Table(title=self.title)
        for col in ("run", "status", "success", "iterations", "real rollouts", "wall (s)"):
            table.add_column(col, no_wrap=col == "run")
        for name, status in self.status.items():
            r = self.results.get(name, {})
            table.add_row(name, status, {True: "yes", False: "no"}.get(r.get("success"), ""),
                          str(r.get("iterations", "")), str(r.get("real_rollouts", "")),
                          f"{r['wall_s']:.1f}" if status == "done" else "")
        return table

    def failures(self) -> list[str]:
        """One line per failed run: its name and what went wrong."""
        return [f"{n} failed: {self.results[n]['message']}" for n, s in self.status.items() if s == "failed"]

    def records(self) -> list[dict]:
        return [{"run": n, "spec": self.labels[n], "status": s, **self.results.get(n, {})} for n, s in self.status.items()]


def run_with_view(view: SweepView, events: Iterator[dict]) -> None:
    """Consume executor events into ``view`` while showing it live on stderr."""

    last_draw = 0.0
    with Live(view.render(), console=err, auto_refresh=False, transient=False) as live:
        try:
            for event in events:
                view.apply(event)
                if time.monotonic() - last_draw >= REDRAW_S:
                    live.update(view.render(), refresh=True)
                    last_draw = time.monotonic()
        finally:
            events.close()
            live.update(view.render(), refresh=True)


def _executor(executor: str, address: Optional[str], workers: int):
    """The event stream factory of ``--executor`` (checked before any run starts)."""
    from pirem.sweep import executors

    if executor == "local":
        if address is not None:
            raise InputError(["--address is for --executor ray"])
        return lambda tasks: executors.run_local(tasks, workers)
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise InputError(['--executor ray needs Ray: pip install -e ".[ray]"']) from None
        return lambda tasks: executors.run_ray(tasks, address, None if address else workers)
    raise InputError([f"--executor: expected local or ray (got {executor!r})"])


def _print_outcome(view: SweepView) -> None:

    out.print(view.summary())
    for line in view.notes + view.failures():
        err.print(line, markup=False, highlight=False)


def _interrupted(signal_: KeyboardInterrupt) -> typer.Exit:
    """The message and exit code of Ctrl-C (1) or SIGTERM (143): finished work is kept."""
    what = "terminated (SIGTERM)" if isinstance(signal_, Terminated) else "interrupted"
    err.print(f"{what}: finished runs and iterations are kept; run the same command again to finish",
              highlight=False)
    return typer.Exit(EXIT_TERMINATED if isinstance(signal_, Terminated) else 1)


def sweep(
    manifest: Path = typer.Argument(..., help="sweep manifest (e.g. experiments/thesis.yaml)"),
    profile: str = typer.Option("quick", "--profile", help="profile of the manifest (quick or full)"),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="folder of the run folders and the report "
                                           "[default: runs/<manifest name>-<profile>]", show_default=False),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="parallel runs (default: the number of cores)"),
    executor: str = typer.Option("local", "--executor", help="local (process pool) or ray"),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster address (default: a local Ray instance)"),
) -> None:
    """Run every (spec, seed) of a manifest profile in parallel, then report over them.

    Each run gets the folder OUT/<spec name>-s<seed>/. Running the same command again
    reuses finished runs and resumes interrupted ones. Exit code 1 if any run failed.
    """
    from pirem.store import StoreError
    from pirem.spec import parse_spec
    from pirem.sweep import ManifestError, Task, finished, load_manifest, plan_runs, stored_run
    from pirem.sweep.task import expected_length

    with exit_codes(), sigterm_as_interrupt():
        try:
            planned = plan_runs(load_manifest(manifest), manifest.parent, profile, str(manifest))
        except ManifestError as exc:
            raise InputError(str(exc).splitlines()) from None
        out_dir = out_dir or Path("runs") / f"{manifest.stem}-{profile}"
        n_workers = workers or os.cpu_count() or 1
        start = _executor(executor, address, n_workers)
        view = SweepView(f"sweep {manifest} ({profile})", [r.name for r in planned],
                         {r.name: r.spec_path for r in planned})
        tasks, conflicts = [], []
        for run in planned:
            run_dir = out_dir / run.name
            try:
                summaries = stored_run(run_dir, run.spec)
            except StoreError as exc:
                conflicts.append(str(exc))
                continue
            if summaries is not None and finished(parse_spec(run.spec), summaries):
                view.reuse(run.name, run_dir, summaries)
            else:
                tasks.append(Task(run.name, str(out_dir), run.spec, run.seed))
        if conflicts:
            raise InputError(conflicts)
        tasks.sort(key=lambda t: expected_length(parse_spec(t.spec)), reverse=True)
        out_dir.mkdir(parents=True, exist_ok=True)
        try:
            if tasks:
                run_with_view(view, start(tasks))
        except KeyboardInterrupt as signal_:
            raise _interrupted(signal_) from None
        _print_outcome(view)
        report_dir = out_dir / "report"
        write_report(out_dir, report_dir, "md")
        (report_dir / "sweep.json").write_text(json.dumps(view.records(), indent=2) + "\n")
        out.print(f"wrote {report_dir / 'sweep.json'}", highlight=False)
        if view.count("failed"):
            raise typer.Exit(1)


def train_in_pool(run_specs: list, out_dir: Path, workers: int) -> list[bool]:
    """``pirem train --workers``: create each run folder as ``pirem train`` does, train them in the pool.

    Returns each run's success; exits 1 after all runs if any failed.
    """
    from pirem.store import RunWriter
    from pirem.sweep import Task
    from pirem.sweep.executors import run_local

    tasks = []
    for spec in run_specs:
        writer = RunWriter.create(out_dir, spec.model_dump(mode="json"), spec.seed)
        tasks.append(Task(writer.run_dir.name, str(out_dir), spec.model_dump(mode="json"), spec.seed))
    view = SweepView(f"train ({workers} workers)", [t.name for t in tasks], {t.name: t.spec["name"] for t in tasks})
    try:
        run_with_view(view, run_local(tasks, workers))
    except KeyboardInterrupt as signal_:
        raise _interrupted(signal_) from None
    _print_outcome(view)
    for t in tasks:
        out.print(f"run folder: {out_dir / t.name}", highlight=False)
    if view.count("failed"):
        raise typer.Exit(1)
    return [bool(view.results[t.name]["success"]) for t in tasks]
