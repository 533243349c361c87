"""``pirem`` command line: thin commands that parse, call :mod:`pirem`, and print.

Exit codes: 0 done; 1 the run failed; 2 bad input (spec, path, arguments) with one
line per problem and no traceback.  Messages are never wrapped; tables fit the
terminal, or their content when the output is piped.
"""
from __future__ import annotations

import errno
import json
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer
import typer.core
import typer.main
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from cli.common import (EXIT_TERMINATED, InputError, RunContext, clock_text, err, exit_codes, out, sigterm_as_interrupt,
                        write_report)
from cli.plant import plant_app
from cli.sweep import sweep, train_in_pool


class _Argument(typer.core.TyperArgument):
    """A positional argument whose help shows its metavar (``RUN``) without Typer's type label."""

    def display_type_rich(self, ctx):
        return None


typer.main.TyperArgument = _Argument  # typer.main builds arguments by this name; no other hook exists

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="Data-efficient model-based RL: PILCO, PIREM and belief-space iLQR.")

def _version(value: bool) -> None:
    if value:
        from pirem.store.writer import pirem_version

        out.print(f"pirem {pirem_version()}")
        raise typer.Exit()


@app.callback()
def main_options(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """Data-efficient model-based RL: PILCO, PIREM and belief-space iLQR."""


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0..4], ``"1,3,5"`` -> [1, 3, 5]; at most :data:`MAX_SEEDS`, each checked by :func:`check_seeds`."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                if len(seeds) + hi - lo + 1 > MAX_SEEDS:
                    raise InputError([f"--seeds {text}: more than {MAX_SEEDS} seeds in one command"])
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise InputError([f"--seeds: expected a range like 0-4 or a list like 0,2,5 (got {text!r})"]) from None
    check_seeds("--seeds", seeds)
    return seeds


#: Most seeds one ``--seeds`` may name.
MAX_SEEDS = 10_000


def check_seeds(option: str, seeds: list[int]) -> None:
    """Seeds are whole numbers in ``[0, pirem.spec.MAX_SEED]``."""
    from pirem.spec import MAX_SEED

    bad = [s for s in seeds if not 0 <= s <= MAX_SEED]
    if bad:
        raise InputError([f"{option}: a seed is a whole number from 0 to {MAX_SEED} (got {bad[0]})"])


def _progress_bar() -> Progress:
    """The bar on a terminal, its clock ticking once a second (a 1 Hz refresh thread); off
    when stderr is not a terminal, where :class:`ProgressLines` prints plain lines instead."""
    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                    TimeElapsedColumn(), console=err, transient=False, auto_refresh=err.is_terminal,
                    refresh_per_second=1, disable=not err.is_terminal)


@dataclass
class ProgressLines:
    """One plain line per stage and per finished iteration, with the elapsed time and, after an
    iteration, an estimate of the time left for the iterations still allowed (CI logs)."""

    label: str
    start: float
    finished: int = 0

    def line(self, event: dict, now: float) -> str:
        k, total = event["iteration"], event["max_iterations"]
        elapsed = now - self.start
        text = f"[{clock_text(elapsed)}] {self.label}: iteration {k} {event['stage']}"
        if event["stage"] != "done":
            return text
        self.finished += 1
        left = total - k - 1
        if event["summary"]["success"] or left <= 0:
            return text + f" ({k + 1} iteration{'s' * (k != 0)}, run complete)"
        return text + f" ({k + 1} of at most {total}; at most {clock_text(elapsed / self.finished * left)} left)"


def _state_names(spec_data: Optional[dict], n: int) -> list[str]:
    """The system's state names from a stored spec (``x0, x1, ...`` without one)."""
    from pirem.spec import SpecError, parse_spec
    from pirem.systems import state_names

    if spec_data:
        try:
            names = state_names(parse_spec(spec_data))
            if len(names) == n:
                return names
        except SpecError:
            pass
    return [f"x{i}" for i in range(n)]


