"""The plant protocol on loopback (docs/plant-protocol.md): a served plant against the embedded one.

Every server here listens on 127.0.0.1 and is stopped by the test that started it; every wait
is bounded.  The oracle is the embedded plant of the same spec, stepped sequentially with the
controls the served plant reports it applied, and closed forms of the limits.
"""
from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml
import zenoh

from cli.plant import free_endpoint
from pirem.remote.server import PlantServer, PlantService, levelling_controls, limits_for
from pirem.spec import load_spec, spec_data
from pirem.store import RunReader
from pirem.store.plant_log import PlantLog
from pirem.store.schemas import SCHEMA_DIR
from pirem.systems import RemotePlant, control_limit, make_system, run_episode
from pirem.systems import plant_protocol as pr
from pirem.systems.remote_plant import PolicyTooSlow, RemotePlantError

from .cli_runner import ROOT, run_cli

PENDULUM = ROOT / "experiments/pendulum/pilco.yaml"
PLATE_1D = ROOT / "experiments/ball_plate_1d/pilco.yaml"     # rigid ball, fenced plate


def _spec(path: Path, **update):
    return load_spec(path).model_copy(update=update)


@contextmanager
def served(spec, realtime: bool = False, token: str = "", tilt_max_deg: float = 20.0, silence_timeout_s: float = 1.0):
    """A PlantServer of ``spec``'s embedded plant on a free loopback port, and its service."""
    plant, _ = make_system(spec)
    service = PlantService(plant, pr.served_system(spec), limits_for(spec, tilt_max_deg), realtime, token,
                           silence_timeout_s)
    address = free_endpoint()
    with PlantServer(service, address):
        yield address, service


def _wave(u_max):
    return lambda x, t: u_max * np.sin(0.3 * t + 0.5)


def _embedded_episode(spec, policy, seed):
    plant, _ = make_system(spec)
    try:
        u_max = control_limit(spec)
        return run_episode(plant, policy, spec.horizon, np.random.default_rng(seed), -u_max, u_max)
    finally:
        plant.close()


@pytest.mark.fast
def test_schema_files_are_the_message_models_and_validate_their_messages():
    """The stored schema files are the models' schemas, and real messages validate against them."""
    for name in pr.SCHEMAS:
        assert (SCHEMA_DIR / f"{name}.json").read_text() == pr.schema_text(name), name
    obs = pr.Observation(episode=0, step=1, t=0.1, stamp_s=0.1, x=[1.0, float("nan")], applied=[0.5],
                         info=pr.plain({"true_state": np.array([1.0, np.nan]), "fence_contact": np.bool_(False)}))
    reset = pr.ResetRequest(rng=pr.plain(np.random.default_rng([3, 1]).bit_generator.state))
    for name, message in (("pirem.PlantObservation", obs), ("pirem.PlantReset", reset),
                          ("pirem.PlantCommand", pr.StepRequest(episode=0, step=0, u=[1.0])),
                          ("pirem.PlantError", pr.ErrorReply(code="range", message="u"))):
        jsonschema.validate(json.loads(pr.encode(message)), json.loads((SCHEMA_DIR / f"{name}.json").read_text()))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"episode": 0, "step": 0, "u": [1.0], "extra": 1},
                            json.loads((SCHEMA_DIR / "pirem.PlantCommand.json").read_text()))


@pytest.mark.fast
@pytest.mark.parametrize("path", [PENDULUM, PLATE_1D], ids=["pendulum", "plate_1d_rigid"])
def test_served_unpaced_equals_embedded(path):
    """Same seed, same policy: the served plant's rollout is the embedded one, bit for bit."""
    spec = _spec(path, horizon=60)
    u_max = control_limit(spec)
    policy = _wave(u_max)
    with served(spec) as (address, service):
        plant = RemotePlant(address)
        try:
            remote = run_episode(plant, policy, spec.horizon, np.random.default_rng([7, 2]), -u_max, u_max)
        finally:
            plant.close()
    local = _embedded_episode(spec, policy, [7, 2])
    assert remote.status == local.status == "ok" and remote.steps == local.steps == 60
    np.testing.assert_array_equal(remote.x, local.x)
    np.testing.assert_array_equal(remote.u, local.u)
    for name, values in local.extras.items():
        np.testing.assert_array_equal(remote.extras[name], values, err_msg=name)
    assert not remote.extras["late"].any() and not remote.extras["clipped"].any()
    assert service.counts.steps == 60 and service.counts.rejected == 0


