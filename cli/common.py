"""What every command shares: the consoles, the exit codes and their messages, SIGTERM handled
like Ctrl-C, and the report writer (``pirem report`` and ``pirem sweep``)."""
from __future__ import annotations

import signal
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import typer
from rich.console import Console

#: Console width when the output is not a terminal: tables take the width of their content.
PIPE_WIDTH = 100_000


def _console(stderr: bool = False) -> Console:
    """A console that never wraps messages and reads no markup in what it prints."""
    console = Console(stderr=stderr, soft_wrap=True, markup=False, highlight=False)
    if not console.is_terminal:
        console = Console(stderr=stderr, soft_wrap=True, markup=False, highlight=False, width=PIPE_WIDTH)
    return console


out = _console()
err = _console(stderr=True)



def clock_text(seconds: float) -> str:
    """``h:mm:ss``."""
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Terminated(KeyboardInterrupt):
    """SIGTERM (sent by CI, Slurm and ``timeout``), handled like Ctrl-C; exit code 143 (128 + 15)."""


#: Exit code after SIGTERM.
EXIT_TERMINATED = 128 + signal.SIGTERM


@dataclass
class Received:
    """Whether a SIGTERM arrived (:func:`sigterm_as_interrupt`)."""

    terminated: bool = False


@contextmanager
def sigterm_as_interrupt() -> Iterator[Received]:
    """Raise :class:`Terminated` in the main thread on SIGTERM inside the block."""
    received = Received()

    def terminate(signum, frame):
        received.terminated = True
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


class InputError(Exception):
    """Bad user input: reported line by line, exit code 2."""

    def __init__(self, lines: list[str]):
        self.lines = lines
        super().__init__("\n".join(lines))


@dataclass
class RunContext:
    """The run folder a command is working on (named in the messages of a failure)."""

    run_dir: Optional[Path] = None


def _resume_hint(context: RunContext) -> str:
    if context.run_dir is None:
        return ""
    return f"; continue with: pirem train --resume {context.run_dir}"


@contextmanager
def exit_codes(context: Optional[RunContext] = None) -> Iterator[None]:
    """Turn known errors into messages and exit codes, never tracebacks."""
    from pirem.algorithms import RunFailure
    from pirem.spec import SpecError
    from pirem.store import StoreError

    context = context or RunContext()
    try:
        yield
    except SpecError as e:
        err.print(f"error: invalid spec {e.source or ''}".rstrip(), style="bold red")
        for line in e.lines:
            err.print(f"  {line}")
        raise typer.Exit(2)
    except (StoreError, InputError, FileNotFoundError) as e:
        for line in str(e).splitlines():
            err.print(f"error: {line}")
        raise typer.Exit(2)
    except KeyboardInterrupt as e:
        what = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
        if context.run_dir is None:
            err.print(what)
        else:
            err.print(f"{what}: finished iterations are kept in {context.run_dir}{_resume_hint(context)}")
        raise typer.Exit(EXIT_TERMINATED if isinstance(e, Terminated) else 1)
    except (typer.Exit, typer.Abort):
        raise
    except RunFailure as e:
        err.print(f"run failed in iteration {e.iteration} ({e.stage}): {type(e.error).__name__}: {e.error}")
        err.print(f"finished iterations are kept in {context.run_dir}{_resume_hint(context)}")
        raise typer.Exit(1)
    except Exception as e:  # the run itself failed: say what, keep what is stored
        err.print(f"run failed: {type(e).__name__}: {e}")
        if context.run_dir is not None:
            err.print(f"finished iterations are kept in {context.run_dir}{_resume_hint(context)}")
        raise typer.Exit(1)



def write_report(runs_dir: Path, out_dir: Optional[Path], fmt: str, require_usable: bool = False) -> None:
    """The report over ``runs_dir`` to stdout or ``out_dir``; the runs it cannot count are listed
    on stderr (and below the Markdown tables) with a warning count.  ``require_usable``:
    InputError when no run can be counted."""
    from pirem.report.figures import write_figures
    from pirem.report.tables import collect_runs, not_counted_lines, render

    found = collect_runs(runs_dir)
    records = found.records
    for r in records:
        for name, reason in r.damaged_files.items():
            err.print(f"damaged: {Path(r.path) / name}: {reason}")
    left_out = not_counted_lines(found)
    for line in left_out:
        err.print(f"not counted: {line}")
    if require_usable and all(r.not_counted for r in records):
        raise InputError([f"no usable run in {runs_dir}: {len(left_out)} run folder{'s' * (len(left_out) != 1)} "
                          "could not be counted (listed above)" if left_out
                          else f"no run folder in {runs_dir} (expected folders written by pirem train)"])
    text = render(records, fmt, left_out)
    if left_out:
        err.print(f"warning: {len(left_out)} run{'s' * (len(left_out) != 1)} not counted (listed above"
                  f"{' and below the tables' if fmt == 'md' else ''})")
    if out_dir is None:
        sys.stdout.write(text)
        return
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"report.{fmt}"
    path.write_text(text)
    out.print(f"wrote {path}")
    for fig in write_figures(records, out_dir) if records else []:
        out.print(f"wrote {fig}")