def _stored_spec(spec_data: Optional[dict]):
    """The parsed stored spec, or None (no spec, or one that no longer validates)."""
    from pirem.spec import SpecError, parse_spec

    try:
        return parse_spec(spec_data) if spec_data else None
    except SpecError:
        return None


def _state_cells(x, spec=None) -> list[str]:
    """A state's table cells; with a spec, angles wrapped to within pi of its target."""
    from pirem.report.tables import wrap_angles
    from pirem.systems import angle_dims

    if spec is not None:
        x = wrap_angles(np.asarray(x, float), spec.target, angle_dims(spec))[0]
    return [f"{v:.3f}" for v in np.asarray(x, float)]


def _table(title: str, columns: list[str]) -> Table:
    table = Table(title=title)
    for col in columns:
        table.add_column(col)
    return table


#: Horizons up to this many steps start without a word (the thesis' longest is 160).
LONG_HORIZON = 10_000


def horizon_warnings(exp) -> list[str]:
    """A warning for a horizon beyond :data:`LONG_HORIZON`: the steps of every allowed rollout
    and the time the approximate model alone needs for them, measured on 100 steps."""
    from pirem.algorithms.loop import max_iterations

    spec = exp.spec
    if spec.horizon <= LONG_HORIZON:
        return []
    steps = spec.horizon * max_iterations(exp) * (1 + spec.stop.evaluation_episodes)
    x = np.asarray(spec.start.mean, float)[None]
    u = np.zeros((1, exp.u_max.size))
    start = time.perf_counter()
    for _ in range(100):
        x = exp.model.step(x, u)
    per_step = (time.perf_counter() - start) / 100
    return [f"horizon of {spec.horizon} steps ({spec.horizon * spec.dt:g} s at dt {spec.dt:g}): up to {steps} "
            f"plant steps; the approximate model alone needs {clock_text(per_step * steps)} for them "
            f"({per_step * 1e6:.0f} µs per step), before any planning, which grows with the horizon"]


def _train_one(spec, writer, context: RunContext, live=None) -> bool:
    from pirem.algorithms import run_experiment
    from pirem.algorithms.loop import max_iterations
    from pirem.systems import state_names

    context.run_dir = writer.run_dir
    lines = None if err.is_terminal else ProgressLines(f"{spec.name} seed {spec.seed}", time.monotonic())
    with _progress_bar() as bar:
        task = bar.add_task(f"{spec.name} seed {spec.seed}", total=None)

        def built(exp) -> None:
            for line in horizon_warnings(exp):
                err.print(f"warning: {line}")
            bar.update(task, total=max_iterations(exp))

        def progress(event: dict) -> None:
            if lines is not None:
                err.print(lines.line(event, time.monotonic()))
            k = event["iteration"]
            bar.update(task, total=event["max_iterations"],
                       description=f"{spec.name} seed {spec.seed}: iteration {k} {event['stage']}")
            if live is not None:
                live.progress(event)
            if event["stage"] == "done":
                bar.update(task, completed=k + 1)
                if event["summary"]["success"]:
                    bar.update(task, total=k + 1)
            bar.refresh()

        summaries = run_experiment(spec, writer, progress, built)
    names = state_names(spec)
    evaluated = spec.stop.evaluation_episodes > 0
    table = _table(f"{spec.name} ({spec.algorithm}, seed {spec.seed})",
                   ["iteration", "rollouts", "policy search [s]", *(f"final {n}" for n in names), "final cost",
                    "status", *(["evaluation: final distance", "evaluation successes"] if evaluated else []), "success"])
    for s in summaries:
        ev = s.evaluation or {}
        cells = ([f"{_num(ev.get('final_distance_mean'))} ± {_num(ev.get('final_distance_std'))}",
                  f"{ev.get('successes', 0)}/{ev.get('episodes', 0)}"] if evaluated else [])
        table.add_row(str(s.iteration), str(s.real_rollouts), f"{s.policy_search_s:.3f}",
                      *_state_cells(s.final_state, spec),
                      f"{s.final_cost:.4g}", s.status, *cells, "yes" if s.success else "no")
    out.print(table)
    for s in summaries:
        if s.status != "ok":
            err.print(f"iteration {s.iteration}: rollout ended early ({s.status}): {s.message}")
        for w in s.warnings:
            err.print(f"warning: iteration {s.iteration}: {w}")
    out.print(f"run folder: {writer.run_dir}")
    return bool(summaries and summaries[-1].success)


