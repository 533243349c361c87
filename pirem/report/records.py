"""What the report keeps of one stored run (:class:`RunRecord`) and the small helpers every
report section shares (:mod:`pirem.report.tables`, :mod:`pirem.report.robot`)."""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np


@dataclass
class RunRecord:
    """One stored run, reduced to what the tables show.

    ``complete``: the run ended as its spec says (success or its last allowed
    iteration) with every iteration file intact; an interrupted or failed run is not
    complete and not counted in the tables (``not_counted`` says why).  ``damaged_files``
    maps damaged file names to what is wrong with them.
    ``final_state`` is the measured last state; ``final_true_state`` the true one
    (``None`` when the rollout stored no ``true_state``).  Per finished iteration, in
    order: ``policy_search_s_per_iteration`` (seconds) and ``calibration_2sigma``, the
    fraction of (step, dimension) pairs of the true trajectory inside the predicted
    mean ± 2σ (:func:`pirem.report.calibration.within_band_fraction`; ``None`` without a
    prediction or a true state).
    """

    name: str
    path: str
    system: str
    algorithm: str
    seed: int
    success: bool
    complete: bool
    iterations: int
    real_rollouts: int
    policy_search_s: float
    final_state: list[float]
    final_cost: float
    total_cost: float
    status: str
    policy_search_s_per_iteration: list[float] = field(default_factory=list)
    final_true_state: list[float] | None = None
    calibration_2sigma: list[float | None] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    damaged_files: dict[str, str] = field(default_factory=dict)
    #: the spec's horizon in steps and its control step [s]
    horizon: int | None = None
    dt: float | None = None
    #: ``stop.success.judged_by`` of the spec: ``rollout`` (also specs without the key) or ``evaluation_mean``
    success_judged_by: str = "rollout"
    #: state indices that are angles, ``final_state`` with them wrapped to within pi of the target,
    #: and their distance to the target on the circle [rad] (``final_state`` keeps the unwrapped value)
    angle_dims: list[int] = field(default_factory=list)
    final_state_wrapped: list[float] = field(default_factory=list)
    final_angle_distance: list[float] = field(default_factory=list)
    #: hash of the validated settings without the seed (:func:`pirem.spec.settings_hash`), the
    #: settings that set this run's row apart from the others of its algorithm ("" when alone)
    #: and when the run was created
    settings_hash: str = ""
    variant: str = ""
    created: str = ""
    #: why the tables leave the run out ("" when it is counted) and the command that repairs it
    not_counted: str = ""
    repair: str = ""


#: System labels of the robot study: the 1D plate on the KUKA mount, with its ball.
_ROBOT_LABEL = re.compile(r"^ball_plate_1d(?:_(?P<ball>[a-z]+))?_kuka$")


def robot_ball(system: str) -> str | None:
    """The ball of a 1D KUKA-mount system label, ``None`` for any other system."""
    match = _ROBOT_LABEL.match(system)
    return None if match is None else (match.group("ball") or "rigid")


def _float(value) -> float:
    """A stored number; ``null`` (a NaN or inf the store could not keep) reads as NaN."""
    return float("nan") if value is None else float(value)


def _mean_std(values: list[float]) -> str:
    a = np.asarray(values, float)
    if a.size == 1:
        return f"{a[0]:.3g}"
    return f"{a.mean():.3g} ± {a.std(ddof=1):.2g}"


def per_iteration_medians(per_run: list[list[float | None]]) -> list[tuple[float | None, int]]:
    """Per iteration index: the median over the runs that reached it and gave a value
    (``None`` values are left out), and how many did; ``(None, 0)`` when none did."""
    out = []
    for k in range(max((len(v) for v in per_run), default=0)):
        values = [v[k] for v in per_run if k < len(v) and v[k] is not None]
        out.append((float(np.median(values)) if values else None, len(values)))
    return out


def _markdown(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(str, row)) + " |" for row in rows]
    return lines
