"""Run store: round trips checked against the raw MCAP reader and jsonschema, crash safety."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from pirem.store import BallPlateScene, RunReader, RunWriter, StoreError, frame_transform, scene_update
from pirem.systems.base import Rollout

REPO = Path(__file__).resolve().parents[1]
FOXGLOVE_REF = Path(__file__).resolve().parent / "data" / "foxglove"  # Foxglove's published JSON schemas
FOXGLOVE_FILES = {"foxglove.SceneUpdate": "SceneUpdate.json", "foxglove.FrameTransform": "FrameTransform.json"}
SPEC = {"name": "bp2d", "system": {"kind": "ball_plate", "dt": 0.025}, "horizon": 6, "w": [1.0, 2.5]}


def make_rollout(rng: np.random.Generator, steps: int = 6, n: int = 3, m: int = 2, **kw) -> Rollout:
    return Rollout(
        x=rng.standard_normal((steps + 1, n)),
        u=rng.standard_normal((steps, m)),
        t=np.arange(steps + 1) * 0.025,
        extras={"fence_contact": rng.random(steps) < 0.5,
                "true_state": rng.standard_normal((steps, n)),
                "contacts": rng.integers(0, 5, steps)},
        **kw,
    )


def make_scene(rng: np.random.Generator, steps: int = 6) -> BallPlateScene:
    return BallPlateScene(ball_radius=0.1, plate_half_extents=(0.8, 0.9), fence_height=0.05,
                          ball_position=rng.standard_normal((steps + 1, 3)),
                          plate_tilt=0.1 * rng.standard_normal((steps + 1, 2)))


def strict_json(data: bytes):
    """json.loads that rejects NaN/Infinity tokens (not valid JSON)."""
    def reject(token):
        raise ValueError(f"invalid JSON token {token}")
    return json.loads(data, parse_constant=reject)


def raw_messages(path: Path) -> list[tuple]:
    """(schema, channel, message) in write order, from the mcap library directly."""
    with open(path, "rb") as f:
        return list(make_reader(f).iter_messages(log_time_order=False))


def validate_file(path: Path) -> int:
    """Validate every message of ``path`` against the schema stored in the file; returns the count."""
    validators = {}
    last_time = {}
    msgs = raw_messages(path)
    for schema, channel, message in msgs:
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
        if schema.name not in validators:
            schema_dict = json.loads(schema.data)
            cls = jsonschema.validators.validator_for(schema_dict)
            cls.check_schema(schema_dict)
            validators[schema.name] = cls(schema_dict)
            if schema.name in FOXGLOVE_FILES and FOXGLOVE_REF.is_dir():
                assert schema.data == (FOXGLOVE_REF / FOXGLOVE_FILES[schema.name]).read_bytes()
        validators[schema.name].validate(strict_json(message.data))
        assert message.log_time >= last_time.get(channel.topic, -1), f"log time goes back on {channel.topic}"
        last_time[channel.topic] = message.log_time
    return len(msgs)


def write_full_iteration(w: RunWriter, k: int, rng: np.random.Generator) -> dict:
    """Write one iteration with every message kind; returns what was written."""
    rollouts = [make_rollout(rng), make_rollout(rng, steps=4, status="ball_off_plate", message="fell off")]
    costs = [rng.random(7), None]
    scene = make_scene(rng)
    mean, a = rng.standard_normal((7, 3)), rng.standard_normal((7, 3, 3))
    cov = a @ a.transpose(0, 2, 1)
    trace = [{"iteration": 0, "cost": 3.0, "alpha": 1.0, "reg": 1e-6, "accepted": True},
             {"iteration": 1, "cost": 2.5, "alpha": 0.5, "reg": 1e-5, "expected_reduction": 0.6,
              "actual_reduction": 0.5, "grad_norm": 0.1, "accepted": False, "note": "extra"}]
    plan = dict(x=rng.standard_normal((7, 3)), u=rng.standard_normal((6, 2)),
                k=rng.standard_normal((6, 2)), K=rng.standard_normal((6, 2, 3)))
    with w.iteration(k) as it:
        it.write_rollout(rollouts[0], kind="train", episode=0, cost=costs[0], scene=scene)
        it.write_rollout(rollouts[1], kind="eval", episode=1)
        it.write_prediction(mean, cov, episode=0, t=rollouts[0].t)
        it.write_ilqr_trace(trace)
        it.write_ilqr_trajectory(**plan, name="plan")
        it.write_policy({"kind": "rbf", "params": {"centres": rng.standard_normal((4, 3)), "w": [1.0, 2.0]}})
        it.write_gp_snapshot({"kind": "exact", "n_data": 12, "log_hyp": rng.standard_normal((3, 7)),
                              "nlml": -4.2, "jitter": 0.0})
        it.write_summary({"iteration": k, "success": False, "real_rollouts": k + 1, "policy_search_s": 0.5,
                          "final_state": rollouts[0].x[-1], "final_cost": float(costs[0][-1])})
    return {"rollouts": rollouts, "costs": costs, "scene": scene, "mean": mean, "cov": cov,
            "trace": trace, "plan": plan}


def test_round_trip_against_raw_reader(tmp_path):
    rng = np.random.default_rng(0)
    w = RunWriter.create(tmp_path, {**SPEC, "arr": np.arange(3.0)}, seed=7)
    assert w.run_dir.parent == tmp_path and w.run_dir.name.startswith("bp2d-s7-")
    assert w.spec == {**SPEC, "arr": [0.0, 1.0, 2.0]} and w.seed == 7
    written = write_full_iteration(w, 0, rng)
    replay = make_rollout(rng)
    with w.extra_rollouts() as it:
        it.write_rollout(replay, kind="replay", episode=0, policy_iteration=0)
    assert w.finished_iterations() == [0]

    r = RunReader(w.run_dir)
    meta = r.metadata()
    assert meta["spec"] == w.spec
    assert meta["run"]["seed"] == 7 and meta["run"]["name"] == w.run_dir.name
    for key in ("created", "pirem_version", "python", "numpy", "scipy", "pybullet", "git_commit"):
        assert meta["run"][key]
    assert [p.name for p in r.files()] == ["meta.mcap", "iter_000.mcap", "rollouts_000.mcap"]
    assert r.iterations() == [0]

    # Our reader: arrays come back exactly.
    got = r.rollouts()
    assert [(g["iteration"], g["kind"], g["episode"]) for g in got] == [(0, "train", 0), (0, "eval", 1),
                                                                       (None, "replay", 0)]
    for g, ro, cost in zip(got, written["rollouts"] + [replay], written["costs"] + [None]):
        for key in ("x", "u", "t"):
            np.testing.assert_array_equal(g[key], getattr(ro, key))
            assert g[key].dtype == np.float64
        assert g["status"] == ro.status and g["message"] == ro.message
        assert (g["cost"] is None) == (cost is None)
        if cost is not None:
            np.testing.assert_array_equal(g["cost"], cost)
        assert set(g["extras"]) == set(ro.extras)
        for key, value in ro.extras.items():
            np.testing.assert_array_equal(g["extras"][key], value)
            assert g["extras"][key].dtype.kind == value.dtype.kind
    assert got[2]["policy_iteration"] == 0
    assert [g["kind"] for g in r.rollouts(kind="eval")] == ["eval"]
    assert r.rollouts(iteration=1) == []

    # Independent oracle: the mcap library directly.
    raw = raw_messages(w.run_dir / "iter_000.mcap")
    steps = [strict_json(m.data) for s, c, m in raw if c.topic == "/rollout/step"]
    train = [s for s in steps if s["kind"] == "train"]
    ro = written["rollouts"][0]
    np.testing.assert_array_equal(np.array([s["x"] for s in train]), ro.x)
    np.testing.assert_array_equal(np.array([s["u"] for s in train[:-1]]), ro.u)
    np.testing.assert_array_equal(np.array([[s["x_0"], s["x_1"], s["x_2"]] for s in train]), ro.x)
    np.testing.assert_array_equal(np.array([[s["u_0"], s["u_1"]] for s in train[:-1]]), ro.u)
    assert train[-1]["u"] is None and "u_0" not in train[-1] and "extras" not in train[-1]
    assert [s["step"] for s in train] == list(range(7))
    np.testing.assert_array_equal(np.array([s["cost"] for s in train]), written["costs"][0])
    eval_steps = [s for s in steps if s["kind"] == "eval"]
    assert "cost" not in eval_steps[0] and eval_steps[-1]["status"] == "ball_off_plate"
    summaries = [strict_json(m.data) for s, c, m in raw if c.topic == "/rollout/summary"]
    assert summaries[0]["total_cost"] == pytest.approx(written["costs"][0].sum())
    assert summaries[1]["total_cost"] is None and summaries[1]["steps"] == 4
    by_topic = {}
    for s, c, m in raw:
        by_topic.setdefault(c.topic, []).append((s.name, strict_json(m.data)))
    assert len(by_topic["/scene"]) == len(by_topic["/tf"]) == 7
    assert {name for name, _ in by_topic["/scene"]} == {"foxglove.SceneUpdate"}
    assert {name for name, _ in by_topic["/tf"]} == {"foxglove.FrameTransform"}
    pred = [d for _, d in by_topic["/prediction"]]
    np.testing.assert_array_equal(np.array([d["mean"] for d in pred]), written["mean"])
    np.testing.assert_array_equal(np.array([d["cov"] for d in pred]).reshape(7, 3, 3), written["cov"])
    np.testing.assert_allclose(np.array([d["std"] for d in pred]),
                               np.sqrt(np.diagonal(written["cov"], axis1=1, axis2=2)), rtol=1e-15)
    assert [d for _, d in by_topic["/ilqr/iteration"]] == written["trace"]
    (_, traj), = by_topic["/ilqr/trajectory"]
    for key, value in written["plan"].items():
        np.testing.assert_array_equal(np.array(traj[key]), value)
    (_, policy), = by_topic["/policy"]
    assert policy["kind"] == "rbf" and np.array(policy["params"]["centres"]).shape == (4, 3)
    (_, gp), = by_topic["/gp"]
    assert gp["n_data"] == 12 and gp["jitter"] == 0.0

    # Reader messages and channel summary agree with the raw reader.
    ours = [(m.topic, m.data, m.log_time_ns) for m in r.messages(iteration=0)]
    assert sorted(ours, key=lambda x: x[2]) == ours
    assert sorted(map(repr, ours)) == sorted(repr((c.topic, strict_json(m.data), m.log_time)) for s, c, m in raw)
    counts = {(row["file"].name, row["topic"]): (row["schema"], row["count"]) for row in r.channel_summary()}
    assert counts[("iter_000.mcap", "/rollout/step")] == ("pirem.RolloutStep", 12)
    assert counts[("rollouts_000.mcap", "/rollout/summary")] == ("pirem.RolloutSummary", 1)
    assert sum(c for _, c in counts.values()) == len(raw) + len(raw_messages(w.run_dir / "rollouts_000.mcap"))
    assert r.summaries()[0]["iteration"] == 0

    # Every message of every file validates; the Foxglove schemas are the published ones.
    if not FOXGLOVE_REF.is_dir():
        pytest.skip(f"Foxglove reference schemas not found at {FOXGLOVE_REF}")
    assert sum(validate_file(p) for p in r.files()) == len(raw) + 8
    names = {s.name for s, _, _ in raw}
    assert {"foxglove.SceneUpdate", "foxglove.FrameTransform"} <= names


def test_nan_written_as_null_and_valid(tmp_path):
    rng = np.random.default_rng(1)
    ro = make_rollout(rng)
    ro.x[2, 1] = np.nan
    ro.x[3, 0] = np.inf
    ro.u[1, 0] = np.nan
    ro.extras["true_state"][0, 0] = np.nan
    cost = rng.random(7)
    cost[4] = np.nan
    scene = make_scene(rng)
    scene.ball_position[2] = np.nan
    scene.plate_tilt[3, 0] = np.nan
    w = RunWriter.create(tmp_path, SPEC, seed=0, name="nan")
    with w.iteration(0) as it:
        it.write_rollout(ro, cost=cost, scene=scene)
        it.write_prediction(np.full((2, 2), np.nan), np.full((2, 2, 2), np.inf), t=[0.0, 0.1])
    path = w.run_dir / "iter_000.mcap"
    raw = raw_messages(path)
    for _, _, m in raw:
        assert b"NaN" not in m.data and b"Infinity" not in m.data
    steps = [strict_json(m.data) for _, c, m in raw if c.topic == "/rollout/step"]
    assert steps[2]["x"][1] is None and steps[2]["x_1"] is None and steps[3]["x"][0] is None
    assert steps[1]["u"][0] is None and steps[4]["cost"] is None
    assert [strict_json(m.data)["total_cost"] for _, c, m in raw if c.topic == "/rollout/summary"] == [None]
    assert len([1 for _, c, _ in raw if c.topic == "/tf"]) == 6  # no transform for the NaN tilt
    scenes = [strict_json(m.data) for _, c, m in raw if c.topic == "/scene"]
    assert scenes[2]["deletions"] == [{"timestamp": scenes[2]["entities"][0]["timestamp"], "type": 0, "id": "ball"}]
    assert [e["id"] for e in scenes[2]["entities"]] == ["plate", "fence"]
    if FOXGLOVE_REF.is_dir():
        validate_file(path)
    got = RunReader(w.run_dir).rollouts()[0]
    expected_x = ro.x.copy()
    expected_x[3, 0] = np.nan  # inf is stored as null too
    np.testing.assert_array_equal(got["x"], expected_x)
    np.testing.assert_array_equal(got["u"], ro.u)
    np.testing.assert_array_equal(got["cost"], cost)
    np.testing.assert_array_equal(got["extras"]["true_state"], ro.extras["true_state"])


def test_nonfinite_values_are_counted_per_topic_in_the_summary(tmp_path):
    rng = np.random.default_rng(1)
    ro = make_rollout(rng)
    ro.x[2, 1] = np.nan           # in "x" and in the flat "x_1"
    ro.u[1, 0] = np.inf           # in "u" and "u_0"
    w = RunWriter.create(tmp_path, SPEC, seed=0, name="count")
    with w.iteration(0) as it:
        it.write_rollout(ro)
        it.write_ilqr_trace([{"iteration": 1, "cost": 1.0, "alpha": float("nan"), "accepted": False}])
        it.write_summary({"iteration": 0, "success": False, "real_rollouts": 1, "policy_search_s": 0.0,
                          "final_state": ro.x[-1], "final_cost": 1.0})
        assert it.nonfinite == {"/rollout/step": 4, "/ilqr/iteration": 1}
    (summary,) = RunReader(w.run_dir).summaries()
    assert summary["nonfinite_stored_as_null"] == {"/rollout/step": 4, "/ilqr/iteration": 1}


def test_overlaid_prediction_shares_the_rollout_time_axis(tmp_path):
    rng = np.random.default_rng(4)
    ro = make_rollout(rng)
    w = RunWriter.create(tmp_path, SPEC, seed=0, name="overlay")
    mean, cov = rng.standard_normal((7, 3)), np.tile(np.eye(3), (7, 1, 1))
    with w.iteration(1) as it:
        it.write_prediction(mean, cov, t=ro.t, overlay=True)
        it.write_rollout(ro)
    times = {}
    for _, channel, message in raw_messages(w.run_dir / "iter_001.mcap"):
        times.setdefault(channel.topic, []).append(message.log_time)
    start = 1 * 1_000_000_000_000
    expected = [start + round(t * 1e9) for t in ro.t]
    assert times["/prediction"] == expected and times["/rollout/step"] == expected
    validate_file(w.run_dir / "iter_001.mcap")


def _long_iteration(w, k, rng, rollouts=12):
    """An iteration file of several MCAP chunks: long rollouts with scenes."""
    with w.iteration(k) as it:
        for j in range(rollouts):
            it.write_rollout(make_rollout(rng, steps=150), episode=j, scene=make_scene(rng, steps=150))
        it.write_summary({"iteration": k, "success": False, "real_rollouts": k + 1, "policy_search_s": 0.1,
                          "final_state": [0.0, 0.0, 0.0], "final_cost": 1.0})


def test_a_truncated_file_is_read_up_to_the_damage_and_named(tmp_path):
    rng = np.random.default_rng(5)
    w = RunWriter.create(tmp_path, SPEC, seed=0, name="cut")
    _long_iteration(w, 0, rng)
    _long_iteration(w, 1, rng)
    path = w.run_dir / "iter_001.mcap"
    with open(path, "rb") as f:
        whole = len(list(make_reader(f).iter_messages()))
    os.truncate(path, path.stat().st_size // 2)
    r = RunReader(w.run_dir)
    assert r.iterations() == [0]
    ((damaged, reason),) = r.damaged_files().items()
    assert damaged == path and reason.startswith("truncated or corrupt MCAP file")
    recovered = [m for m in r.messages() if m.file == path]
    assert 0 < len(recovered) < whole                       # the intact chunks before the cut
    cut_rollouts = r.rollouts(iteration=1)
    assert 0 < len(cut_rollouts) < 12 and all(ro["x"].shape == (151, 3) for ro in cut_rollouts)
    assert len(r.rollouts(damaged=False)) == 12 and [s["iteration"] for s in r.summaries()] == [0]
    counts = {(c["file"].name, c["topic"]): c for c in r.channel_summary()}
    assert counts[("iter_001.mcap", "/rollout/step")]["damaged"]
    assert counts[("iter_000.mcap", "/rollout/step")]["count"] == 12 * 151
    os.truncate(path, 100)                                 # nothing but the header
    assert RunReader(w.run_dir).rollouts(iteration=1) == []


def test_set_aside_damaged_keeps_every_byte(tmp_path):
    rng = np.random.default_rng(6)
    w = RunWriter.create(tmp_path, SPEC, seed=0, name="aside")
    for k in range(3):
        _long_iteration(w, k, rng, rollouts=1)
    data = {k: (w.run_dir / f"iter_00{k}.mcap").read_bytes() for k in range(3)}
    os.truncate(w.run_dir / "iter_001.mcap", 100)
    moved = w.set_aside_damaged()
    assert [(a.name, b.name, why) for a, b, why in moved] == [
        ("iter_001.mcap", "iter_001.mcap.damaged", "damaged"), ("iter_002.mcap", "iter_002.mcap.superseded", "superseded")]
    assert w.finished_iterations() == [0] and RunReader(w.run_dir).damaged_files() == {}
    assert (w.run_dir / "iter_001.mcap.damaged").read_bytes() == data[1][:100]
    assert (w.run_dir / "iter_002.mcap.superseded").read_bytes() == data[2]
    assert w.set_aside_damaged() == []


def test_interrupted_extra_rollouts_keep_the_finished_episodes(tmp_path):
    rng = np.random.default_rng(7)
    w = RunWriter.create(tmp_path, SPEC, seed=0, name="ctrlc")
    assert w.next_rollouts_index() == 0
    with pytest.raises(KeyboardInterrupt):
        with w.extra_rollouts() as it:
            it.write_rollout(make_rollout(rng), kind="eval", episode=0)
            it.write_rollout(make_rollout(rng), kind="eval", episode=1)
            raise KeyboardInterrupt
    assert [r["episode"] for r in RunReader(w.run_dir).rollouts(kind="eval")] == [0, 1]
    assert RunReader(w.run_dir).damaged_files() == {} and w.next_rollouts_index() == 1
    with pytest.raises(KeyboardInterrupt):              # an iteration file is not kept half-written
        with w.iteration(0) as it:
            it.write_rollout(make_rollout(rng))
            raise KeyboardInterrupt
    assert w.finished_iterations() == []


CRASH_SCRIPT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import numpy as np
    from pirem.store import RunWriter
    from pirem.systems.base import Rollout
    w = RunWriter.open(Path(sys.argv[1]))
    rng = np.random.default_rng(0)
    ro = Rollout(x=rng.standard_normal((11, 2)), u=rng.standard_normal((10, 1)), t=np.arange(11) * 0.1)
    for k in range(3):
        with w.iteration(k) as it:
            it.write_rollout(ro)
            it.write_summary({"iteration": k, "success": False, "real_rollouts": k + 1,
                              "policy_search_s": 0.1, "final_state": ro.x[-1], "final_cost": 1.0})
            if k == 2:
                Path(sys.argv[2]).write_text("in iteration 2")
                time.sleep(60)
""")


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_keeps_finished_iterations(tmp_path):
    w = RunWriter.create(tmp_path, SPEC, seed=3, name="crash")
    flag = tmp_path / "in_iteration_2"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", CRASH_SCRIPT, str(w.run_dir), str(flag)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while not flag.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "child never reached iteration 2"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert (w.run_dir / "iter_002.mcap.tmp").exists()
    r = RunReader(w.run_dir)
    assert r.iterations() == [0, 1]
    assert [p.name for p in r.files()] == ["meta.mcap", "iter_000.mcap", "iter_001.mcap"]
    assert [s["iteration"] for s in r.summaries()] == [0, 1]
    assert len(r.rollouts()) == 2
    reopened = RunWriter.open(w.run_dir)
    assert not (w.run_dir / "iter_002.mcap.tmp").exists()
    assert reopened.finished_iterations() == [0, 1] and reopened.seed == 3 and reopened.spec == SPEC