@app.command()
def train(
    specs: List[Path] = typer.Argument(None, metavar="SPEC", help="Experiment YAML files.", show_default=False),
    out_dir: Path = typer.Option(Path("runs"), "--out", metavar="DIR", help="Folder for the run folders."),
    seed: Optional[int] = typer.Option(None, "--seed", metavar="N", help="Override the spec's seed."),
    seeds: Optional[str] = typer.Option(None, "--seeds", metavar="RANGE", help="Several seeds, e.g. 0-4 or 0,2,5."),
    resume: Optional[Path] = typer.Option(None, "--resume", metavar="RUN", help="Continue a stopped run folder."),
    resume_existing: bool = typer.Option(False, "--resume-existing",
                                         help="Continue an unfinished run of the same settings and seed found in "
                                              "--out instead of starting a new one."),
    strict: bool = typer.Option(False, "--strict", help="Exit 1 when a run misses its success criterion."),
    workers: Optional[int] = typer.Option(None, "--workers", metavar="N", min=1,
                                          help="Train the runs in a pool of N processes."),
    live: bool = typer.Option(False, "--live", help="Serve the run to Foxglove while it trains (docs/live.md)."),
    port: int = typer.Option(8765, "--port", metavar="PORT", help="Port of the --live server."),
    live_host: str = typer.Option("127.0.0.1", "--live-host", metavar="HOST",
                                  help="Address the --live server binds (other than 127.0.0.1: open to the network)."),
    dump_spec: bool = typer.Option(False, "--dump-spec",
                                   help="Print each run's merged, validated spec as YAML and exit without training."),
) -> None:
    """Run experiments: learn (or plan) and execute on the real plant, storing everything."""
    from cli.live import live_session
    from pirem.spec import load_spec, spec_yaml

    context = RunContext()
    with exit_codes(context), sigterm_as_interrupt(), \
            live_session(live, port, live_host, err, InputError, workers is not None) as view:
        results = []
        if resume is not None:
            if specs:
                raise InputError(["--resume takes a run folder and no spec files"])
            if dump_spec:
                raise InputError(["--dump-spec prints spec files; --resume continues a run folder"])
            if workers is not None:
                raise InputError(["--workers trains new runs in parallel; --resume continues one run"])
            results.append(_resume(resume, context, view))
        else:
            if not specs:
                raise InputError(["give at least one spec file (or --resume RUN)"])
            if seed is not None and seeds is not None:
                raise InputError(["use either --seed or --seeds, not both"])
            if workers is not None and resume_existing:
                raise InputError(["--resume-existing continues runs one at a time; leave out --workers"])
            if seed is not None:
                check_seeds("--seed", [seed])
            seed_list = parse_seeds(seeds) if seeds is not None else [seed] if seed is not None else [None]
            loaded = [load_spec(p) for p in specs]  # validate every spec before running any
            run_specs = [spec if s is None else spec.model_copy(update={"seed": s}) for spec in loaded for s in seed_list]
            if dump_spec:
                typer.echo("---\n".join(spec_yaml(run_spec) for run_spec in run_specs), nl=False)
                return
            _writable_folder("--out", out_dir)
            if workers is not None:
                results = train_in_pool(run_specs, out_dir, workers)
            else:
                for run_spec in run_specs:
                    results.append(_train_new(run_spec, out_dir, resume_existing, context, view))
        if strict and not all(results):
            raise typer.Exit(1)


