"""Spec validation: every problem is reported as one readable line."""
from pathlib import Path

import pytest

from pirem.spec import SpecError, load_spec, spec_files

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier

ROOT = Path(__file__).resolve().parents[1]
GOOD = (ROOT / "tests" / "spec_fixtures" / "pendulum-ilqr.yaml").read_text()   # the pendulum iLQR spec as one file


def write(tmp_path, text, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_every_shipped_experiment_validates():
    manifest = ROOT / "experiments" / "thesis.yaml"  # the sweep manifest, validated in test_sweep
    specs = [p for p in spec_files(ROOT / "experiments") if p != manifest]   # base files are no runnable specs
    assert specs, "no experiments shipped"
    for path in specs:
        spec = load_spec(path)
        assert spec.horizon >= 1 and len(spec.target) == len(spec.start.mean)


def test_misspelt_key_is_named(tmp_path):
    p = write(tmp_path, GOOD.replace("horizon: 40", "horizn: 40"))
    with pytest.raises(SpecError) as e:
        load_spec(p)
    assert any(line.startswith("horizn: unknown key") for line in e.value.lines)
    assert any(line.startswith("horizon: Field required") for line in e.value.lines)


def test_wrong_type_shows_the_value(tmp_path):
    p = write(tmp_path, GOOD.replace("max_iter: 200", "max_iter: ten"))
    with pytest.raises(SpecError) as e:
        load_spec(p)
    assert e.value.lines == ["ilqr.max_iter: Input should be a valid integer, unable to parse string as an integer (got 'ten')"]


def test_nested_unknown_key(tmp_path):
    p = write(tmp_path, GOOD.replace("friction: 0.7}", "fricton: 0.7}"))
    with pytest.raises(SpecError) as e:
        load_spec(p)
    assert e.value.lines == ["system.real.fricton: unknown key (misspelt?)"]


def test_broken_yaml_names_the_line(tmp_path):
    p = write(tmp_path, "name: x\nsystem: {kind: pendulum\ndt: 0.1\n")
    with pytest.raises(SpecError) as e:
        load_spec(p)
    assert len(e.value.lines) == 1 and "YAML syntax error at line" in e.value.lines[0]


def test_missing_file(tmp_path):
    with pytest.raises(SpecError) as e:
        load_spec(tmp_path / "nope.yaml")
    assert e.value.lines == [f"spec file not found: {tmp_path / 'nope.yaml'} (expected an experiment YAML file)"]


def test_inconsistent_lengths(tmp_path):
    p = write(tmp_path, GOOD.replace("Q: [0.01, 0.1]", "Q: [0.01]"))
    with pytest.raises(SpecError) as e:
        load_spec(p)
    assert any("cost.Q needs 2 entries" in line for line in e.value.lines)


def test_not_a_mapping(tmp_path):
    with pytest.raises(SpecError) as e:
        load_spec(write(tmp_path, "- 1\n- 2\n"))
    assert "mapping" in e.value.lines[0]


@pytest.mark.parametrize("edit,expected", [
    (("u_max: [5.0]", "u_max: [-5.0]"), "u_max: control limits must be positive"),
    (("u_max: [5.0]", "u_max: [0]"), "u_max: control limits must be positive"),
    (("u_max: [5.0]", "u_max: [5.0, 5.0]"), "u_max needs 1 entries (one per control)"),
    (("R: [0.01]", "R: [0.01, 0.01]"), "cost.R needs 1 entries (one per control)"),
    (("horizon: 40", "horizon: 1"), "stop.success.last_steps (5) exceeds the horizon (1 steps)"),
    (("horizon: 40", "horizon: true"), "horizon: Input should be a valid integer, unable to parse string as an integer (got 'true')"),
    (("dt: 0.1", "dt: false"), "dt: Input should be a valid number, unable to parse string as a number (got 'false')"),
    (("Q: [0.01, 0.1]", "Q: [0.01, true]"), "cost.Q.1: Input should be a valid number"),
])
def test_values_that_would_fail_later_are_rejected(tmp_path, edit, expected):
    assert edit[0] in GOOD
    with pytest.raises(SpecError) as e:
        load_spec(write(tmp_path, GOOD.replace(*edit)))
    assert any(expected in line for line in e.value.lines), e.value.lines


def test_true_false_still_valid_for_flags(tmp_path):
    spec = load_spec(write(tmp_path, GOOD.replace("ilqr: {max_iter: 200", "ilqr: {belief_feedback: true, max_iter: 200")))
    assert spec.ilqr.belief_feedback is True


def test_a_folder_is_not_a_spec(tmp_path):
    with pytest.raises(SpecError) as e:
        load_spec(tmp_path)
    assert e.value.lines == [f"{tmp_path} is a folder; expected an experiment YAML file (see experiments/)"]


@pytest.mark.parametrize("algorithm, ok", [("ilqr", False), ("pirem", True), ("pilco-ilqr", False),
                                           ("pirem-ilqr-open", True), ("pirem-ilqr-closed", True)])
def test_the_residual_prior_belongs_to_pirem(tmp_path, algorithm, ok):
    text = GOOD.replace("algorithm: ilqr", f"algorithm: {algorithm}") + "gp: {residual_prior: model}\n"
    if ok:
        assert load_spec(write(tmp_path, text)).gp.residual_prior == "model"
        return
    with pytest.raises(SpecError) as e:      # a transition GP has no residual prior
        load_spec(write(tmp_path, text))
    assert any("gp.residual_prior: model is the PIREM residual GP's prior" in line for line in e.value.lines)


@pytest.mark.parametrize("algorithm, gp, message", [
    ("pirem", "{residual_inputs: state, residual_prior: model}", None),
    ("pirem", "{residual_inputs: state}", "needs gp.residual_prior: model"),
    ("pirem-ilqr-closed", "{residual_inputs: state, residual_prior: model}", None),
    ("pilco", "{residual_inputs: state, residual_prior: model}", "is the PIREM residual GP's")])
def test_the_residual_gp_on_the_real_state_is_pirems_with_the_model_prior(tmp_path, algorithm, gp, message):
    text = GOOD.replace("algorithm: ilqr", f"algorithm: {algorithm}") + f"gp: {gp}\n"
    if message is None:
        assert load_spec(write(tmp_path, text)).gp.residual_inputs == "state"
        return
    with pytest.raises(SpecError) as e:
        load_spec(write(tmp_path, text))
    assert any(message in line for line in e.value.lines), e.value.lines