@pytest.mark.fast
def test_a_plant_log_holds_the_protocol_messages_under_their_schemas(tmp_path):
    """``--record``: every valid request (token left out) and every reply, readable by the store,
    each validating against its stored schema; the step replies are the client's rollout."""
    spec = _spec(PENDULUM, horizon=15)
    u_max = control_limit(spec)
    plant, _ = make_system(spec)
    service = PlantService(plant, pr.served_system(spec), limits_for(spec, 20.0), token="tk")
    log = PlantLog(tmp_path / "plant.mcap")
    address = free_endpoint()
    with PlantServer(service, address, log.record):
        client = RemotePlant(address, token="tk")
        rollout = run_episode(client, _wave(u_max), spec.horizon, np.random.default_rng(4), -u_max, u_max)
        client.close()
        with raw_session(address) as session:
            _query(session, "step", b"garbage")
    log.close()
    reader = RunReader(tmp_path / "plant.mcap")
    messages = list(reader.messages())
    topics = [m.topic for m in messages]
    assert topics.count("/plant/step") == topics.count("/plant/step/reply") == 15
    assert topics.count("/plant/step/error") == 1                            # the garbage: its reply only
    assert topics.count("/plant/reset") == topics.count("/plant/reset/reply") == 1
    for m in messages:
        jsonschema.validate(m.data, json.loads((SCHEMA_DIR / f"{m.schema_name}.json").read_text()))
        assert "token" not in m.data
    replies = [m.data for m in messages if m.topic == "/plant/step/reply"]
    np.testing.assert_array_equal([r["x"] for r in replies], rollout.x[1:])
    assert [m.data["code"] for m in messages if m.topic == "/plant/step/error"] == ["malformed"]
    sent = [m.data["u"] for m in messages if m.topic == "/plant/step"]
    np.testing.assert_array_equal(sent, rollout.u)


def _pendulum_remote_spec(tmp_path: Path, address: str, **changes) -> Path:
    data = spec_data(PENDULUM).data
    data["system"]["remote"] = {"address": address, "reply_timeout_s": 1.0, "connect_timeout_s": 5.0}
    data.update(changes)
    path = tmp_path / "remote.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


PLATE_ILQR = ROOT / "experiments/ball_plate_1d_sponge/ilqr.yaml"
#: Short iLQR runs (one plan, a train rollout and an evaluation): the pendulum, the 1D rigid plate.
TRAIN_CASES = {
    "pendulum": (PENDULUM, {}, dict(
        algorithm="ilqr", horizon=30, stop={"max_rollouts": 1, "evaluation_episodes": 1},
        cost={"kind": "quadratic", "Q": [0.1, 1.0], "R": [0.01], "Qf": [1.0, 10.0]}, ilqr={"max_iter": 20})),
    "plate_1d_rigid": (PLATE_ILQR, {"ball": "rigid"}, dict(
        horizon=60, stop={"max_rollouts": 1, "evaluation_episodes": 1}, ilqr={"max_iter": 20})),
}


@pytest.mark.parametrize("case", ["pendulum", pytest.param("plate_1d_rigid", marks=pytest.mark.slow)])
def test_train_on_a_served_plant_stores_the_embedded_rollouts(tmp_path, case):
    """``pirem train`` with ``system.remote`` (served unpaced) stores the rollouts ``pirem train``
    stores embedded for the same seed."""
    path, system, changes = TRAIN_CASES[case]
    data = spec_data(path).data
    data["system"].update(system)
    data.update(changes)
    (tmp_path / "embedded.yaml").write_text(yaml.safe_dump(data))
    spec = load_spec(tmp_path / "embedded.yaml")
    with served(spec) as (address, service):
        remote_data = {**data, "system": {**data["system"], "remote": {"address": address}}}
        (tmp_path / "remote.yaml").write_text(yaml.safe_dump(remote_data))
        res = run_cli("train", tmp_path / "remote.yaml", "--out", tmp_path / "remote", timeout=120)
    assert res.returncode == 0, res.stderr
    res = run_cli("train", tmp_path / "embedded.yaml", "--out", tmp_path / "embedded", timeout=120)
    assert res.returncode == 0, res.stderr
    remote = RunReader(next((tmp_path / "remote").iterdir())).rollouts()
    local = RunReader(next((tmp_path / "embedded").iterdir())).rollouts()
    assert [r["kind"] for r in remote] == [r["kind"] for r in local] == ["train", "eval"]
    for a, b in zip(remote, local):
        assert a["status"] == b["status"] and len(a["u"]) == len(b["u"]) == spec.horizon
        np.testing.assert_array_equal(np.asarray(a["x"], float), np.asarray(b["x"], float))
        np.testing.assert_array_equal(np.asarray(a["u"], float), np.asarray(b["u"], float))
        for name, values in b["extras"].items():
            np.testing.assert_array_equal(a["extras"][name], values, err_msg=name)
        assert not np.asarray(a["extras"]["late"]).any()
    assert service.counts.episodes == 2


