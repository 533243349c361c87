"""The algorithm registry: per algorithm its spec name, the class that runs it, its family, its
place in the report and the thesis' values for it, in one table.

:data:`ALGORITHMS` lists them in report order (the thesis' tables: PILCO, PIREM, PILCO-iLQR,
PIREM-iLQR open and closed loop).  The spec validates ``algorithm:`` against it
(:mod:`pirem.spec`), :func:`pirem.algorithms.learning.make_algorithm` builds the entry's
``builder``, and the report reads the order and the thesis' values
(:mod:`pirem.report.tables`, :mod:`pirem.report.robot`).  Nothing here imports an algorithm:
``builder`` names the class (``module:attribute``), so that the spec, below the algorithms,
can read the table.  Adding an algorithm is its own module and one entry here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

#: What an algorithm plans with: ``model`` (iLQR on the approximate model, nothing learned),
#: ``rbf`` (an RBF policy searched on a GP, PILCO and PIREM) or ``belief-ilqr`` (belief-space
#: iLQR on a GP, thesis 2.5-2.6); the spec's checks of family-specific keys read it.
Family = Literal["model", "rbf", "belief-ilqr"]


@dataclass(frozen=True)
class ThesisValues:
    """What the thesis reports for an algorithm on one system: real rollouts and policy-search time
    (tables 3.1, 3.3, 3.5) and the final state in the report's final-state columns (tables 3.2, 3.4,
    3.6; :data:`pirem.report.tables.FINAL_STATE_COLUMNS`)."""

    real_rollouts: int
    policy_search_s: float
    final: tuple[float, ...]


@dataclass(frozen=True)
class AlgorithmEntry:
    """One algorithm: ``name`` (the spec's ``algorithm:``), ``builder`` (``module:attribute`` of a
    callable ``(spec, model, u_max) -> Algorithm``) with keyword ``options``, its :data:`Family`,
    ``learns`` (False: one plan, nothing learned), ``model_first`` (its iteration 0 is the
    approximate model's plan, before any learning: the PIREM variants), ``label`` (its name in the report's rows; empty:
    the spec name, as for the shipped algorithms, whose names the report has always shown), the
    thesis' values per system label
    (:func:`pirem.report.tables.system_label`) and per ball of the robot study the outcome thesis
    3.2.2 reports (a ball not named: not run in the thesis)."""

    name: str
    builder: str
    family: Family
    learns: bool = True
    model_first: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""
    thesis: Mapping[str, ThesisValues] = field(default_factory=dict)
    robot: Mapping[str, str] = field(default_factory=dict)


_RICE = "did not converge (fig. 3.12: the same policy gives different trajectories)"
_NOT_CONVERGED = "did not converge in 10 rollouts"

# Table 3.2 prints the pendulum's final angle as ~1.4 deg and its velocity as ~180 deg/s: the two
# columns are evidently swapped (the pendulum ends upright, at ~180 deg, nearly at rest); the
# final values below are shown corrected, (theta [deg], dtheta [deg/s]).
_ENTRIES = (
    AlgorithmEntry("ilqr", "pirem.algorithms.build:model_ilqr", "model", learns=False),
    AlgorithmEntry(
        "pilco", "pirem.algorithms.pilco:Pilco", "rbf",
        thesis={"pendulum": ThesisValues(3, 67.0, (180.1, 1.4)),
                "ball_plate_2d": ThesisValues(10, 128 * 60.0, (3.2, -0.6, -1.3, -2.2)),
                "ball_plate_1d": ThesisValues(4, 11 * 60.0, (-1.28, 0.0))},
        robot={"rice": _RICE}),
    AlgorithmEntry(
        "pirem", "pirem.algorithms.pirem_rbf:Pirem", "rbf", model_first=True,
        thesis={"pendulum": ThesisValues(3, 118.0, (179.6, 1.3)),
                "ball_plate_2d": ThesisValues(10, 320 * 60.0, (0.84, 0.9, -0.2, -0.5)),
                "ball_plate_1d": ThesisValues(4, 45 * 60.0, (0.5, 0.3))}),
    AlgorithmEntry(
        "pilco-ilqr", "pirem.algorithms.pilco_ilqr:PilcoIlqr", "belief-ilqr",
        thesis={"pendulum": ThesisValues(3, 62.0, (180.2, 1.4)),
                "ball_plate_2d": ThesisValues(10, 168 * 60.0, (1.2, 1.5, 1.6, -0.1)),
                "ball_plate_1d": ThesisValues(4, 21 * 60.0, (1.0, 0.8))},
        robot={"sponge": _NOT_CONVERGED, "water": _NOT_CONVERGED, "rice": _RICE}),
    AlgorithmEntry(
        "pirem-ilqr-open", "pirem.algorithms.pirem_ilqr:PiremIlqr", "belief-ilqr", model_first=True,
        options={"closed_loop": False},
        thesis={"pendulum": ThesisValues(3, 52.0, (179.5, 2.4)),
                "ball_plate_2d": ThesisValues(10, 181 * 60.0, (1.0, 1.4, 0.45, 0.02)),
                "ball_plate_1d": ThesisValues(5, 26 * 60.0, (-1.0, 0.1))},
        robot={"rice": _RICE}),
    AlgorithmEntry(
        "pirem-ilqr-closed", "pirem.algorithms.pirem_ilqr:PiremIlqr", "belief-ilqr", model_first=True,
        options={"closed_loop": True},
        thesis={"pendulum": ThesisValues(2, 20.0, (179.8, 1.6)),
                "ball_plate_2d": ThesisValues(2, 10 * 60.0, (0.76, 0.51, -0.03, -0.26)),
                "ball_plate_1d": ThesisValues(2, 3 * 60.0, (0.4, 0.02))},
        robot={"sponge": "converged in 4 rollouts (fig. 3.8: the spread over 7 executions shrinks)",
               "water": _NOT_CONVERGED, "rice": _RICE}),
)

#: The algorithms by spec name, in report order.
ALGORITHMS: dict[str, AlgorithmEntry] = {e.name: e for e in _ENTRIES}


def algorithm_entry(name: str) -> AlgorithmEntry | None:
    """The registry's entry of ``name``, or None for a name it does not know."""
    return ALGORITHMS.get(name)


def report_rank(name: str) -> int:
    """An algorithm's place in the report's rows and panels (unknown names last)."""
    names = list(ALGORITHMS)
    return names.index(name) if name in names else len(names)


def report_label(name: str) -> str:
    """An algorithm's name in the report's rows: its ``label``, or the spec name."""
    entry = ALGORITHMS.get(name)
    return entry.label if entry and entry.label else name


def thesis_values(name: str, system: str) -> ThesisValues | None:
    """The thesis' values of algorithm ``name`` on ``system`` (a report system label), or None."""
    entry = ALGORITHMS.get(name)
    return entry.thesis.get(system) if entry else None


def learns(name: str) -> bool:
    """Whether algorithm ``name`` learns (runs up to ``stop.max_rollouts`` iterations) rather than
    planning once; an unknown name counts as learning."""
    entry = ALGORITHMS.get(name)
    return entry.learns if entry else True


def model_first(name: str) -> bool:
    """Whether algorithm ``name``'s iteration 0 is the approximate model's plan, before any
    learning (an unknown name: no)."""
    entry = ALGORITHMS.get(name)
    return entry.model_first if entry else False