def _resume(run: Path, context: RunContext, view=None) -> bool:
    """``train --resume RUN`` under the run folder's lock (a second one exits 2 naming the holder);
    ``view``: the live view (``--live``) or None."""
    from cli.live import observer_of
    from pirem.spec import parse_spec
    from pirem.store import RunReader, RunWriter
    from pirem.store.claim import run_lock

    RunReader(run)                       # a run folder, or its one-line error before anything is locked
    folder = run.resolve()
    with run_lock(folder.parent, folder.name, wait_s=0.0):
        writer = RunWriter.open(run, observer_of(view))
        spec = parse_spec(writer.spec, f"stored in {run}")
        for old, new, reason in writer.set_aside_damaged():
            err.print(f"{old.name} is {reason}: kept as {new.name}; its iteration is redone")
        return _train_one(spec, writer, context, view)


def _train_new(spec, out_dir: Path, resume_existing: bool, context: RunContext, view=None) -> bool:
    """A new run of ``spec`` in ``out_dir``; an unfinished run of the same settings and seed found
    there is named with the command that continues it (``resume_existing``: continued instead)."""
    from cli.live import observer_of
    from pirem.report.tables import unfinished_runs
    from pirem.store import RunWriter

    data = spec.model_dump(mode="json")
    found = unfinished_runs(out_dir, data)
    if found and resume_existing:
        err.print(f"continuing {found[-1]}: an unfinished run of these settings and seed {spec.seed}")
        return _resume(found[-1], context, view)
    if found:
        err.print(f"note: {found[-1]} is an unfinished run of these settings and seed {spec.seed}; continue it with: "
                  f"pirem train --resume {found[-1]} (or add --resume-existing); starting a new run")
    writer = RunWriter.create(out_dir, data, spec.seed, observer=observer_of(view))
    return _train_one(spec, writer, context, view)


@app.command()
def rollout(
    run: Path = typer.Argument(..., metavar="RUN", help="Run folder."),
    iteration: Optional[int] = typer.Option(None, "--iteration", metavar="K",
                                            help="Execute the policy of this iteration (default: the last)."),
    episodes: int = typer.Option(1, "--episodes", min=1, metavar="N", help="How many executions."),
    live: bool = typer.Option(False, "--live", help="Serve the rollouts to Foxglove while they run (docs/live.md)."),
    port: int = typer.Option(8765, "--port", metavar="PORT", help="Port of the --live server."),
    live_host: str = typer.Option("127.0.0.1", "--live-host", metavar="HOST",
                                  help="Address the --live server binds (other than 127.0.0.1: open to the network)."),
) -> None:
    """Execute a stored policy again from fresh start states and store those rollouts in the run."""
    from cli.live import live_session, observer_of
    from pirem.algorithms import rerun
    from pirem.store import RunReader
    from pirem.store.claim import run_lock

    with exit_codes(), sigterm_as_interrupt() as received, live_session(live, port, live_host, err, InputError) as view:
        RunReader(run)                   # a run folder, or its one-line error before anything is locked
        folder = run.resolve()
        with run_lock(folder.parent, folder.name, wait_s=0.0):
            result = rerun(run, iteration, episodes, None if err.is_terminal else EpisodeLines(run, episodes).episode,
                           observer=observer_of(view))
        n = len(result.episodes[0].final_state) if result.episodes else 0
        spec_data = RunReader(run).metadata().get("spec")
        names, stored = _state_names(spec_data, n), _stored_spec(spec_data)
        table = _table(f"policy of iteration {result.policy_iteration}",
                       ["episode", *(f"final {name}" for name in names), "total cost", "status", "success"])
        for e in result.episodes:
            table.add_row(str(e.episode), *_state_cells(e.final_state, stored), f"{e.total_cost:.4g}", e.status,
                          "yes" if e.success else "no")
        out.print(table)
        for e in result.episodes:
            if e.status != "ok":
                err.print(f"episode {e.episode}: rollout ended early ({e.status}): {e.message}")
        done = len(result.episodes)
        if result.interrupted:
            where = f"kept in {result.file}" if done else "nothing was stored"
            what = "terminated (SIGTERM)" if received.terminated else "interrupted"
            err.print(f"{what} after {done} of {episodes} episodes: {where}")
            raise typer.Exit(EXIT_TERMINATED if received.terminated else 1)
        out.print(f"wrote {result.file}: {done} episode{'s' * (done != 1)}, "
                  f"{sum(e.success for e in result.episodes)} met the success criterion")