@contextmanager
def serve_process(spec_path: Path, *options: str):
    """``pirem plant serve SPEC OPTIONS`` as a subprocess; yields (process, address); always ended."""
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "plant", "serve", str(spec_path), *options],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("serving on "), (line, proc.stderr.read() if proc.poll() is not None else "")
        yield proc, line.split()[-1]
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()


def test_killed_server_ends_the_episode_and_keeps_the_measured_steps():
    """SIGKILL mid-episode: the episode ends with a clear status, the steps before it are the
    embedded plant's, and the next reset raises."""
    spec = _spec(PENDULUM, horizon=40)
    u_max = control_limit(spec)
    wave = _wave(u_max)
    with serve_process(PENDULUM, "--no-realtime") as (proc, address):
        plant = RemotePlant(address, reply_timeout_s=1.0)

        def policy(x, t):
            if t == 12:
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=10)
            return wave(x, t)

        try:
            start = time.monotonic()
            rollout = run_episode(plant, policy, spec.horizon, np.random.default_rng([1, 0]), -u_max, u_max)
            assert time.monotonic() - start < 10.0
            with pytest.raises(RemotePlantError, match="did not answer the reset"):
                plant.reset(np.random.default_rng(0))
        finally:
            plant.close()
    assert rollout.status == "plant_unreachable"
    assert "did not answer step 12" in rollout.message and "12 measured steps are kept" in rollout.message
    local = _embedded_episode(spec, wave, [1, 0])
    assert rollout.steps == 12
    np.testing.assert_array_equal(rollout.x, local.x[:13])
    np.testing.assert_array_equal(rollout.u, local.u[:12])


@contextmanager
def raw_session(address: str):
    """A bare Zenoh session connected to ``address`` (for requests no RemotePlant would send)."""
    session = zenoh.open(pr.zenoh_config(connect=address))
    try:
        yield session
    finally:
        session.close()


class HangingPlant:
    """An embedded plant whose step ``hang_at`` takes ``hang_s`` (a plant that stops answering)."""

    def __init__(self, plant, hang_at: int, hang_s: float):
        self.plant, self.hang_at, self.hang_s, self.steps = plant, hang_at, hang_s, 0
        self.state_dim, self.control_dim, self.dt = plant.state_dim, plant.control_dim, plant.dt

    def reset(self, rng):
        self.steps = 0
        return self.plant.reset(rng)

    def step(self, u):
        if self.steps == self.hang_at:
            time.sleep(self.hang_s)
        self.steps += 1
        return self.plant.step(u)

    def close(self):
        self.plant.close()


@pytest.mark.fast
def test_a_plant_that_stops_answering_ends_the_episode_after_the_reply_timeout():
    spec = _spec(PENDULUM, horizon=20)
    u_max = control_limit(spec)
    plant, _ = make_system(spec)
    service = PlantService(HangingPlant(plant, 4, 1.0), pr.served_system(spec), limits_for(spec, 20.0),
                           realtime=False)
    address = free_endpoint()
    with PlantServer(service, address):
        client = RemotePlant(address, reply_timeout_s=0.3)
        start = time.monotonic()
        rollout = run_episode(client, _wave(u_max), spec.horizon, np.random.default_rng(5), -u_max, u_max)
        waited = time.monotonic() - start
        client.close()
    assert rollout.status == "plant_unreachable" and rollout.steps == 4
    assert "did not answer step 4 within 0.3 s" in rollout.message
    assert 0.3 <= waited < 0.9
    np.testing.assert_array_equal(rollout.x, _embedded_episode(spec, _wave(u_max), 5).x[:5])


