"""Robot-study report (thesis 3.2.2: figs. 3.7-3.10, 3.12 and the table) over runs trained on the
simulated KUKA plate.

The runs are short real trainings (40 steps, 1-2 rollouts) written through the store; every
number the report shows is checked against an independent reading of the stored rollouts,
plans and policies (numpy over the raw messages), or against the plant's own relations
(the state's tilt is the measured plate tilt; the commanded tilt integrates the controls).
"""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from pirem.algorithms.loop import policy_from_message
from pirem.report import robot
from pirem.report.tables import collect, render
from pirem.spec import parse_spec, spec_data
from pirem.store import RunReader
from tests.cli_runner import ROOT, run_cli
from tests.stored_runs import trained

EPISODES = 2


def robot_spec(ball: str, algorithm: str, seed: int, rollouts: int = 2, episodes: int = EPISODES,
               start_x: float = 0.3, judged_by: str = "rollout", horizon: int = 40):
    """The study's spec ``experiments/robot/<ball>-<algorithm>.yaml``, made small: ``horizon``
    steps, ``rollouts`` real rollouts, ``episodes`` evaluation episodes, start ``start_x`` +- 2 cm."""
    data = spec_data(ROOT / "experiments" / "robot" / f"{ball}-{algorithm}.yaml").data
    data.update(seed=seed, horizon=horizon, start={"mean": [start_x, 0.0, 0.0], "std": [0.02, 0.0, 0.0]})
    data["stop"].update(max_rollouts=rollouts, evaluation_episodes=episodes)
    data["stop"]["success"]["judged_by"] = judged_by
    return parse_spec(data, "test")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """Sponge: closed-loop PIREM-iLQR seeds 0 (start 0.3 m, 80 steps: in 40 the model plan
    leaves the ball at rest, u^a = 0; fails) and 1 (start 1 cm off the
    centre: at rest there, succeeds), PILCO-iLQR seed 0; rice: closed-loop PIREM-iLQR judged on
    the evaluation mean; water: one random PILCO-iLQR rollout without evaluation episodes."""
    runs = tmp_path_factory.mktemp("robot-runs")
    trained(runs, robot_spec("sponge", "pirem-ilqr-closed", 0, horizon=80), "sponge-closed-s0")
    trained(runs, robot_spec("sponge", "pirem-ilqr-closed", 1, start_x=0.01), "sponge-closed-s1")
    trained(runs, robot_spec("sponge", "pilco-ilqr", 0), "sponge-pilco-ilqr-s0")
    trained(runs, robot_spec("rice", "pirem-ilqr-closed", 0, judged_by="evaluation_mean"), "rice-closed-s0")
    trained(runs, robot_spec("water", "pilco-ilqr", 0, rollouts=1, episodes=0), "water-pilco-ilqr-s0")
    return runs


def reader(runs: Path, name: str) -> RunReader:
    return RunReader(runs / name)


def test_robot_runs_are_recognised_by_ball(runs):
    by_ball = robot.robot_records(collect(runs))
    assert {b: [(r.algorithm, r.seed) for r in rs] for b, rs in by_ball.items()} == {
        "rice": [("pirem-ilqr-closed", 0)], "sponge": [("pilco-ilqr", 0), ("pirem-ilqr-closed", 0),
                                                      ("pirem-ilqr-closed", 1)],
        "water": [("pilco-ilqr", 0)]}
    assert robot.robot_ball("ball_plate_1d_sponge") is None and robot.robot_ball("ball_plate_1d") is None


def test_table_rollouts_to_success_and_policy_search_times_are_those_stored(runs):
    """One row per ball, algorithm and settings: the two sponge closed-loop runs (other horizon and
    start) get a row each, labelled by what sets them apart."""
    records = collect(runs)
    table = robot.robot_rows(records)
    for row in table:
        members = sorted((r for r in records if r.algorithm == row.algorithm and r.settings_hash == row.settings_hash
                          and robot.robot_ball(r.system) == row.ball), key=lambda r: r.seed)
        assert row.seeds == [r.seed for r in members]
        summaries = [RunReader(r.path).summaries() for r in members]
        expected = [s[-1]["real_rollouts"] if s[-1]["success"] else None for s in summaries]
        assert row.rollouts_to_success == expected
        times = [[s["policy_search_s"] for s in ss] for ss in summaries]
        assert row.policy_search_s == pytest.approx([sum(t) for t in times], rel=1e-12)
        for k, median in enumerate(row.search_medians):
            assert median == pytest.approx(np.median([t[k] for t in times if k < len(t)]), rel=1e-12)
    closed = {tuple(r.seeds): r for r in table if (r.ball, r.algorithm) == ("sponge", "pirem-ilqr-closed")}
    assert sorted(closed) == [(0,), (1,)]
    assert closed[(0,)].rollouts_to_success == [None]        # seed 0 fails
    assert closed[(1,)].rollouts_to_success == [1]           # seed 1 succeeds at once
    assert closed[(1,)].median_rollouts_to_success == 1.0 and closed[(1,)].successes == 1
    assert "horizon" in closed[(0,)].variant and "horizon" in closed[(1,)].variant
    assert closed[(0,)].growth is None                       # the 10th iteration not reached
    first, second = (reader(runs, "sponge-closed-s0").summaries()[k]["policy_search_s"] for k in (0, 1))
    assert robot.growth_ratio(closed[(0,)].search_medians, late=2, early=1) == pytest.approx(second / first, rel=1e-12)
    rows = {(r.ball, r.algorithm): r for r in table if r.algorithm != "pirem-ilqr-closed" or r.ball != "sponge"}
    assert rows[("rice", "pirem-ilqr-closed")].judged_by == ["evaluation_mean"]
    assert rows[("sponge", "pilco-ilqr")].judged_by == ["rollout"]