@dataclass
class EpisodeLines:
    """``pirem rollout`` when stderr is not a terminal: a plain line per finished episode, at
    most one a second, with the elapsed time and an estimate of the time left."""

    run: Path
    episodes: int
    start: float = field(default_factory=time.monotonic)
    last: float = -1.0

    def episode(self, e) -> None:
        now, done = time.monotonic(), e.episode + 1
        if now - self.last < 1.0 and done < self.episodes:
            return
        self.last = now
        left = (now - self.start) / done * (self.episodes - done)
        err.print(f"[{clock_text(now - self.start)}] rollout {self.run}: {done} of {self.episodes} episodes "
                  f"(about {clock_text(left)} left)")


#: Why a folder cannot be written, by errno.
_WRITE_PROBLEMS = {errno.ENOTDIR: "a part of the path is a file, not a folder",
                   errno.EROFS: "the file system is read-only", errno.EACCES: "permission denied",
                   errno.EPERM: "permission denied", errno.ENOENT: "the path cannot be created",
                   errno.ENOSPC: "the disk is full"}


def _writable_folder(option: str, path: Path) -> None:
    """``path`` must be a folder we can write into, or one we can create (it is created now,
    before any work starts)."""
    if path.exists() and not path.is_dir():
        raise InputError([f"{option} {path}: exists and is not a folder; give a folder to write into"])
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        reason = _WRITE_PROBLEMS.get(e.errno, (e.strerror or type(e).__name__).lower())
        raise InputError([f"{option} {path}: cannot write there ({reason}); give a writable folder"]) from None


