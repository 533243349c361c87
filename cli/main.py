"""``pirem`` command line: thin commands that parse, call :mod:`pirem`, and print.

Exit codes (DESIGN section 7): 0 done; 1 the run failed; 2 bad input (spec, path,
arguments) with one line per problem and no traceback.
"""
from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, List, Optional

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Data-efficient model-based RL: PILCO, PIREM and belief-space iLQR.")
out = Console()
err = Console(stderr=True)


class InputError(Exception):
    """Bad user input: reported line by line, exit code 2."""

    def __init__(self, lines: list[str]):
        self.lines = lines
        super().__init__("\n".join(lines))


@contextmanager
def exit_codes() -> Iterator[None]:
    """Turn known errors into messages and exit codes, never tracebacks."""
    from pirem.spec import SpecError
    from pirem.store import StoreError

    try:
        yield
    except SpecError as e:
        err.print(f"[bold red]error:[/] invalid spec {e.source or ''}".rstrip(), highlight=False)
        for line in e.lines:
            err.print(f"  {line}", markup=False, highlight=False)
        raise typer.Exit(2)
    except (StoreError, InputError, FileNotFoundError) as e:
        for line in str(e).splitlines():
            err.print(f"error: {line}", markup=False, highlight=False)
        raise typer.Exit(2)
    except KeyboardInterrupt:
        err.print("interrupted: finished iterations are kept; continue with --resume")
        raise typer.Exit(1)
    except (typer.Exit, typer.Abort):
        raise
    except Exception as e:  # the run itself failed: say what, keep what is stored
        err.print(f"run failed: {type(e).__name__}: {e}", markup=False, highlight=False)
        err.print("finished iterations are kept in the run folder; continue with --resume", highlight=False)
        raise typer.Exit(1)


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0..4], ``"1,3,5"`` -> [1, 3, 5]."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise InputError([f"--seeds: expected a range like 0-4 or a list like 0,2,5 (got {text!r})"]) from None
    return seeds


def _progress_bar() -> Progress:
    # redrawn on progress events only: a refresh thread would steal CPU from policy search
    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                    TimeElapsedColumn(), console=err, transient=False, auto_refresh=False)


def _fmt_state(x: list[float]) -> str:
    return "[" + ", ".join(f"{v:.3f}" for v in x) + "]"


def _train_one(spec, writer) -> bool:
    from pirem.algorithms import build_experiment, train
    from pirem.algorithms.build import scene_function

    exp = build_experiment(spec)
    try:
        with _progress_bar() as bar:
            task = bar.add_task(f"{spec.name} seed {spec.seed}", total=spec.stop.max_rollouts if exp.algorithm.learns else 1)

            def progress(event: dict) -> None:
                k = event["iteration"]
                bar.update(task, total=event["max_iterations"],
                           description=f"{spec.name} seed {spec.seed}: iteration {k} {event['stage']}")
                if event["stage"] == "done":
                    bar.update(task, completed=k + 1)
                    if event["summary"]["success"]:
                        bar.update(task, total=k + 1)
                bar.refresh()

            summaries = train(exp, writer, progress, scene_function(spec))
    finally:
        exp.plant.close()
    table = Table(title=f"{spec.name} ({spec.algorithm}, seed {spec.seed})")
    for col in ("iteration", "rollouts", "policy search [s]", "final state", "final cost", "status", "success"):
        table.add_column(col)
    for s in summaries:
        table.add_row(str(s.iteration), str(s.real_rollouts), f"{s.policy_search_s:.3f}", _fmt_state(s.final_state),
                      f"{s.final_cost:.4g}", s.status, "yes" if s.success else "no")
    out.print(table)
    for s in summaries:
        if s.status != "ok":
            err.print(f"iteration {s.iteration}: rollout ended early ({s.status}): {s.message}", markup=False,
                      highlight=False)
    out.print(f"run folder: {writer.run_dir}", highlight=False)
    return bool(summaries and summaries[-1].success)


