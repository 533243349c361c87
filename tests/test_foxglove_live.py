"""The live view: a Foxglove WebSocket client on loopback receives what the run stores."""
from __future__ import annotations

import base64
import io
import json
import socket
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from pirem.algorithms import build_experiment, train
from pirem.algorithms.build import scene_function
from pirem.spec import load_spec
from pirem.store import RunWriter
from pirem.store.layouts import BAND_TOPIC
from pirem.store.live import LIVE_TOPICS, LiveView, is_loopback
from pirem.store.writer import IterationWriter
from pirem.systems.base import Rollout

from .cli_runner import run_cli as pirem
from .foxglove_ws import FoxgloveClient

DATA = Path(__file__).resolve().parent / "data"
KUKA_TINY = DATA / "kuka-tiny.yaml"


def stored_messages(run_dir: Path) -> dict[str, list[tuple[int, bytes]]]:
    """``topic -> [(log_time, data)]`` of every data file of a run, read with the mcap library."""
    out: dict[str, list] = {}
    for path in sorted(run_dir.glob("iter_*.mcap")):
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
                out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A two-iteration KUKA run trained while a loopback client watches the live view."""
    spec = load_spec(KUKA_TINY)
    view = LiveView(port=0, pace=0.0)
    client = FoxgloveClient("127.0.0.1", view.port)
    try:
        client.wait_for_channels(set(LIVE_TOPICS))
        writer = RunWriter.create(tmp_path_factory.mktemp("runs"), spec.model_dump(mode="json"), spec.seed,
                                  name="live", observer=view.observe)
        exp = build_experiment(spec)
        try:
            train(exp, writer, view.progress, scene_function(spec))
        finally:
            exp.plant.close()
        assert view.drain(timeout_s=20.0)
        expected = sum(len(v) for v in stored_messages(writer.run_dir).values())
        for _ in range(500):     # the last frames are on their way through loopback
            if sum(len(client.received.messages[t]) for t in LIVE_TOPICS if t not in ("/pirem/progress", "/log")) \
                    >= expected:
                break
            client._closed.wait(0.01)
    finally:
        client.close()
        view.close()
    return writer.run_dir, client.received, view


def test_client_receives_every_stored_message_of_the_run(live_run):
    run_dir, received, view = live_run
    assert not view.failures
    stored = stored_messages(run_dir)
    assert {"/scene", "/tf", "/prediction", "/gp", "/iteration/summary", "/rollout/step"} <= set(stored)
    for topic, messages in stored.items():
        got = received.messages[topic]
        assert [t for t, _ in got] == [t for t, _ in messages], topic
        if LIVE_TOPICS[topic].startswith("pirem."):          # JSON: the very bytes of the file
            assert [d for _, d in got] == [d for _, d in messages], topic
    channels = {c["topic"]: c for c in received.channels.values()}
    assert channels["/scene"]["encoding"] == "protobuf" and channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/prediction"]["encoding"] == "json"
    assert channels["/prediction"]["schemaName"] == "pirem.Prediction"
    # progress: plan, rollout, evaluation, done for each of the two iterations
    progress = [json.loads(d) for _, d in received.messages["/pirem/progress"]]
    assert [(p["iteration"], p["stage"]) for p in progress] == [
        (k, s) for k in (0, 1) for s in ("plan", "rollout", "evaluation", "done")]
    assert progress[-1]["real_rollouts"] == 2
    assert len(received.messages["/log"]) == len(progress)


def test_scene_payloads_decode_with_the_advertised_official_schema(live_run):
    """The protobuf scene decodes, with the FileDescriptorSet the server advertises, to the stored JSON."""
    pb = pytest.importorskip("google.protobuf")
    from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory

    run_dir, received, _ = live_run
    channels = {c["topic"]: c for c in received.channels.values()}
    stored = stored_messages(run_dir)
    for topic, name in (("/scene", "foxglove.SceneUpdate"), ("/tf", "foxglove.FrameTransform")):
        fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channels[topic]["schema"]))
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
        for (_, payload), (_, data) in zip(received.messages[topic], stored[topic]):
            got = json_format.MessageToDict(cls.FromString(payload), preserving_proto_field_name=True)
            want = json.loads(data)
            if topic == "/tf":
                for key in ("x", "y", "z"):
                    assert got["translation"].get(key, 0.0) == pytest.approx(want["translation"][key], abs=1e-12)
                assert got["child_frame_id"] == want["child_frame_id"]
            else:
                assert [e["id"] for e in got.get("entities", [])] == [e["id"] for e in want["entities"]]
                ball = [e for e in want["entities"] if e["id"] == "ball"]
                if ball:
                    pos = [e for e in got["entities"] if e["id"] == "ball"][0]["spheres"][0]["pose"]["position"]
                    want_pos = ball[0]["spheres"][0]["pose"]["position"]
                    assert [pos.get(k, 0.0) for k in "xyz"] == pytest.approx([want_pos[k] for k in "xyz"], abs=1e-12)
    assert pb is not None


@pytest.mark.fast
def test_observer_leaves_the_stored_file_byte_identical():
    """The same messages written with and without a live view give the same bytes."""
    rng = np.random.default_rng(3)
    rollout = Rollout(x=rng.standard_normal((7, 3)), u=rng.standard_normal((6, 1)), t=np.arange(7) * 0.025,
                      extras={"true_state": rng.standard_normal((6, 3))})
    mean = rng.standard_normal((7, 3))
    seen, files = [], []
    for observer in (None, lambda *message: seen.append(message)):
        buffer = io.BytesIO()
        it = IterationWriter(buffer, 0, 0, observer)
        it.write_prediction(mean, np.tile(np.eye(3), (7, 1, 1)), t=rollout.t, overlay=True)
        it.write_rollout(rollout, cost=np.arange(7.0))
        it.close()
        files.append(buffer.getvalue())
    assert files[0] == files[1]
    assert [m[0] for m in seen] == ["/prediction"] * 7 + ["/rollout/step"] * 7 + ["/rollout/summary"]
    stored = [m.data for _, _, m in make_reader(io.BytesIO(files[0])).iter_messages(log_time_order=False)]
    assert [m[3] for m in seen] == stored


@pytest.mark.fast
def test_bad_live_options_are_one_line_and_exit_2(tmp_path):
    from typer.testing import CliRunner

    from cli.main import app

    def run(*args):
        return CliRunner().invoke(app, [str(a) for a in args])

    res = run("train", KUKA_TINY, "--out", tmp_path, "--port", "9100")
    assert res.exit_code == 2 and res.stderr.strip() == "error: --port and --live-host set up the live view: add --live"
    res = run("train", KUKA_TINY, "--out", tmp_path, "--live", "--workers", "2")
    assert res.exit_code == 2 and "--workers" in res.stderr and res.exception.__class__ is SystemExit
    res = run("rollout", tmp_path / "missing", "--live-host", "0.0.0.0")
    assert res.exit_code == 2 and "add --live" in res.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        res = run("train", KUKA_TINY, "--out", tmp_path, "--live", "--port", busy.getsockname()[1])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1 and "cannot serve" in res.stderr
    assert not any(tmp_path.iterdir())   # nothing was trained
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.7")


def test_stored_files_are_the_same_with_and_without_live(tmp_path):
    """``pirem train --live`` stores the messages a run without the live view stores: same files,
    topics, log times and content (wall-clock timings aside)."""
    spec = load_spec(KUKA_TINY)
    writer = RunWriter.create(tmp_path / "plain", spec.model_dump(mode="json"), spec.seed, name="plain")
    exp = build_experiment(spec)
    try:
        train(exp, writer, None, scene_function(spec))
    finally:
        exp.plant.close()
    res = pirem("train", KUKA_TINY, "--out", tmp_path / "live", "--live", "--port", free_port())
    assert res.returncode == 0, res.stderr
    assert "live view: open ws://127.0.0.1:" in res.stderr
    (live_dir,) = (tmp_path / "live").iterdir()
    a, b = stored_messages(writer.run_dir), stored_messages(live_dir)
    assert sorted(p.name for p in writer.run_dir.iterdir()) == sorted(p.name for p in live_dir.iterdir())
    assert a.keys() == b.keys() and sum(map(len, a.values())) > 500
    for topic in a:
        assert [t for t, _ in a[topic]] == [t for t, _ in b[topic]], topic
        for (_, x), (_, y) in zip(a[topic], b[topic]):
            assert _without_clock(json.loads(x)) == _without_clock(json.loads(y)), topic


def _without_clock(obj):
    """``obj`` without the wall-clock timings (keys ending in ``_s`` or naming a time)."""
    if isinstance(obj, dict):
        return {k: _without_clock(v) for k, v in obj.items()
                if not (k.endswith("_s") or k in ("time", "elapsed", "seconds", "wall_s"))}
    if isinstance(obj, list):
        return [_without_clock(v) for v in obj]
    return obj


def test_layout_written_for_the_run_names_only_its_topics(live_run, tmp_path):
    from .test_foxglove_layouts import layout_topics

    run_dir, _, _ = live_run
    res = pirem("replay", run_dir, "--layout", tmp_path / "layout.json")
    assert res.returncode == 0, res.stderr
    layout = json.loads((tmp_path / "layout.json").read_text())
    topics = layout_topics(layout)
    assert {"/scene", "/prediction", "/ilqr/iteration", "/gp", "/iteration/summary", "/rollout/step"} <= topics
    assert topics - {BAND_TOPIC} <= set(stored_messages(run_dir))
