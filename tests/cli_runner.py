"""Run the ``pirem`` command line as a user would: a subprocess from the repository root."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args, timeout: float = 1200) -> subprocess.CompletedProcess:
    """``pirem ARGS...`` with captured text output."""
    return subprocess.run([sys.executable, "-m", "cli.main", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def train(spec, out, *extra, timeout: float = 1200) -> subprocess.CompletedProcess:
    """``pirem train SPEC --out OUT [EXTRA...]``."""
    return run_cli("train", spec, "--out", out, *extra, timeout=timeout)
