"""The KUKA arm in the Foxglove scene: link frames on /tf against PyBullet's forward kinematics."""
from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pybullet as p
import pytest

from pirem.algorithms import build_experiment, train
from pirem.algorithms.build import scene_function
from pirem.spec import load_spec
from pirem.store import RunReader, RunWriter
from pirem.systems.bullet.iiwa import arm_geometry, quaternion_of, urdf_path

DATA = Path(__file__).resolve().parent / "data"
KUKA_TINY = DATA / "kuka-tiny.yaml"


def _rotation(quat: dict) -> np.ndarray:
    return np.asarray(p.getMatrixFromQuaternion([quat["x"], quat["y"], quat["z"], quat["w"]])).reshape(3, 3)


@pytest.fixture(scope="module")
def kuka_run(tmp_path_factory) -> Path:
    spec = load_spec(KUKA_TINY).model_copy(update={"stop": load_spec(KUKA_TINY).stop.model_copy(
        update={"max_rollouts": 1})})
    writer = RunWriter.create(tmp_path_factory.mktemp("runs"), spec.model_dump(mode="json"), spec.seed, name="kuka")
    exp = build_experiment(spec)
    try:
        train(exp, writer, None, scene_function(spec))
    finally:
        exp.plant.close()
    return writer.run_dir


@pytest.mark.fast
def test_forward_kinematics_matches_pybullet_at_random_angles():
    geometry = arm_geometry(0.04)
    q = np.random.default_rng(0).uniform(-2.0, 2.0, size=(20, 7))
    pos, rot = geometry.link_poses(q)
    client = p.connect(p.DIRECT)
    try:
        arm = p.loadURDF(str(urdf_path()), [0, 0, 0], useFixedBase=True, physicsClientId=client)
        for b in range(len(q)):
            for j in range(7):
                p.resetJointState(arm, j, q[b, j], physicsClientId=client)
            for j in range(7):   # joint j moves link j + 1
                state = p.getLinkState(arm, j, computeForwardKinematics=True, physicsClientId=client)
                np.testing.assert_allclose(pos[b, j + 1], state[4], atol=1e-6)
                rot_ref = np.asarray(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                np.testing.assert_allclose(rot[b, j + 1], rot_ref, atol=1e-6)
    finally:
        p.disconnect(client)
    # quaternions round-trip through PyBullet's own conversion
    quat = quaternion_of(rot.reshape(-1, 3, 3))
    back = np.array([p.getMatrixFromQuaternion(qq) for qq in quat]).reshape(-1, 3, 3)
    np.testing.assert_allclose(back, rot.reshape(-1, 3, 3), atol=1e-12)


def test_kuka_scene_draws_the_arm_at_pybullet_link_poses(kuka_run):
    reader = RunReader(kuka_run)
    rollout = reader.rollouts(iteration=0, kind="train")[0]
    q = np.asarray(rollout["extras"]["joint_angles"])
    origin = np.asarray(rollout["extras"]["plate_position"])
    steps = len(q) + 1
    tfs = [m.data for m in reader.messages("/tf", iteration=0)]
    links = arm_geometry(0.04).links
    # per step: the plate frame, then the eight link frames, for both episodes of the iteration
    assert len(tfs) == 2 * steps * (1 + len(links))
    first = tfs[: steps * (1 + len(links))]
    schema = json.loads((DATA / "foxglove" / "FrameTransform.json").read_text())
    client = p.connect(p.DIRECT)
    worst = 0.0
    try:
        arm = p.loadURDF(str(urdf_path()), [0, 0, 0], useFixedBase=True, physicsClientId=client)
        for s in range(1, steps):
            frames = {t["child_frame_id"]: t for t in first[s * 9:(s + 1) * 9]}
            assert set(frames) == {"plate", *links}
            for j in range(7):
                p.resetJointState(arm, j, q[s - 1, j], physicsClientId=client)
            for j in range(7):
                state = p.getLinkState(arm, j, computeForwardKinematics=True, physicsClientId=client)
                tf = frames[links[j + 1]]
                jsonschema.validate(tf, schema)
                assert tf["parent_frame_id"] == "world"
                got = np.array([tf["translation"][k] for k in "xyz"]) + origin[s - 1]
                worst = max(worst, float(np.max(np.abs(got - np.asarray(state[4])))))
                rot_ref = np.asarray(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                np.testing.assert_allclose(_rotation(tf["rotation"]), rot_ref, atol=1e-4)
            # the plate sits on the flange: the flange's tube ends at the plate's top centre
            flange = frames[links[-1]]
            tip = (np.array([flange["translation"][k] for k in "xyz"])
                   + _rotation(flange["rotation"]) @ arm_geometry(0.04).tubes[-1])
            np.testing.assert_allclose(tip, 0.0, atol=1e-3)
            np.testing.assert_allclose(_rotation(flange["rotation"]), _rotation(frames["plate"]["rotation"]),
                                       atol=2e-3)
    finally:
        p.disconnect(client)
    assert worst < 1e-3
    # every link is an entity locked to its frame; the scene is valid for Foxglove's published schema
    scene = next(reader.messages("/scene", iteration=0)).data
    jsonschema.validate(scene, json.loads((DATA / "foxglove" / "SceneUpdate.json").read_text()))
    arm_entities = {e["id"]: e for e in scene["entities"] if e["id"].startswith("arm/")}
    assert set(arm_entities) == {f"arm/{name}" for name in links}
    assert all(e["frame_locked"] and e["frame_id"] == e["id"][4:] and len(e["cylinders"]) == 1
               for e in arm_entities.values())
