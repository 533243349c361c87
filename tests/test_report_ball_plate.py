"""Ball-and-plate report (thesis tables 3.3-3.6, fig. 3.2) over runs written through the real store.

The runs are synthetic (no learning): rollouts carry a ``true_state`` extra far from the
measured state, so a table built from the measured state cannot pass, and predictions
are built so that the true trajectory leaves the ± 2σ band at hand-picked steps.
"""
from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from pirem.report.calibration import within_band_fraction
from pirem.report.tables import collect, read_run, render
from pirem.spec import load_spec
from pirem.store import RunWriter
from pirem.systems import Rollout
from tests.cli_runner import ROOT, run_cli

DT = 0.025
#: Measured states are this far (m, m/s) from the true ones: any use of them shows.
MEASURED_OFFSET = 0.5


def spec_of(dims: int, algorithm: str) -> dict:
    """A resolved ball-and-plate spec as the run store keeps it, for ``algorithm``."""
    name = "pilco.yaml"
    data = load_spec(ROOT / "experiments" / f"ball_plate_{dims}d" / name).model_dump(mode="json")
    data["algorithm"] = algorithm
    return data


@dataclass
class Iteration:
    true: np.ndarray                       # (T, n) true states after each step
    policy_search_s: float = 1.0
    prediction: tuple | None = None        # (mean (T'+1, n), cov (T'+1, n, n))
    with_truth: bool = True


def write_run(runs: Path, dims: int, algorithm: str, seed: int, iterations: list[Iteration]) -> Path:
    """A finished run: one iteration file each, the last one successful and complete."""
    writer = RunWriter.create(runs, spec_of(dims, algorithm), seed, name=f"{algorithm}-{dims}d-s{seed}")
    for k, it in enumerate(iterations):
        steps, n = it.true.shape
        x = np.vstack([np.full((1, n), 0.6), it.true + MEASURED_OFFSET])
        extras = {"true_state": it.true} if it.with_truth else {}
        rollout = Rollout(x=x, u=np.zeros((steps, dims)), t=np.arange(steps + 1) * DT, extras=extras)
        last = k == len(iterations) - 1
        with writer.iteration(k) as f:
            if it.prediction is not None:
                mean, cov = it.prediction
                f.write_prediction(mean, cov, t=np.arange(len(mean)) * DT, overlay=True)
            f.write_rollout(rollout, kind="train")
            f.write_summary({"iteration": k, "success": last, "real_rollouts": k + 1,
                             "policy_search_s": it.policy_search_s, "final_state": x[-1].tolist(),
                             "final_cost": 0.0, "total_cost": 0.0, "status": "ok", "run_complete": last})
    return writer.run_dir