def _query(session, verb: str, payload: bytes):
    """One raw query: ('ok', the reply as JSON) or ('err', ErrorReply); retried until connected."""
    for _ in range(50):
        for reply in session.get(f"{pr.KEY_PREFIX}/{verb}", payload=payload, timeout=2.0):
            if reply.ok is not None:
                return "ok", json.loads(reply.ok.payload.to_bytes())
            return "err", pr.decode(pr.ErrorReply, reply.err.payload.to_bytes())
        time.sleep(0.05)
    raise AssertionError("no reply")


@pytest.mark.fast
def test_garbage_messages_are_rejected_counted_and_the_server_keeps_serving():
    spec = _spec(PENDULUM, horizon=10)
    with served(spec) as (address, service), raw_session(address) as session:
        bad = [("step", b"\xff\x00not json", "malformed"), ("step", b"{}", "malformed"),
               ("reset", b'{"rng": {"bit_generator": "Nope"}}', "range"),
               ("step", b'{"episode": 0, "step": 0, "u": [1.0]}', "no_episode"),
               ("explode", b"{}", "malformed")]
        for verb, payload, code in bad:
            kind, reply = _query(session, verb, payload)
            assert kind == "err" and reply.code == code, (verb, payload, reply)
        kind, obs = _query(session, "reset", b'{"seed": 3}')
        assert kind == "ok" and obs["step"] == 0
        after_reset = [(b'{"episode": 0, "step": 0, "u": [NaN]}', "malformed"),
                       (b'{"episode": 0, "step": 0, "u": [1e999]}', "malformed"),
                       (b'{"episode": 0, "step": 0, "u": [1.0, 2.0]}', "range"),
                       (b'{"episode": 0, "step": 5, "u": [1.0]}', "sequence"),
                       (b'{"episode": 0, "step": 0, "u": [1.0], "torque": 9}', "malformed")]
        for payload, code in after_reset:
            kind, reply = _query(session, "step", payload)
            assert kind == "err" and reply.code == code, (payload, reply)
        kind, obs = _query(session, "step", b'{"episode": 0, "step": 0, "u": [1.0]}')
        assert kind == "ok" and obs["step"] == 1 and obs["applied"] == [1.0]
        assert service.counts.rejected == len(bad) + len(after_reset)
    plant, _ = make_system(spec)
    x0 = plant.reset(np.random.default_rng(3))
    x1, _ = plant.step(np.array([1.0]))
    np.testing.assert_array_equal(obs["x"], x1)
    assert np.isfinite(x0).all()


def test_wrong_token_is_refused_and_a_public_bind_needs_one():
    spec = _spec(PENDULUM)
    with served(spec, token="s3cret") as (address, service):
        with pytest.raises(RemotePlantError, match="refused the connection: info: wrong or missing token"):
            RemotePlant(address, token="guess", connect_timeout_s=2.0)
        with raw_session(address) as session:
            kind, reply = _query(session, "reset", b'{"token": "guess"}')
        assert kind == "err" and reply.code == "token"
        plant = RemotePlant(address, token="s3cret")
        plant.reset(np.random.default_rng(0))
        plant.close()
        assert service.counts.rejected == 2 and service.counts.episodes == 1
    with pytest.raises(ValueError, match="needs a token"):
        PlantServer(dataclasses.replace(service, token=""), "tcp/0.0.0.0:7447")
    res = run_cli("plant", "serve", PENDULUM, "--listen", "tcp/0.0.0.0:7447", timeout=60)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.strip().splitlines() == ["error: --listen tcp/0.0.0.0:7447 is not a loopback address: give a "
                                               "shared --token (or set PIREM_PLANT_TOKEN)"]
    res = run_cli("plant", "serve", PENDULUM, "--listen", "localhost", timeout=60)
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [
        "error: --listen localhost: expected a Zenoh endpoint such as tcp/127.0.0.1:7447"]