@app.command()
def train(
    specs: List[Path] = typer.Argument(None, help="experiment YAML files", show_default=False),
    out_dir: Path = typer.Option(Path("runs"), "--out", help="folder for run folders"),
    seed: Optional[int] = typer.Option(None, "--seed", help="override the spec's seed"),
    seeds: Optional[str] = typer.Option(None, "--seeds", help="several seeds, e.g. 0-4 or 0,2,5"),
    resume: Optional[Path] = typer.Option(None, "--resume", help="continue a stopped run folder"),
    strict: bool = typer.Option(False, "--strict", help="exit 1 when a run misses its success criterion"),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="train the runs in a pool of N processes"),
) -> None:
    """Run experiments: learn (or plan) and execute on the real plant, storing everything."""
    from pirem.spec import load_spec, parse_spec
    from pirem.store import RunWriter

    with exit_codes():
        results = []
        if resume is not None:
            if specs:
                raise InputError(["--resume takes a run folder and no spec files"])
            if workers is not None:
                raise InputError(["--workers trains new runs in parallel; --resume continues one run"])
            writer = RunWriter.open(resume)
            spec = parse_spec(writer.spec, f"stored in {resume}")
            results.append(_train_one(spec, writer))
        else:
            if not specs:
                raise InputError(["give at least one spec file (or --resume RUN)"])
            if seed is not None and seeds is not None:
                raise InputError(["use either --seed or --seeds, not both"])
            seed_list = parse_seeds(seeds) if seeds is not None else [seed] if seed is not None else [None]
            loaded = [load_spec(p) for p in specs]  # validate every spec before running any
            run_specs = [spec if s is None else spec.model_copy(update={"seed": s}) for spec in loaded for s in seed_list]
            if workers is not None:
                from cli.sweep import train_in_pool

                results = train_in_pool(run_specs, out_dir, workers)
            else:
                for run_spec in run_specs:
                    writer = RunWriter.create(out_dir, run_spec.model_dump(mode="json"), run_spec.seed)
                    results.append(_train_one(run_spec, writer))
        if strict and not all(results):
            raise typer.Exit(1)


@app.command()
def rollout(
    run: Path = typer.Argument(..., help="run folder"),
    iteration: Optional[int] = typer.Option(None, "--iteration", help="policy of this iteration (default: last)"),
    episodes: int = typer.Option(1, "--episodes", min=1, help="how many executions"),
) -> None:
    """Execute a stored policy again from fresh start states and store those rollouts."""
    from pirem.algorithms import build_experiment
    from pirem.algorithms.build import scene_function
    from pirem.algorithms.loop import execute, policy_from_message, rollout_cost
    from pirem.spec import parse_spec
    from pirem.store import RunReader, RunWriter

    with exit_codes():
        writer = RunWriter.open(run)
        spec = parse_spec(writer.spec, f"stored in {run}")
        reader = RunReader(run)
        done = reader.iterations()
        if not done:
            raise InputError([f"{run} holds no finished iteration"])
        k = done[-1] if iteration is None else iteration
        if k not in done:
            raise InputError([f"--iteration {k}: the run holds iterations {done}"])
        policies = [m.data for m in reader.messages("/policy", iteration=k)]
        policy = policy_from_message(policies[-1])
        exp = build_experiment(spec)
        scene_of = scene_function(spec)
        table = Table(title=f"policy of iteration {k}")
        for col in ("episode", "final state", "total cost", "status"):
            table.add_column(col)
        try:
            with writer.extra_rollouts() as it:
                base = np.random.SeedSequence([spec.seed, 1_000_000 + len(list(Path(run).glob("rollouts_*.mcap")))])
                for j, child in enumerate(base.spawn(episodes)):
                    r = execute(exp, policy, np.random.default_rng(child))
                    costs = rollout_cost(exp, r)
                    it.write_rollout(r, kind="eval", episode=j, cost=costs, scene=scene_of(r) if scene_of else None,
                                     policy_iteration=k)
                    table.add_row(str(j), _fmt_state(r.x[-1].tolist()), f"{costs.sum():.4g}", r.status)
        finally:
            exp.plant.close()
        out.print(table)