@app.command()
def replay(
    target: Path = typer.Argument(..., metavar="RUN", help="Run folder or a single .mcap file."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of tables."),
    trace: bool = typer.Option(False, "--trace", help="Also print the iLQR trace, one row per iLQR iteration."),
    gui: bool = typer.Option(False, "--gui", help="Ball and plate: play a rollout in PyBullet's window."),
    video: Optional[Path] = typer.Option(None, "--video", metavar="FILE",
                                         help="Ball and plate: render a rollout to an MP4 file."),
    frames: Optional[Path] = typer.Option(None, "--frames", metavar="DIR",
                                          help="Ball and plate: render a rollout to PNG frames in this folder."),
    iteration: Optional[int] = typer.Option(None, "--iteration", metavar="K",
                                            help="Only this iteration (default: all; rendering: the last)."),
    layout: Optional[Path] = typer.Option(None, "--layout", metavar="FILE",
                                          help="Write the Foxglove layout that fits the run to FILE (docs/live.md)."),
) -> None:
    """Show what a run holds: channels, rollouts and summaries, and on request the iLQR trace.

    For ball-and-plate runs, --gui, --video and --frames replay a stored rollout in PyBullet (offscreen with
    TinyRenderer for --video and --frames, no display needed).
    """
    from pirem.store import RunReader

    with exit_codes():
        reader = RunReader(target)
        done = reader.iterations()
        if iteration is not None and iteration not in done:
            raise InputError([f"--iteration {iteration}: {target} holds the finished iterations {done}"])
        if layout is not None:
            from cli.layout import write_run_layout

            system = write_run_layout(reader, layout, InputError)
            out.print(f"wrote {layout}: the {system} layout (in Foxglove: open the run's .mcap files, then import it)")
            return
        if frames is not None:
            _writable_folder("--frames", frames)
        if gui or video is not None or frames is not None:
            _render_replay(reader, iteration, gui, video, frames)
            return
        damaged = reader.damaged_files()
        channels = [c for c in reader.channel_summary()
                    if iteration is None or c["file"].name.startswith(f"iter_{iteration:03d}")]
        rollouts = reader.rollouts(iteration=iteration)
        traces = [m.data | {"iteration_of_run": m.iteration} for m in reader.messages("/ilqr/iteration", iteration)]
        summaries = [s for s in reader.summaries() if iteration is None or s["iteration"] == iteration]
        if as_json:
            rolls = [{"iteration": r["iteration"], "episode": r["episode"], "kind": r["kind"], "status": r["status"],
                      "steps": int(np.asarray(r["u"]).shape[0]), "final_state": np.asarray(r["x"])[-1].tolist(),
                      "total_cost": None if r["cost"] is None else float(np.nansum(r["cost"])),
                      "file": r["file"].name} for r in rollouts]
            doc = {"metadata": reader.metadata(), "channels": [{**c, "file": str(c["file"])} for c in channels],
                   "rollouts": rolls, "ilqr_trace": traces, "summaries": summaries,
                   "damaged_files": {str(p): reason for p, reason in damaged.items()}}
            sys.stdout.write(json.dumps(doc, indent=2, default=_json_default) + "\n")
            return
        table = _table(f"channels of {target}", ["file", "topic", "schema", "messages"])
        for c in channels:
            name = Path(c["file"]).name + (" (damaged)" if c["damaged"] else "")
            table.add_row(name, c["topic"], c["schema"], str(c["count"]))
        for path in damaged.keys() - {c["file"] for c in channels}:
            table.add_row(f"{path.name} (damaged)", "", "", "0")
        out.print(table)
        n = np.asarray(rollouts[0]["x"]).shape[1] if rollouts else 0
        spec_data = reader.metadata().get("spec")
        names, stored = _state_names(spec_data, n), _stored_spec(spec_data)
        table = _table("rollouts", ["iteration", "episode", "kind", "steps", *(f"final {name}" for name in names),
                                    "total cost", "status"])
        for r in rollouts:
            cost = "" if r["cost"] is None else f"{np.nansum(r['cost']):.4g}"
            table.add_row("" if r["iteration"] is None else str(r["iteration"]), str(r["episode"]), r["kind"],
                          str(np.asarray(r["u"]).shape[0]), *_state_cells(np.asarray(r["x"])[-1], stored), cost,
                          r["status"])
        out.print(table)
        if traces and trace:
            table = _table("iLQR trace", ["iteration", "iLQR iteration", "cost", "alpha", "reg", "grad norm"])
            for t in traces:
                table.add_row(str(t["iteration_of_run"]), str(t.get("iteration")), _num(t.get("cost")),
                              _num(t.get("alpha")), _num(t.get("reg")), _num(t.get("grad_norm")))
            out.print(table)
        elif traces:
            out.print(f"iLQR trace: {len(traces)} iLQR iterations stored (--trace prints them)")
        for s in summaries:
            for w in s.get("warnings", []):
                err.print(f"warning: iteration {s['iteration']}: {w}")
        for path, reason in damaged.items():
            err.print(f"damaged: {path}: {reason}; pirem train --resume redoes a damaged iteration")


def _render_replay(reader, iteration: Optional[int], gui: bool, video: Optional[Path], frames: Optional[Path]) -> None:
    """Replay one stored ball-and-plate rollout in PyBullet (window, MP4 or PNG frames)."""
    import os

    from pirem.spec import BallPlateSystem, parse_spec

    meta = reader.metadata()
    if "spec" not in meta:
        raise InputError(["--gui/--video/--frames need a run folder (its spec gives the scene geometry)"])
    spec = parse_spec(meta["spec"], "stored in the run")
    system = spec.system
    if not isinstance(system, BallPlateSystem):
        raise InputError([f"--gui/--video/--frames replay ball-and-plate runs; this run is a {system.kind} run"])
    rollouts = reader.rollouts(iteration=iteration)
    if not rollouts:
        raise InputError(["the run stores no rollout to replay"])
    rec = rollouts[-1]
    pos, tilt = rec["extras"].get("ball_position"), rec["extras"].get("tilt")
    if pos is None or tilt is None or len(pos) == 0:
        raise InputError(["the rollout has no ball_position/tilt record to replay"])
    pos, tilt = np.concatenate([pos[:1], pos]), np.concatenate([tilt[:1], tilt])  # as the stored scene: T+1 poses
    from pirem.systems.bullet import replay as rp

    geometry = (system.plate_half_extent, system.fence_height, system.ball_radius)
    arm = rp.arm_record(rec["extras"]) if system.mount == "kuka" else None
    if gui:
        if not os.environ.get("DISPLAY"):
            raise InputError(["--gui needs a display (DISPLAY is not set); use --video or --frames instead"])
        rp.show(pos, tilt, *geometry, dt=spec.dt, arm=arm)
    if frames is not None or video is not None:
        import matplotlib.image as mpimg

        images = list(rp.render_frames(pos, tilt, *geometry, arm=arm))
        if frames is not None:
            frames.mkdir(parents=True, exist_ok=True)
            for i, img in enumerate(images):
                mpimg.imsave(frames / f"frame_{i:04d}.png", img)
            out.print(f"wrote {len(images)} frames to {frames}")
        if video is not None:
            _write_video(images, video, fps=round(1.0 / spec.dt))
            out.print(f"wrote {video}")


def _write_video(images: list, path: Path, fps: int) -> None:
    """Encode RGB frames as H.264 MP4 with ffmpeg (from PATH or the imageio-ffmpeg package)."""
    import shutil
    import subprocess

    exe = shutil.which("ffmpeg")
    if exe is None:
        try:
            import imageio_ffmpeg

            exe = imageio_ffmpeg.get_ffmpeg_exe()
        except (ImportError, RuntimeError):
            raise InputError(["--video needs ffmpeg: install it or `pip install imageio-ffmpeg`"
                              " (or use --frames DIR)"]) from None
    h, w, _ = images[0].shape
    cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", str(fps),
           "-i", "-", "-pix_fmt", "yuv420p", "-vcodec", "libx264", str(path)]
    res = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(i).tobytes() for i in images), capture_output=True)
    if res.returncode != 0:
        raise RuntimeError(f"ffmpeg failed: {res.stderr.decode(errors='replace').strip()}")