@pytest.mark.fast
def test_commands_beyond_the_limits_are_clipped_and_counted():
    """Rate limit: a command beyond u_max applies u_max; tilt limit: the commanded tilt stops at
    tilt_max exactly (closed form); both counted and marked."""
    spec = _spec(PLATE_1D)
    lim = float(control_limit(spec)[0])            # 6 deg/s * 0.025 s
    tilt_max = np.deg2rad(1.0)
    with served(spec, tilt_max_deg=1.0) as (address, service):
        plant = RemotePlant(address)
        try:
            plant.reset(np.random.default_rng(0))
            _, info = plant.step(np.array([10 * lim]))
            assert info["clipped"] and info["applied_control"][0] == lim
            command = lim
            marks = []
            for _ in range(8):
                _, info = plant.step(np.array([lim]))
                marks.append(bool(info["clipped"]))
                command += info["applied_control"][0]
        finally:
            plant.close()
        client = RemotePlant(address)
        try:
            rollout = run_episode(client, lambda x, t: np.array([lim]), 12, np.random.default_rng(1),
                                  -control_limit(spec), control_limit(spec))
        finally:
            client.close()
    # the stored controls are the applied ones (their sum stops at the tilt limit), the sent ones extras
    assert np.sum(rollout.u) == pytest.approx(tilt_max, abs=1e-15)
    np.testing.assert_array_equal(rollout.extras["sent_control"], np.full((12, 1), lim))
    assert rollout.extras["clipped"].sum() == 12 - int(np.floor(tilt_max / lim))
    unclipped = int(np.floor(tilt_max / lim)) - 1            # steps after the first that still fit
    assert marks == [False] * unclipped + [True] * (8 - unclipped)
    assert command == pytest.approx(tilt_max, abs=1e-15)
    assert info["command"][0] == pytest.approx(tilt_max, abs=1e-12)      # the plant's own commanded tilt
    assert service.counts.clipped == 1 + 8 - unclipped + 12 - int(np.floor(tilt_max / lim))


@pytest.mark.fast
def test_a_client_that_stops_sending_gets_held_late_steps_then_the_episode_ends():
    """Paced: a command after its period is not applied (the previous torque is held), marked and
    counted; one after the silence timeout ends the episode."""
    spec = _spec(PENDULUM, dt=0.05, horizon=10)
    with served(spec, realtime=True, silence_timeout_s=0.6) as (address, service):
        plant = RemotePlant(address)
        try:
            plant.reset(np.random.default_rng([2, 2]))
            sent = [np.array([2.0]), np.array([-1.0]), np.array([3.0]), np.array([0.5])]
            infos = []
            for k, u in enumerate(sent):
                if k == 2:
                    time.sleep(0.2)                       # four periods late
                infos.append(plant.step(u)[1])
            time.sleep(0.9)
            x, ended = plant.step(np.array([1.0]))
        finally:
            plant.close()
    assert [bool(i["late"]) for i in infos] == [False, False, True, False]
    applied = [i["applied_control"][0] for i in infos]
    assert applied == [2.0, -1.0, -1.0, 0.5]                   # the late step holds the previous torque
    assert ended["status"] == "plant_rejected" and "no command for" in ended["message"] and np.isnan(x).all()
    assert service.counts.late == 1
    local, _ = make_system(spec)
    local.reset(np.random.default_rng([2, 2]))
    for info, u in zip(infos, applied):
        np.testing.assert_array_equal(info["true_state"], local.step(np.array([u]))[1]["true_state"])
    period = infos[1]["stamp_s"] - infos[0]["stamp_s"]
    assert 0.05 - 1e-3 <= period < 0.08                       # on time: released at the period, not before


@pytest.mark.fast
def test_stop_levels_the_plate_at_the_rate_limit():
    spec = _spec(PLATE_1D)
    lim = float(control_limit(spec)[0])
    np.testing.assert_allclose(levelling_controls(np.array([2.5 * lim]), np.array([lim])),
                               [[-lim], [-lim], [-0.5 * lim]])
    with served(spec, realtime=True) as (address, service):
        plant = RemotePlant(address)
        try:
            plant.reset(np.random.default_rng(0))
            for _ in range(6):
                tilted, _ = plant.step(np.array([lim]))
            start = time.monotonic()
            obs = plant.stop()
            elapsed = time.monotonic() - start
            x, after = plant.step(np.array([lim]))
        finally:
            plant.close()
    # the steps at the rate limit that level the tilt reached (6 x lim unless a loaded machine made a
    # command late, when the step ran with the held command)
    steps = int(np.ceil(abs(tilted[2]) / lim - 1e-9))
    assert steps == 6 or service.counts.late > 0
    assert obs.status == "stopped" and f"levelled in {steps} steps" in obs.message
    assert obs.info["command"][0] == pytest.approx(0.0, abs=1e-15)
    assert elapsed >= steps * spec.dt * 0.95                   # at the rate limit, paced
    assert after["status"] == "plant_rejected" and "ended" in after["message"]
    assert service.counts.steps == 12