def test_exception_in_iteration_leaves_no_file(tmp_path):
    rng = np.random.default_rng(2)
    w = RunWriter.create(tmp_path, SPEC, seed=0)
    with pytest.raises(RuntimeError, match="boom"):
        with w.iteration(0) as it:
            it.write_rollout(make_rollout(rng))
            raise RuntimeError("boom")
    assert sorted(p.name for p in w.run_dir.iterdir()) == ["meta.mcap"]
    assert w.finished_iterations() == []
    with pytest.raises(StoreError, match="closed"):
        it.write_policy({"kind": "rbf", "params": {}})
    with w.iteration(0) as it:
        it.write_policy({"kind": "rbf", "params": {}})
    assert w.finished_iterations() == [0]
    with pytest.raises(StoreError, match="already exists"):
        with w.iteration(0):
            pass


def test_errors_name_the_path(tmp_path):
    plain = tmp_path / "not_a_run"
    plain.mkdir()
    with pytest.raises(StoreError, match=str(plain)):
        RunWriter.open(plain)
    missing = tmp_path / "missing"
    with pytest.raises(StoreError, match=str(missing)):
        RunReader(missing)
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"not an mcap file")
    with pytest.raises(StoreError, match=str(bogus)):
        list(RunReader(bogus).messages())
    w = RunWriter.create(tmp_path, SPEC, seed=0, name="x")
    with w.iteration(0) as it:
        with pytest.raises(StoreError, match="unknown schema"):
            it.write("/a", "pirem.Nope", {})
        it.write("/a", "pirem.Policy", {"kind": "k", "params": {}}, log_time_ns=10)
        with pytest.raises(StoreError, match="already carries"):
            it.write("/a", "pirem.GpSnapshot", {"kind": "k", "n_data": 0, "log_hyp": [], "nlml": 0.0})
        with pytest.raises(StoreError, match="precedes"):
            it.write("/a", "pirem.Policy", {"kind": "k", "params": {}}, log_time_ns=5)
        with pytest.raises(ValueError, match="lacks"):
            it.write_gp_snapshot({"kind": "exact"})