@app.command()
def replay(
    target: Path = typer.Argument(..., help="run folder or a single .mcap file"),
    as_json: bool = typer.Option(False, "--json", help="print JSON instead of tables"),
    gui: bool = typer.Option(False, "--gui", help="ball and plate: play a rollout in PyBullet's window"),
    video: Optional[Path] = typer.Option(None, "--video", help="ball and plate: render a rollout to an MP4 file"),
    frames: Optional[Path] = typer.Option(None, "--frames", help="ball and plate: render a rollout to PNG frames here"),
    iteration: Optional[int] = typer.Option(None, "--iteration", help="rollout of this iteration (default: last)"),
) -> None:
    """Show what a run holds: channels, rollouts, the iLQR trace, step by step.

    For ball-and-plate runs, --gui, --video and --frames replay a stored rollout in
    PyBullet (offscreen with TinyRenderer for --video/--frames, no display needed).
    """
    from pirem.store import RunReader

    with exit_codes():
        reader = RunReader(target)
        if gui or video is not None or frames is not None:
            _render_replay(reader, iteration, gui, video, frames)
            return
        channels = reader.channel_summary()
        rollouts = reader.rollouts()
        traces = [m.data | {"iteration_of_run": m.iteration} for m in reader.messages("/ilqr/iteration")]
        summaries = reader.summaries()
        if as_json:
            rolls = [{"iteration": r["iteration"], "episode": r["episode"], "kind": r["kind"], "status": r["status"],
                      "steps": int(np.asarray(r["u"]).shape[0]), "final_state": np.asarray(r["x"])[-1].tolist(),
                      "total_cost": None if r["cost"] is None else float(np.nansum(r["cost"]))} for r in rollouts]
            doc = {"metadata": reader.metadata(), "channels": [{**c, "file": str(c["file"])} for c in channels],
                   "rollouts": rolls, "ilqr_trace": traces, "summaries": summaries}
            sys.stdout.write(json.dumps(doc, indent=2, default=_json_default) + "\n")
            return
        table = Table(title=f"channels of {target}")
        for col in ("file", "topic", "schema", "messages"):
            table.add_column(col)
        for c in channels:
            table.add_row(Path(c["file"]).name, c["topic"], c["schema"], str(c["count"]))
        out.print(table)
        table = Table(title="rollouts")
        for col in ("iteration", "episode", "kind", "steps", "final state", "total cost", "status"):
            table.add_column(col)
        for r in rollouts:
            cost = "" if r["cost"] is None else f"{np.nansum(r['cost']):.4g}"
            table.add_row(str(r["iteration"]), str(r["episode"]), r["kind"], str(np.asarray(r["u"]).shape[0]),
                          _fmt_state(np.asarray(r["x"])[-1].tolist()), cost, r["status"])
        out.print(table)
        if traces:
            table = Table(title="iLQR trace")
            for col in ("iteration", "cost", "alpha", "reg", "grad norm"):
                table.add_column(col)
            for t in traces:
                table.add_row(str(t.get("iteration")), _num(t.get("cost")), _num(t.get("alpha")),
                              _num(t.get("reg")), _num(t.get("grad_norm")))
            out.print(table)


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
    rollouts = [r for r in reader.rollouts() if iteration is None or r["iteration"] == iteration]
    if not rollouts:
        raise InputError([f"no rollout stored for iteration {iteration}"])
    rec = rollouts[-1]
    pos, tilt = rec["extras"].get("ball_position"), rec["extras"].get("tilt")
    if pos is None or tilt is None or len(pos) == 0:
        raise InputError(["the rollout has no ball_position/tilt record to replay"])
    pos, tilt = np.concatenate([pos[:1], pos]), np.concatenate([tilt[:1], tilt])  # as the stored scene: T+1 poses
    from pirem.systems.bullet import replay as rp

    geometry = (system.plate_half_extent, system.fence_height, system.ball_radius)
    if gui:
        if not os.environ.get("DISPLAY"):
            raise InputError(["--gui needs a display (DISPLAY is not set); use --video or --frames instead"])
        rp.show(pos, tilt, *geometry, dt=spec.dt)
    if frames is not None or video is not None:
        import matplotlib.image as mpimg

        images = list(rp.render_frames(pos, tilt, *geometry))
        if frames is not None:
            frames.mkdir(parents=True, exist_ok=True)
            for i, img in enumerate(images):
                mpimg.imsave(frames / f"frame_{i:04d}.png", img)
            out.print(f"wrote {len(images)} frames to {frames}", highlight=False)
        if video is not None:
            _write_video(images, video, fps=round(1.0 / spec.dt))
            out.print(f"wrote {video}", highlight=False)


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
    runs_dir: Path = typer.Argument(..., help="folder holding run folders"),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="write the report (and figures) here"),
    fmt: str = typer.Option("md", "--format", help="md, csv or json"),
) -> None:
    """Thesis tables over stored runs (mean ± std over seeds, beside the thesis' values).

    With --out, also the fig. 3.2-style trajectory figures (predicted mean ± 2σ against
    the real rollout) as PNG files.
    """
    from pirem.report.figures import write_figures
    from pirem.report.tables import collect, render

    with exit_codes():
        if fmt not in ("md", "csv", "json"):
            raise InputError([f"--format: expected md, csv or json (got {fmt!r})"])
        if not runs_dir.is_dir():
            raise InputError([f"runs folder not found: {runs_dir}"])
        records = collect(runs_dir)
        text = render(records, fmt)
        if out_dir is None:
            sys.stdout.write(text)
            return
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / f"report.{fmt}"
        path.write_text(text)
        out.print(f"wrote {path}", highlight=False)
        for fig in write_figures(records, out_dir) if records else []:
            out.print(f"wrote {fig}", highlight=False)


from cli.sweep import sweep  # noqa: E402  (cli.sweep imports cli.main lazily)

app.command()(sweep)


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    app()