@pytest.mark.fast
def test_a_policy_slower_than_the_period_is_refused_before_the_episode():
    spec = _spec(PENDULUM, dt=0.05)
    with served(spec, realtime=True) as (address, service):
        plant = RemotePlant(address)
        try:
            need = plant.admit(lambda x, t: np.zeros(1), np.zeros(2), 40)
            assert 0.0 < need < 0.05
            with pytest.raises(PolicyTooSlow, match="exceeds the plant's period of 50.0 ms"):
                plant.admit(lambda x, t: time.sleep(0.06) or np.zeros(1), np.zeros(2), 5)
        finally:
            plant.close()
    assert service.counts.episodes == 0


def _resume_spec(tmp_path: Path, address: str) -> Path:
    return _pendulum_remote_spec(
        tmp_path, address, horizon=20,
        gp={"restarts": 0, "max_iter": 20}, policy={"kind": "rbf", "n_basis": 5, "max_iter": 5},
        stop={"max_rollouts": 3, "initial_random_rollouts": 2})


@pytest.mark.slow
def test_a_run_whose_plant_dies_fails_clearly_and_resumes_on_a_new_server(tmp_path):
    """Kill the paced server in the second episode: iteration 1 keeps its measured steps, the run
    fails naming the plant, and ``--resume`` against a restarted server finishes it."""
    address = free_endpoint()
    spec_path = _resume_spec(tmp_path, address)
    with serve_process(PENDULUM, "--listen", address) as (proc, _):
        train = subprocess.Popen([sys.executable, "-m", "cli.main", "train", str(spec_path), "--out",
                                  str(tmp_path / "runs")], cwd=ROOT, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        line = proc.stdout.readline()                    # "episode 0: ..." when episode 1 starts
        assert line.startswith("episode 0: 20 steps"), line
        time.sleep(0.5)                                  # 5 of episode 1's 20 steps of 0.1 s
        proc.kill()
        _, stderr = train.communicate(timeout=120)
    assert train.returncode == 1, stderr
    assert "run failed in iteration 2 (rollout)" in stderr and "did not answer" in stderr
    run = next((tmp_path / "runs").iterdir())
    assert f"pirem train --resume {run}" in stderr
    cut = [r for r in RunReader(run).rollouts() if r["iteration"] == 1][0]
    assert cut["status"] == "plant_unreachable" and 2 <= len(cut["u"]) <= 10
    with serve_process(PENDULUM, "--listen", address):
        res = run_cli("train", "--resume", run, timeout=300)
    assert res.returncode == 0, res.stderr
    assert RunReader(run).iterations() == [0, 1, 2]


SPONGE = ROOT / "experiments/robot/sponge-pirem-ilqr-closed.yaml"


@pytest.mark.slow
def test_paced_kuka_sponge_run_learns_on_a_served_plant(tmp_path, capsys):
    """The issue's run: closed-loop PIREM-iLQR (up to 10 rollouts, 7 evaluations each) on the KUKA
    sponge served in real time; the stored late marks are the server's count."""
    address = free_endpoint()
    data = spec_data(SPONGE).data
    data["system"]["remote"] = {"address": address}
    spec_path = tmp_path / "sponge-remote.yaml"
    spec_path.write_text(yaml.safe_dump(data))
    with serve_process(SPONGE, "--listen", address) as (proc, _):
        start = time.monotonic()
        res = run_cli("train", spec_path, "--out", tmp_path / "runs", timeout=3600)
        wall = time.monotonic() - start
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        totals = proc.stderr.read().strip().splitlines()[-1]
    assert res.returncode == 0, res.stderr
    run = next((tmp_path / "runs").iterdir())
    rollouts = RunReader(run).rollouts()
    late = int(sum(np.asarray(r["extras"]["late"]).sum() for r in rollouts))
    steps = sum(len(r["u"]) for r in rollouts)
    assert f"{late} late commands" in totals, totals
    with capsys.disabled():
        print(f"\nsponge served in real time: {len(rollouts)} episodes, {steps} steps, {late} late commands, "
              f"{wall:.0f} s wall; server: {totals}\n{res.stdout}")