def _num(v) -> str:
    return "" if v is None else f"{v:.4g}" if isinstance(v, (int, float)) else str(v)


def _json_default(o):
    if isinstance(o, (np.ndarray, np.generic)):
        return o.tolist()
    return str(o)


@app.command()
def report(
    runs_dir: Path = typer.Argument(..., metavar="RUNS", help="Folder holding run folders."),
    out_dir: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="Write the report (and figures) here."),
    fmt: str = typer.Option("md", "--format", metavar="FORMAT", help="md, csv or json."),
) -> None:
    """Thesis tables over stored runs (mean ± std over seeds, beside the thesis' values).

    One row per algorithm and settings (the row names the settings that differ); a seed trained twice counts once.
    Runs that cannot be counted (damaged or missing iteration files, unfinished, a damaged meta.mcap) are listed with
    the command that repairs them; the exit code is 2 only when no run can be counted. Angles are wrapped to the
    target. Ball-and-plate runs also get the
    policy-search time and the ± 2σ calibration per iteration, and the true (not measured) final state. With
    --out, also the fig. 3.2-style trajectory figures (predicted mean ± 2σ against the real rollout) as PNG files.
    KUKA (robot) runs also get the robot-study table and, with --out, figs. 3.7-3.10 and 3.12 where their data is
    stored.
    """
    with exit_codes():
        if fmt not in ("md", "csv", "json"):
            raise InputError([f"--format: expected md, csv or json (got {fmt!r})"])
        if runs_dir.is_file():
            raise InputError([f"{runs_dir} is a file; expected a folder holding run folders (such as runs/)"])
        if not runs_dir.is_dir():
            raise InputError([f"runs folder not found: {runs_dir} (expected a folder holding run folders)"])
        if out_dir is not None:
            _writable_folder("--out", out_dir)
        write_report(runs_dir, out_dir, fmt, require_usable=True)



app.command()(sweep)


app.add_typer(plant_app, name="plant")


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    app()
