"""The ball-and-plate iLQR experiments end to end, with Foxglove scenes validated."""
import json
from pathlib import Path

import jsonschema
import numpy as np
from pirem.spec import spec_data
import pytest

from .cli_runner import run_cli as pirem

ROOT = Path(__file__).resolve().parents[1]
FOXGLOVE = Path(__file__).resolve().parent / "data" / "foxglove"  # Foxglove's published JSON schemas


#: control steps of the test runs (the study's 160 shortened: every step publishes the same messages)
HORIZON = 60


@pytest.fixture(scope="module")
def trained_runs(tmp_path_factory):
    """``dims`` -> the run folder of ``pirem train`` on the study's iLQR spec, trained once per
    module (the tests only read it)."""
    runs = {}

    def run_of(dims: str) -> Path:
        if dims not in runs:
            folder = tmp_path_factory.mktemp(f"ilqr-{dims}")
            res = pirem("train", training_rollout_only(dims, folder), "--out", folder / "runs")
            assert res.returncode == 0, res.stderr
            (runs[dims],) = [p for p in (folder / "runs").iterdir() if p.is_dir()]
        return runs[dims]

    return run_of


@pytest.mark.parametrize("dims", ["1d", "2d"])
def test_ilqr_experiment_runs_and_publishes_valid_scenes(trained_runs, dims):
    from pirem.store import RunReader

    reader = RunReader(trained_runs(dims))
    (rollout,) = reader.rollouts(kind="train")
    assert rollout["status"] == "ok" and np.asarray(rollout["u"]).shape[0] == HORIZON
    schemas = {name: json.loads((FOXGLOVE / f"{name}.json").read_text()) for name in ("SceneUpdate", "FrameTransform")}
    counts = {"/scene": 0, "/tf": 0}
    for msg in reader.messages():
        if msg.topic in counts:
            kind = "SceneUpdate" if msg.topic == "/scene" else "FrameTransform"
            assert msg.schema_name == f"foxglove.{kind}"
            jsonschema.validate(msg.data, schemas[kind])
            counts[msg.topic] += 1
    assert counts == {"/scene": HORIZON + 1, "/tf": HORIZON + 1}
    # the ball in the scene is where the plant measured it (true position, world frame)
    scenes = [m.data for m in reader.messages("/scene")]
    ball = [e for e in scenes[-1]["entities"] if e["id"] == "ball"][0]
    centre = ball["spheres"][0]["pose"]["position"]
    np.testing.assert_allclose([centre["x"], centre["y"], centre["z"]], rollout["extras"]["ball_position"][-1], atol=1e-9)


def training_rollout_only(dims: str, tmp_path: Path) -> Path:
    """The study's iLQR spec of ``dims`` without its evaluation episodes (the training rollout
    alone), ``HORIZON`` steps long."""
    import yaml

    data = spec_data(ROOT / "experiments" / f"ball_plate_{dims}" / "ilqr.yaml").data
    data["horizon"] = HORIZON
    data["stop"].update(evaluation_episodes=0)
    data["stop"]["success"]["judged_by"] = "rollout"
    spec = tmp_path / "ilqr.yaml"
    spec.write_text(yaml.safe_dump(data))
    return spec


def test_replay_renders_frames_offscreen(trained_runs, tmp_path):
    res = pirem("replay", trained_runs("1d"), "--frames", tmp_path / "frames")
    assert res.returncode == 0, res.stderr
    frames = sorted((tmp_path / "frames").glob("frame_*.png"))
    assert len(frames) == HORIZON + 1
    import matplotlib.image as mpimg

    first, last = mpimg.imread(frames[0]), mpimg.imread(frames[-1])
    assert first.shape[:2] == (360, 480)
    assert np.abs(first - last).max() > 0.1      # the ball moved between the first and last frame
    res = pirem("replay", ROOT / "runs", "--gui")
    assert res.returncode == 2


def test_replay_of_pendulum_run_refuses_rendering(tmp_path):
    res = pirem("train", ROOT / "experiments" / "pendulum" / "ilqr.yaml", "--out", tmp_path)
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    res = pirem("replay", run, "--frames", tmp_path / "f")
    assert res.returncode == 2 and "ball-and-plate" in res.stderr