def test_markdown_and_csv_sections(runs):
    records = collect(runs)
    md = render(records, "md")
    section = md[md.index("## Robot study (thesis 3.2.2)"):]
    closed = [line for line in section.splitlines() if line.startswith("| sponge | pirem-ilqr-closed (")]
    assert len(closed) == 2 and any("| 0 / 1 | s0: ✗ | ✗ |" in line for line in closed)
    assert any("| 1 / 1 | s1: 1 | 1 |" in line for line in closed)
    assert "| sponge | pilco-ilqr | 0 / 1 | s0: ✗ | ✗ |" in section
    assert "converged in 4 rollouts" in section and "8.5 h" in section and "2 h for the 11th" in section
    assert "– (10th iteration not reached)" in section
    rice = section[section.index("### Robot, rice ball"):]
    assert "pirem-ilqr-closed: the 1 run on the mean of the evaluation episodes" in rice
    assert "judged_by" in rice
    table = list(csv.DictReader(io.StringIO(render(records, "csv"))))
    closed = {r["robot_rollouts_to_success"]: r for r in table
              if (r["system"], r["algorithm"]) == ("ball_plate_1d_sponge_kuka", "pirem-ilqr-closed")}
    assert sorted(closed) == ["1", "x"] and float(closed["1"]["robot_median_rollouts_to_success"]) == 1
    assert closed["x"]["robot_search_growth_10_3"] == ""
    rows = {(r["system"], r["algorithm"]): r for r in table}
    assert rows[("ball_plate_1d_rice_kuka", "pirem-ilqr-closed")]["robot_success_judged_by"] == "evaluation_mean"
    judged = {r["name"]: r["success_judged_by"] for r in json.loads(render(records, "json"))}
    assert judged["rice-closed-s0"] == "evaluation_mean" and judged["sponge-closed-s0"] == "rollout"


def test_fig_3_8_series_is_numpy_over_the_evaluation_episodes_final_true_x(runs):
    for name in ("sponge-closed-s0", "rice-closed-s0", "sponge-pilco-ilqr-s0"):
        r = reader(runs, name)
        series = robot.evaluation_distance_series(runs / name)
        assert list(series["iteration"]) == r.iterations() == [0, 1]
        for j, k in enumerate(series["iteration"]):
            evals = r.rollouts(iteration=int(k), kind="eval")
            assert sorted(e["episode"] for e in evals) == list(range(1, EPISODES + 1))
            d = np.abs([e["extras"]["true_state"][-1][0] for e in evals])
            assert series["mean"][j] == pytest.approx(d.mean(), rel=1e-12)
            assert series["std"][j] == pytest.approx(d.std(), rel=1e-12, abs=1e-15)
            assert series["episodes"][j] == EPISODES
            ev = r.summaries()[int(k)]["evaluation"]          # the loop's own account (success dims [0])
            assert ev["final_distance_mean"] == pytest.approx(d.mean(), rel=1e-9)
    assert len(robot.evaluation_distance_series(runs / "water-pilco-ilqr-s0")["iteration"]) == 0