def test_create_suffix_single_file_and_tmp_cleanup(tmp_path):
    a = RunWriter.create(tmp_path, SPEC, seed=1, name="same")
    b = RunWriter.create(tmp_path, SPEC, seed=1, name="same")
    assert (a.run_dir.name, b.run_dir.name) == ("same", "same-1")
    with pytest.raises(StoreError, match="plain folder name"):
        RunWriter.create(tmp_path, SPEC, seed=1, name="../escape")
    with a.iteration(3) as it:
        it.write_rollout(make_rollout(np.random.default_rng(3)))
    for _ in range(2):
        with a.extra_rollouts() as it:
            it.write_rollout(make_rollout(np.random.default_rng(4)), kind="replay")
    assert sorted(p.name for p in a.run_dir.glob("rollouts_*")) == ["rollouts_000.mcap", "rollouts_001.mcap"]
    single = RunReader(a.run_dir / "iter_003.mcap")
    assert single.metadata() == {} and single.iterations() == [3]
    assert {m.iteration for m in single.messages()} == {3}
    assert RunReader(a.run_dir / "meta.mcap").metadata()["run"]["seed"] == 1
    (a.run_dir / "iter_004.mcap.tmp").write_bytes(b"partial")
    assert RunReader(a.run_dir).iterations() == [3]
    RunWriter.open(a.run_dir)
    assert not list(a.run_dir.glob("*.tmp"))


