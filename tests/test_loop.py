"""The learning loop: success test, crash safety under SIGKILL, and --resume."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pirem.algorithms.loop import is_success, state_error
from pirem.spec import load_spec
from pirem.systems import Rollout

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "experiments" / "pendulum" / "ilqr.yaml"

SCRIPT = r'''
import sys, time
from pathlib import Path
from pirem.algorithms import build_experiment, train
from pirem.spec import load_spec
from pirem.store import RunWriter

spec_path, out, flag, stall = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
spec = load_spec(spec_path)
spec = spec.model_copy(update={"horizon": 20, "ilqr": spec.ilqr.model_copy(update={"max_iter": 30}),
                               "stop": spec.stop.model_copy(update={
    "max_rollouts": 4, "evaluation_episodes": 1, "evaluation_workers": 1,
    "success": spec.stop.success.model_copy(update={"tolerance": 1e-12, "judged_by": "rollout"})})})

class Repeating:
    """The ilqr algorithm made to iterate (re-planning each time) and to stall at one iteration."""
    name, learns = "repeating", True
    def __init__(self, inner): self.inner = inner
    def plan(self, k, history, rng):
        if k == stall:
            flag.write_text("stalled")
            time.sleep(120)
        return self.inner.plan(k, history, rng)

exp = build_experiment(spec)
exp.algorithm = Repeating(exp.algorithm)
if out.exists():
    writer = RunWriter.open(out)
else:
    writer = RunWriter.create(out.parent, spec.model_dump(mode="json"), spec.seed, name=out.name)
train(exp, writer)
'''


def run_script(tmp_path, out, stall):
    script = tmp_path / "job.py"
    script.write_text(SCRIPT)
    flag = tmp_path / f"flag-{out.name}-{stall}"
    proc = subprocess.Popen([sys.executable, str(script), str(SPEC), str(out), str(flag), str(stall)], cwd=ROOT)
    return proc, flag


def test_sigkill_keeps_finished_iterations_and_resume_completes(tmp_path):
    from pirem.store import RunReader, RunWriter

    run = tmp_path / "crash"
    proc, flag = run_script(tmp_path, run, stall=2)
    deadline = time.time() + 120
    while not flag.exists():
        assert proc.poll() is None, "training ended before it reached iteration 2"
        assert time.time() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert RunReader(run).iterations() == [0, 1]
    before = RunReader(run).rollouts(kind="train")
    assert len(before) == 2

    proc, _ = run_script(tmp_path, run, stall=-1)     # resume: no stall
    assert proc.wait(timeout=120) == 0
    reader = RunReader(run)
    assert reader.iterations() == [0, 1, 2, 3]
    after = reader.rollouts(kind="train")
    np.testing.assert_array_equal(after[0]["x"], before[0]["x"])   # finished iterations were not redone

    ref = tmp_path / "uninterrupted"
    proc, _ = run_script(tmp_path, ref, stall=-1)
    assert proc.wait(timeout=120) == 0
    for a, b in zip(after, RunReader(ref).rollouts(kind="train")):
        np.testing.assert_array_equal(a["x"], b["x"])              # resume continues deterministically
    assert RunWriter.open(run).finished_iterations() == [0, 1, 2, 3]


def test_success_test_wraps_angles():
    spec = load_spec(SPEC)
    x = np.zeros((41, 2))
    x[-5:, 1] = -np.pi + 0.1       # upright the other way round
    r = Rollout(x=x, u=np.zeros((40, 1)), t=np.arange(41) * 0.1)
    assert is_success(r, spec)
    x[-1, 1] = -np.pi + 0.3
    assert not is_success(r, spec)
    assert not is_success(Rollout(x=x[:10], u=np.zeros((9, 1)), t=np.arange(10) * 0.1, status="nan"), spec)
    np.testing.assert_allclose(state_error(np.array([0.0, 3 * np.pi]), np.array([0.0, np.pi]), (1,)), [0, 0], atol=1e-12)


class ExplodingPlant:
    """The real pendulum, made to blow up (NaN state) at a given step: fault injection."""

    def __init__(self, plant, at_step):
        self.plant, self.at_step, self.k = plant, at_step, 0
        self.state_dim, self.control_dim, self.dt = plant.state_dim, plant.control_dim, plant.dt

    def reset(self, rng):
        self.k = 0
        return self.plant.reset(rng)

    def step(self, u):
        self.k += 1
        x, info = self.plant.step(u)
        if self.k == self.at_step:
            return np.full_like(x, np.nan), {"status": "nan", "message": "simulation produced NaN"}
        return x, info

    def close(self):
        self.plant.close()


def test_a_blown_up_rollout_is_stored_with_its_status(tmp_path):
    from pirem.algorithms import build_experiment, train
    from pirem.store import RunReader, RunWriter

    spec = _training_only(_short_plan(load_spec(SPEC)))
    exp = build_experiment(spec)
    exp.plant = ExplodingPlant(exp.plant, at_step=7)
    writer = RunWriter.create(tmp_path, spec.model_dump(mode="json"), 0, name="boom")
    (summary,) = train(exp, writer)
    assert summary.status == "nan" and not summary.success and "NaN" in summary.message
    (rec,) = RunReader(writer.run_dir).rollouts()
    assert rec["status"] == "nan" and "NaN" in rec["message"]
    assert np.asarray(rec["x"]).shape == (7, 2) and np.all(np.isfinite(rec["x"]))  # the finite prefix is kept


class FailingAt:
    """An algorithm wrapper that makes iteration ``k`` fail inside a GP fit (NaN data)."""

    name, learns = "failing", True

    def __init__(self, inner, spec, k):
        self.inner, self.spec, self.k = inner, spec, k

    def plan(self, k, history, rng):
        if k == self.k:
            from pirem.algorithms.pilco import fit_dynamics_gp

            X = np.full((5, 3), np.nan)
            fit_dynamics_gp(self.spec, X, np.zeros((5, 2)), rng)
        return self.inner.plan(k, history, rng)


class RaisingPlant(ExplodingPlant):
    """The real pendulum, whose driver raises at a given step of the second rollout."""

    def __init__(self, plant, at_step):
        super().__init__(plant, at_step)
        self.resets = 0

    def reset(self, rng):
        self.resets += 1
        return super().reset(rng)

    def step(self, u):
        self.k += 1
        if self.resets == 2 and self.k == self.at_step:
            raise OSError("plant connection lost")
        return self.plant.step(u)


def _training_only(spec, **stop):
    """``spec`` without evaluation episodes, judged on its training rollout (these tests are about
    the training loop's stages)."""
    success = spec.stop.success.model_copy(update={"judged_by": "rollout", **stop.pop("success", {})})
    return spec.model_copy(update={"stop": spec.stop.model_copy(update={
        "evaluation_episodes": 0, "success": success, **stop})})


def _short_plan(spec):
    """``spec`` with a 20-step horizon and 30 iLQR iterations: what these tests check (stages,
    statuses, stored values) needs no converged swing-up."""
    return spec.model_copy(update={"horizon": 20, "ilqr": spec.ilqr.model_copy(update={"max_iter": 30})})


def _repeating_spec():
    return _training_only(_short_plan(load_spec(SPEC)), max_rollouts=3, success={"tolerance": 1e-12})


def test_a_failure_names_iteration_and_stage_and_keeps_finished_iterations(tmp_path):
    from pirem.algorithms import RunFailure, build_experiment, train
    from pirem.store import RunReader, RunWriter

    spec = _repeating_spec()
    exp = build_experiment(spec)
    exp.algorithm = FailingAt(exp.algorithm, spec, 1)
    exp.algorithm.learns = True
    writer = RunWriter.create(tmp_path, spec.model_dump(mode="json"), 0, name="gp")
    with pytest.raises(RunFailure) as e:
        train(exp, writer)
    assert (e.value.iteration, e.value.stage, type(e.value.error).__name__) == (1, "GP fit", "GPError")
    assert "X contains NaN" in str(e.value) and str(e.value).startswith("iteration 1, GP fit: GPError")
    assert RunReader(writer.run_dir).iterations() == [0]

    exp = build_experiment(spec)
    exp.algorithm.learns = True
    exp.plant = RaisingPlant(exp.plant, at_step=3)
    writer = RunWriter.create(tmp_path, spec.model_dump(mode="json"), 0, name="plant")
    with pytest.raises(RunFailure) as e:
        train(exp, writer)
    assert (e.value.iteration, e.value.stage) == (1, "rollout") and "plant connection lost" in str(e.value)
    assert RunReader(writer.run_dir).iterations() == [0]


class NanTrace:
    """The ilqr algorithm, its trace carrying a NaN the store must write as null."""

    name, learns = "nan-trace", False

    def __init__(self, inner):
        self.inner = inner

    def plan(self, k, history, rng):
        plan = self.inner.plan(k, history, rng)
        plan.ilqr_trace = plan.ilqr_trace + [dict(plan.ilqr_trace[-1], alpha=float("nan"), reg=float("inf"))]
        return plan


def test_nonfinite_values_stored_as_null_are_counted_and_flagged(tmp_path):
    from pirem.algorithms import build_experiment, train
    from pirem.store import RunReader, RunWriter

    spec = _training_only(_short_plan(load_spec(SPEC)))
    exp = build_experiment(spec)
    exp.algorithm = NanTrace(exp.algorithm)
    writer = RunWriter.create(tmp_path, spec.model_dump(mode="json"), 0, name="nan")
    (summary,) = train(exp, writer)
    assert summary.warnings == ["2 NaN/inf values stored as null (/ilqr/iteration: 2)"]
    (stored,) = RunReader(writer.run_dir).summaries()
    assert stored["nonfinite_stored_as_null"] == {"/ilqr/iteration": 2}
    assert stored["warnings"] == summary.warnings and stored["run_complete"]
    assert RunReader(writer.run_dir).messages("/ilqr/iteration").__next__().data["alpha"] is not None


def test_cli_failure_message_names_iteration_stage_and_run(tmp_path, capsys):
    import typer

    from cli.main import RunContext, exit_codes
    from pirem.algorithms import RunFailure

    context = RunContext(run_dir=tmp_path / "run-s0")
    with pytest.raises(typer.Exit) as e:
        with exit_codes(context):
            raise RunFailure(2, "policy search", FloatingPointError("overflow in the cost"))
    assert e.value.exit_code == 1
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["run failed in iteration 2 (policy search): FloatingPointError: overflow in the cost",
                     f"finished iterations are kept in {context.run_dir}; continue with: pirem train --resume "
                     f"{context.run_dir}"]


def test_run_failure_survives_pickling():
    """A worker process hands a RunFailure back to the sweep's parent process."""
    import pickle

    from pirem.algorithms.loop import RunFailure

    e = pickle.loads(pickle.dumps(RunFailure(2, "policy search", ValueError("shapes do not align"))))
    assert (e.iteration, e.stage, str(e.error)) == (2, "policy search", "shapes do not align")
    assert "iteration 2, policy search: ValueError: shapes do not align" in str(e)