def test_fig_3_7_series_and_seed_means(runs):
    series = [robot.final_state_series(runs / n) for n in ("sponge-closed-s0", "sponge-closed-s1")]
    for name, s in zip(("sponge-closed-s0", "sponge-closed-s1"), series):
        train_rollouts = reader(runs, name).rollouts(kind="train")
        assert list(s["iteration"]) == [t["iteration"] for t in train_rollouts]
        finals = np.array([t["extras"]["true_state"][-1] for t in train_rollouts])
        np.testing.assert_array_equal(s["x"], finals[:, 0])
        np.testing.assert_array_equal(s["vx"], finals[:, 1])
    ks, mean = robot.seed_mean(series, "x")
    assert list(ks) == [0, 1]                                # seed 1 succeeded at iteration 0
    assert mean[0] == pytest.approx((series[0]["x"][0] + series[1]["x"][0]) / 2, rel=1e-12)
    assert mean[1] == series[0]["x"][1]


def test_fig_3_9_series_is_the_measured_state_tilt_and_the_integrated_commands(runs):
    s = robot.tilt_series(runs / "sponge-closed-s0", 1)
    (r,) = reader(runs, "sponge-closed-s0").rollouts(iteration=1, kind="train")
    np.testing.assert_allclose(s["tilt"], np.degrees(r["x"][1:, 2]), rtol=0, atol=1e-12)   # state = measured tilt
    np.testing.assert_allclose(s["command"], np.degrees(np.cumsum(r["u"][:, 0])), rtol=0, atol=1e-9)  # from level
    np.testing.assert_allclose(s["t"], r["t"][1:])
    assert robot.tilt_run(robot.robot_records(collect(runs))["sponge"]).name == "sponge-closed-s0"


def test_fig_3_10_pirem_feedforward_is_the_executed_policy_total_feedforward(runs):
    """Iteration 0: the model plan ``u^a``; later the residual plan's u equals the stored
    policy's ``u^a + Delta u_bar`` (base plus residual feed-forward), not ``Delta u_bar``."""
    r = reader(runs, "sponge-closed-s0")
    dt = r.metadata()["spec"]["dt"]
    series = dict(robot.feedforward_series(runs / "sponge-closed-s0", dt))
    assert sorted(series) == [0, 1]
    for k in (0, 1):
        policy = policy_from_message([m.data for m in r.messages("/policy", iteration=k)][0])
        ff = policy.u_ref if k == 0 else policy.base.u_ref + policy.residual.u_ref
        assert np.abs(policy.u_ref if k == 0 else policy.base.u_ref).max() > 1e-3    # u^a moves the ball
        np.testing.assert_allclose(series[k], np.degrees(np.asarray(ff)[:, 0]) / dt, rtol=1e-12, atol=1e-12)
    pilco = dict(robot.feedforward_series(runs / "sponge-pilco-ilqr-s0", dt))
    assert sorted(pilco) == [1]                                # iteration 0 is random: no plan
    pilco_policies = reader(runs, "sponge-pilco-ilqr-s0").messages("/policy", iteration=1)
    policy = policy_from_message([m.data for m in pilco_policies][0])
    np.testing.assert_allclose(pilco[1], np.degrees(policy.u_ref[:, 0]) / dt, rtol=1e-12, atol=1e-12)


def test_fig_3_12_takes_the_iteration_with_the_widest_final_x(runs):
    r = reader(runs, "rice-closed-s0")
    spreads = {}
    for k in r.iterations():
        finals = [ro["extras"]["true_state"][-1][0] for ro in r.rollouts(iteration=k)]   # train and eval
        spreads[k] = max(finals) - min(finals)
    s = robot.spread_series(runs / "rice-closed-s0")
    assert s["iteration"] == max(spreads, key=spreads.get)
    assert s["spread"] == pytest.approx(spreads[s["iteration"]], rel=1e-12)
    episodes = [f"evaluation episode {e}" for e in range(1, EPISODES + 1)]
    assert [c[0] for c in s["rollouts"]] == ["training rollout"] + episodes


def test_report_out_writes_the_robot_figures_and_skips_those_without_data(runs, tmp_path):
    out = tmp_path / "rep"
    res = run_cli("report", runs, "--out", out)
    assert res.returncode == 0, res.stderr
    expected = [f"fig3_{n}_{b}.png" for b in ("sponge", "rice") for n in (7, 8, 9, 10)]
    expected += ["fig3_12.png", "fig3_7_water.png", "fig3_9_water.png"]
    for name in expected:
        path = out / name
        assert f"wrote {path}" in res.stdout.replace("\n", "")
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert matplotlib.image.imread(path).ndim == 3
    # water: no evaluation episodes (no fig. 3.8), no stored plan (random rollout: no fig. 3.10)
    assert not (out / "fig3_8_water.png").exists() and not (out / "fig3_10_water.png").exists()
    assert "## Robot study (thesis 3.2.2)" in (out / "report.md").read_text()
    wide = matplotlib.image.imread(out / "fig3_10_sponge.png")       # two panels side by side
    assert wide.shape[1] == pytest.approx(110 * 5.6 * 2, abs=2)