def settling(final: list[float], steps: int = 20) -> np.ndarray:
    """True states moving linearly from 0.6 m (positions) / 0 to ``final``."""
    final = np.asarray(final, float)
    start = np.zeros_like(final)
    start[: len(final) // 3] = 0.6
    w = np.linspace(0.0, 1.0, steps)[:, None]
    return (1 - w) * start + w * final


def band_prediction(true: np.ndarray, std: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """A prediction centred on ``true`` (row s + 1 on true row s) with std ``std``."""
    mean = np.vstack([true[:1], true])
    cov = np.broadcast_to(np.eye(true.shape[1]) * std**2, (len(mean),) + (true.shape[1],) * 2).copy()
    return mean, cov


# Final true states [x, vx, theta] (1D) and [x, y, vx, vy, tx, ty] (2D), in m and m/s;
# in cm: 1D pilco x = 1, 2, 3 (mean 2, std 1), vx = 0.5 each (std 0).
FINAL_1D = {0: [0.01, 0.005, 0.001], 1: [0.02, 0.005, 0.0], 2: [0.03, 0.005, -0.001]}
SEARCH_1D = {0: [1.0, 2.0, 3.0], 1: [2.0, 4.0], 2: [3.0, 6.0, 9.0]}
FINAL_2D = {0: [0.04, -0.02, 0.01, 0.0, 0.0, 0.0], 1: [0.06, -0.04, 0.03, 0.02, 0.0, 0.0]}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    for seed, final in FINAL_1D.items():
        true = settling(final)
        its = [Iteration(true, s, None if k == 0 else band_prediction(true)) for k, s in enumerate(SEARCH_1D[seed])]
        write_run(runs, 1, "pilco", seed, its)
    for seed, final in FINAL_2D.items():
        true = settling(final)
        write_run(runs, 2, "pirem-ilqr-closed", seed, [Iteration(true, 5.0, band_prediction(true, 0.02))] * 2)
    write_run(runs, 2, "pilco", 0, [Iteration(settling(FINAL_2D[0]), with_truth=False)])
    return runs


def test_calibration_counts_pairs_inside_the_band_by_hand(tmp_path):
    """Iteration 0: no prediction; 1: a rollout cut short with a NaN step; 2: full length."""
    std = np.array([0.5, 0.25, 0.125])            # powers of two: the bounds are exact
    mean = 10.0 * np.arange(9)[:, None] * np.ones(3)   # one step off would put every pair 10 away
    c = np.full((8, 3), 1.5)
    c[2, 0], c[5, 1], c[7, 2] = 2.5, -3.0, 2.01   # outside: 3 of 24 pairs
    c[0, 0], c[3, 2] = 2.0, -2.0                  # on the band's edge: inside
    true = mean[1:] + c * std
    cov = np.broadcast_to(np.diag(std**2), (9, 3, 3)).copy()
    short = true[:6].copy()
    short[5] = np.nan                             # the failing step: rows 0-4 count, (2, 0) is outside
    run = write_run(tmp_path, 1, "pilco", 0, [Iteration(true), Iteration(short, prediction=(mean, cov)),
                                              Iteration(true, prediction=(mean, cov))])
    record = read_run(run)
    assert record.calibration_2sigma[0] is None
    assert record.calibration_2sigma[1] == pytest.approx(14 / 15, abs=1e-15)
    assert record.calibration_2sigma[2] == pytest.approx(21 / 24, abs=1e-15)
    (row,) = json.loads(render([record], "json"))
    assert row["calibration_2sigma"] == [None, pytest.approx(14 / 15), pytest.approx(21 / 24)]
    zero = np.zeros((3, 2))
    assert within_band_fraction(zero, zero, np.array([[0.0, 0.0], [0.0, 1e-12]])) == 0.75   # zero width


def test_true_final_state_tables_in_cm_beside_the_thesis(runs):
    md = render(collect(runs), "md")
    final_1d = md[md.index("### ball_plate_1d: true final state of the last real rollout (thesis table 3.6)"):]
    assert "| algorithm | runs with true state | x [cm] | vx [cm/s] | thesis x [cm] | thesis vx [cm/s] |" in final_1d
    assert "| pilco | 3 | 2 ± 1 | 0.5 ± 0 | -1.28 | 0 |" in final_1d
    final_2d = md[md.index("### ball_plate_2d: true final state of the last real rollout (thesis table 3.4)"):]
    x, y, vx, vy = (100 * np.array([FINAL_2D[s][i] for s in (0, 1)]) for i in range(4))
    cells = " | ".join(f"{a.mean():.3g} ± {a.std(ddof=1):.2g}" for a in (x, y, vx, vy))
    assert f"| pirem-ilqr-closed | 2 | {cells} | 0.76 | 0.51 | -0.03 | -0.26 |" in final_2d
    assert "| pilco | 0 |  |  |  |  | 3.2 | -0.6 | -1.3 | -2.2 |" in final_2d     # no true state: empty
    assert "- no true state stored (left out of the final-state table, not replaced by the measured state): " \
           "pilco-2d-s0, pilco seed 0" in md
    assert "| pilco | 3 | 3 | 3 | 2.67 ± 0.58 | 4 |" in md                # table 3.5: rollouts 3, 2, 3
    assert "| pilco | 2 | 4 | 6 (2) |" in md                             # per-iteration search: medians


def test_json_rows_carry_the_ball_plate_fields(runs):
    rows = {r["name"]: r for r in json.loads(render(collect(runs), "json"))}
    for row in rows.values():
        for key in ("name", "system", "algorithm", "seed", "success", "real_rollouts", "policy_search_s",
                    "policy_search_s_per_iteration", "final_true_state", "calibration_2sigma"):
            assert key in row
    r = rows["pilco-1d-s2"]
    assert r["system"] == "ball_plate_1d" and r["success"] and r["real_rollouts"] == 3
    assert r["policy_search_s_per_iteration"] == SEARCH_1D[2] and r["policy_search_s"] == sum(SEARCH_1D[2])
    assert r["final_true_state"] == pytest.approx(FINAL_1D[2], abs=1e-15)
    assert r["final_state"][0] == pytest.approx(FINAL_1D[2][0] + MEASURED_OFFSET)
    assert r["calibration_2sigma"] == [None, 1.0, 1.0]        # prediction centred on the truth
    assert rows["pilco-2d-s0"]["final_true_state"] is None
    assert rows["pilco-2d-s0"]["calibration_2sigma"] == [None]


def test_csv_holds_every_system_and_the_ball_plate_columns(runs):
    rows = {(r["system"], r["algorithm"]): r for r in csv.DictReader(io.StringIO(render(collect(runs), "csv")))}
    pilco = rows[("ball_plate_1d", "pilco")]
    assert float(pilco["final_true_x_cm_mean"]) == pytest.approx(2.0)
    assert float(pilco["final_true_x_cm_std"]) == pytest.approx(1.0)
    assert float(pilco["thesis_final_x_cm"]) == -1.28
    assert [float(pilco[f"policy_search_s_iter{k}_median"]) for k in range(3)] == [2.0, 4.0, 6.0]
    assert pilco["calibration_2sigma_iter0_median"] == "" and float(pilco["calibration_2sigma_iter1_median"]) == 1
    closed = rows[("ball_plate_2d", "pirem-ilqr-closed")]
    assert float(closed["final_true_vy_cm_s_mean"]) == pytest.approx(1.0)
    assert "final_state_5_mean" in closed and pilco["final_state_5_mean"] == ""   # 1D has 3 states


def test_report_out_writes_the_fig_3_2_pngs(runs, tmp_path):
    res = run_cli("report", runs, "--out", tmp_path / "rep")
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "thesis table 3.4" in text and "thesis table 3.6" in text
    for dims in (1, 2):
        path = tmp_path / "rep" / f"fig3_2_ball_plate_{dims}d.png"
        assert f"wrote {path}" in res.stdout.replace("\n", "")
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = matplotlib.image.imread(path)
        algorithms = 1 if dims == 1 else 2                           # one row of panels per algorithm
        assert image.ndim == 3 and image.shape[0] == pytest.approx(110 * 2.8 * algorithms, abs=2)
        assert image.shape[1] == pytest.approx(110 * 5.0 * dims, abs=2)   # one panel per position axis


def test_system_labels_keep_other_balls_and_mounts_apart_from_the_thesis_study():
    from pirem.report.tables import plate_layout, system_label

    rigid = load_spec(ROOT / "experiments" / "ball_plate_1d_rigid" / "pilco.yaml").model_dump(mode="json")
    sponge = load_spec(ROOT / "experiments" / "ball_plate_1d" / "pilco.yaml").model_dump(mode="json")
    kuka = {"system": {**sponge["system"], "ball": "rice", "mount": "kuka"}}
    assert [system_label(s) for s in (rigid, sponge, kuka)] == ["ball_plate_1d_rigid", "ball_plate_1d",
                                                                 "ball_plate_1d_rice_kuka"]
    assert {plate_layout(system_label(s)) for s in (rigid, sponge, kuka)} == {"ball_plate_1d"}
    assert plate_layout("pendulum") is None


def test_plate_tables_state_the_horizon(tmp_path):
    from pirem.report.tables import collect, render

    write_run(tmp_path, 1, "pilco", 0, [Iteration(settling([0.01, 0.0, 0.0]))])
    text = render(collect(tmp_path), "md")
    assert "Horizon: 160 steps (4 s at 40 Hz)" in text