def test_chunks_are_zstd(tmp_path):
    w = RunWriter.create(tmp_path, SPEC, seed=0)
    with w.iteration(0) as it:
        it.write_rollout(make_rollout(np.random.default_rng(5), steps=50), scene=make_scene(np.random.default_rng(6), 50))
    with open(w.run_dir / "iter_000.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.compressed_size < c.uncompressed_size for c in summary.chunk_indexes)


def test_foxglove_scene_geometry():
    rng = np.random.default_rng(7)
    scene = make_scene(rng)
    for step in range(scene.steps):
        tf = frame_transform(scene, step, 1_500_000_123)
        assert tf["timestamp"] == {"sec": 1, "nsec": 500_000_123}
        assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "plate")
        q = np.array([tf["rotation"][k] for k in "xyzw"])
        # extrinsic rotation about world x, then world y
        ref = Rotation.from_euler("YX", [scene.plate_tilt[step][0], -scene.plate_tilt[step][1]]).as_quat()
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12
    update = scene_update(scene, 2, 0)
    entities = {e["id"]: e for e in update["entities"]}
    assert entities["plate"]["frame_id"] == entities["fence"]["frame_id"] == "plate"
    assert entities["ball"]["frame_id"] == "world"
    assert len(entities["fence"]["cubes"]) == 4 and len(entities["plate"]["cubes"]) == 1
    plate_size = entities["plate"]["cubes"][0]["size"]
    assert (plate_size["x"], plate_size["y"]) == (1.6, 1.8)
    sphere = entities["ball"]["spheres"][0]
    np.testing.assert_array_equal([sphere["pose"]["position"][k] for k in "xyz"], scene.ball_position[2])
    assert sphere["size"] == {"x": 0.2, "y": 0.2, "z": 0.2}
    if not FOXGLOVE_REF.is_dir():
        pytest.skip(f"Foxglove reference schemas not found at {FOXGLOVE_REF}")
    jsonschema.validate(update, json.loads((FOXGLOVE_REF / "SceneUpdate.json").read_text()))
    jsonschema.validate(tf, json.loads((FOXGLOVE_REF / "FrameTransform.json").read_text()))


def test_ctrl_c_inside_interrupts_held_waits_for_the_block():
    from pirem.store.writer import interrupts_held

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)   # whatever the runner inherited
    try:
        done = []
        with pytest.raises(KeyboardInterrupt):
            with interrupts_held():
                os.kill(os.getpid(), signal.SIGINT)     # delivered now, held until the block ends
                done.append("rest of the record")
        assert done == ["rest of the record"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        # nested: the outer block holds it until its own end
        done = []
        with pytest.raises(KeyboardInterrupt):
            with interrupts_held():
                with interrupts_held():
                    os.kill(os.getpid(), signal.SIGINT)
                done.append("after the inner block")
        assert done == ["after the inner block"]
    finally:
        signal.signal(signal.SIGINT, previous)
