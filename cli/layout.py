"""``pirem replay RUN --layout FILE``: the Foxglove layout that fits a run (:mod:`pirem.store.layouts`)."""
from __future__ import annotations

from pathlib import Path

#: The reference spec of each shipped layout (``pirem/store/layouts/<system>.json``).
REFERENCE_SPECS = {"pendulum": "experiments/pendulum/pilco.yaml",
                   "plate": "experiments/ball_plate_1d/pirem-ilqr-closed.yaml",
                   "robot": "experiments/robot/sponge-pirem-ilqr-closed.yaml"}


def run_view(spec):
    """The :class:`~pirem.store.layouts.RunView` of an experiment spec."""
    from pirem.spec import BallPlateSystem
    from pirem.store.layouts import RunView
    from pirem.systems import control_limit, state_names

    system = spec.system
    kind = ("robot" if system.mount == "kuka" else "plate") if isinstance(system, BallPlateSystem) else "pendulum"
    return RunView(kind, tuple(state_names(spec)), tuple(float(u) for u in control_limit(spec)),
                   optimiser="lbfgs" if spec.algorithm in ("pilco", "pirem") else "ilqr",
                   learns=spec.algorithm != "ilqr")


def write_shipped_layouts(root: Path) -> None:
    """Rebuild the shipped layouts from ``REFERENCE_SPECS`` (paths relative to the repository ``root``)."""
    from pirem.spec import load_spec
    from pirem.store.layouts import LAYOUT_DIR, write_layout

    for system, spec in REFERENCE_SPECS.items():
        write_layout(run_view(load_spec(root / spec)), LAYOUT_DIR / f"{system}.json")


def write_run_layout(reader, path: Path, input_error: type) -> str:
    """Write the layout of the run ``reader`` reads to ``path``; returns the system's name.
    A single file instead of a run folder, or a path that cannot be written, raise ``input_error``."""
    from pirem.spec import parse_spec
    from pirem.store.layouts import write_layout

    meta = reader.metadata()
    if "spec" not in meta:
        raise input_error(["--layout needs a run folder (its spec names the system, states and control limits)"])
    if path.is_dir():
        raise input_error([f"--layout {path}: is a folder; give the file to write, such as {path / 'layout.json'}"])
    if not path.parent.is_dir():
        raise input_error([f"--layout {path}: the folder {path.parent} does not exist"])
    view = run_view(parse_spec(meta["spec"], "stored in the run"))
    write_layout(view, path)
    return view.system
