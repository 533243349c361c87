"""Spec composition: ``extends`` chains, the merge rules, errors that name the file, ``--dump-spec``."""
import json
from pathlib import Path

import pytest
import yaml

from pirem.spec import (SpecError, flat_settings, load_spec, merged, settings_hash, settings_of, spec_data, spec_files,
                        spec_yaml)

from .cli_runner import run_cli as pirem

pytestmark = pytest.mark.fast   # unit and oracle tests: the fast tier

ROOT = Path(__file__).resolve().parents[1]

#: A whole pendulum iLQR spec, the composed files' oracle: written out in one file it is what they merge to.
WHOLE = {
    "name": "whole", "algorithm": "ilqr",
    "system": {"kind": "pendulum", "real": {"friction": 0.7, "mass": 1.0}, "approx": {"friction": 0.1}},
    "dt": 0.1, "horizon": 40, "start": {"mean": [0.0, 0.0], "std": 0.1}, "target": [0.0, 3.14],
    "u_max": [5.0], "cost": {"kind": "quadratic", "Q": [0.01, 0.1], "R": [0.01], "Qf": [100.0, 1000.0]},
    "ilqr": {"max_iter": 20, "tol": 1.0e-6}, "stop": {"max_rollouts": 1, "success": {"dims": [1]}},
}


def write(folder: Path, name: str, data) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def split(tmp_path):
    """WHOLE as a base two folders up and a child that overrides nested keys; returns (child, whole)."""
    base = {k: v for k, v in WHOLE.items() if k not in ("name", "ilqr")}
    base["system"] = {**WHOLE["system"], "real": {"friction": 0.2}}
    base["ilqr"] = {"max_iter": 20, "tol": 1.0}
    write(tmp_path, "_base.yaml", base)
    child = write(tmp_path, "pendulum/one/child.yaml",
                  {"extends": "../../_base.yaml", "name": "whole", "system": {"real": {"friction": 0.7, "mass": 1.0}},
                   "ilqr": {"tol": 1.0e-6}})
    return child, write(tmp_path, "whole.yaml", WHOLE)


def test_a_composed_spec_validates_as_the_file_written_out_whole(tmp_path):
    child, whole = split(tmp_path)
    assert spec_data(child).data == spec_data(whole).data
    assert load_spec(child) == load_spec(whole)
    assert settings_hash(flat_settings(settings_of(load_spec(child)))) == \
        settings_hash(flat_settings(settings_of(load_spec(whole))))


def test_merge_rules():
    base = {"a": {"b": 1, "c": [1, 2], "d": {"e": 1}}, "f": [1, 2, 3], "g": 1,
            "cost": {"kind": "quadratic", "Q": [1.0], "R": [1.0]}}
    over = {"a": {"c": [3], "d": {"x": 2}}, "f": [9], "g": {"h": 1},
            "cost": {"kind": "saturating", "width": 0.5}}
    assert merged(base, over) == {"a": {"b": 1, "c": [3], "d": {"e": 1, "x": 2}}, "f": [9], "g": {"h": 1},
                                  "cost": {"kind": "saturating", "width": 0.5}}     # another kind replaces whole
    assert merged(base, {"cost": {"R": [2.0]}})["cost"] == {"kind": "quadratic", "Q": [1.0], "R": [2.0]}
    assert merged(base, {"cost": {"kind": "quadratic", "R": [2.0]}})["cost"] == {"kind": "quadratic", "Q": [1.0],
                                                                                 "R": [2.0]}
    assert base["a"] == {"b": 1, "c": [1, 2], "d": {"e": 1}}                        # the inputs are left as they are


def test_a_chain_of_three_files(tmp_path):
    write(tmp_path, "_a.yaml", {**WHOLE, "horizon": 10})
    write(tmp_path, "_b.yaml", {"extends": "_a.yaml", "horizon": 20, "dt": 0.05})
    c = write(tmp_path, "c.yaml", {"extends": "_b.yaml", "horizon": 30})
    spec = load_spec(c)
    assert (spec.horizon, spec.dt, spec.name) == (30, 0.05, "whole")


def test_a_cycle_is_an_error(tmp_path):
    write(tmp_path, "a.yaml", {"extends": "b.yaml", **WHOLE})
    write(tmp_path, "b.yaml", {"extends": "a.yaml", "horizon": 3})
    with pytest.raises(SpecError) as e:
        load_spec(tmp_path / "a.yaml")
    assert e.value.lines == [f"extends: the chain of base files is a cycle: {tmp_path / 'a.yaml'} -> "
                             f"{tmp_path / 'b.yaml'} -> {tmp_path / 'a.yaml'}"]
    write(tmp_path, "self.yaml", {"extends": "self.yaml", **WHOLE})
    with pytest.raises(SpecError, match="cycle"):
        load_spec(tmp_path / "self.yaml")


def test_a_missing_base_names_both_files(tmp_path):
    child = write(tmp_path, "sub/child.yaml", {"extends": "_nope.yaml", "horizon": 3})
    with pytest.raises(SpecError) as e:
        load_spec(child)
    assert e.value.lines == [f"{child}: extends: base spec file not found: {tmp_path / 'sub' / '_nope.yaml'} "
                             f"(a path relative to {tmp_path / 'sub'})"]
    assert e.value.source == str(child)


@pytest.mark.parametrize("value,text", [(3, "3"), ("", "''"), (["_a.yaml"], "['_a.yaml']")])
def test_extends_takes_one_path(tmp_path, value, text):
    child = write(tmp_path, "child.yaml", {"extends": value, **WHOLE})
    with pytest.raises(SpecError) as e:
        load_spec(child)
    assert e.value.lines == [f"{child}: extends: expected the path of a base spec file (relative to {tmp_path}), "
                             f"got {text}"]


def test_errors_name_the_file_where_the_key_was_written(tmp_path):
    write(tmp_path, "_base.yaml", {**WHOLE, "ilqr": {"max_iter": "ten"}, "system": {**WHOLE["system"], "rael": 1}})
    child = write(tmp_path, "child.yaml", {"extends": "_base.yaml", "ilqr": {"tol": 1.0e-3, "max_it": 3},
                                           "horizon": 0})
    with pytest.raises(SpecError) as e:
        load_spec(child)
    base = tmp_path / "_base.yaml"
    assert sorted(e.value.lines) == sorted([
        f"{base}: system.rael: unknown key (misspelt?)",
        f"{base}: ilqr.max_iter: Input should be a valid integer, unable to parse string as an integer (got 'ten')",
        "ilqr.max_it: unknown key (misspelt?)",
        "horizon: Input should be greater than or equal to 1 (got 0)"])


def test_a_key_replaced_by_the_child_is_the_childs(tmp_path):
    write(tmp_path, "_base.yaml", WHOLE)
    child = write(tmp_path, "child.yaml", {"extends": "_base.yaml", "cost": {"kind": "saturating", "width": -1.0}})
    with pytest.raises(SpecError) as e:
        load_spec(child)
    assert e.value.lines == ["cost.width: cost.width must be positive (a number or a non-empty list of numbers) "
                             "(got -1.0)"]


def test_broken_yaml_in_a_base_names_the_base(tmp_path):
    base = write(tmp_path, "_base.yaml", "name: x\nsystem: {kind: pendulum\n")
    child = write(tmp_path, "child.yaml", {"extends": "_base.yaml"})
    with pytest.raises(SpecError) as e:
        load_spec(child)
    assert len(e.value.lines) == 1 and e.value.lines[0].startswith(f"{base}: YAML syntax error at line")


def test_a_base_that_is_no_mapping(tmp_path):
    base = write(tmp_path, "_base.yaml", "- 1\n")
    child = write(tmp_path, "child.yaml", {"extends": "_base.yaml"})
    with pytest.raises(SpecError) as e:
        load_spec(child)
    assert e.value.lines == [f"{base}: the spec must be a mapping of keys to values, got list"]


def test_extends_inside_a_section_is_an_unknown_key(tmp_path):
    write(tmp_path, "_base.yaml", WHOLE)
    child = write(tmp_path, "child.yaml", {"extends": "_base.yaml", "ilqr": {"extends": "_base.yaml"}})
    with pytest.raises(SpecError) as e:
        load_spec(child)
    assert e.value.lines == ["ilqr.extends: unknown key (misspelt?)"]


def test_spec_yaml_loads_back_to_the_same_spec(tmp_path):
    child, _ = split(tmp_path)
    spec = load_spec(child)
    assert load_spec(write(tmp_path, "dumped.yaml", spec_yaml(spec))) == spec


def test_every_shipped_spec_dumps_to_a_spec_of_the_same_settings(tmp_path):
    manifest = ROOT / "experiments" / "thesis.yaml"
    for path in (p for p in spec_files(ROOT / "experiments") if p != manifest):
        spec = load_spec(path)
        assert load_spec(write(tmp_path, "dumped.yaml", spec_yaml(spec))) == spec, path


def test_dump_spec_prints_the_merged_spec_and_trains_nothing(tmp_path):
    child, whole = split(tmp_path)
    out = tmp_path / "runs"
    res = pirem("train", child, "--dump-spec", "--seeds", "3-4", "--out", out)
    assert res.returncode == 0, res.stderr
    docs = list(yaml.safe_load_all(res.stdout))
    expected = load_spec(whole).model_dump(mode="json")
    assert docs == [{**expected, "seed": 3}, {**expected, "seed": 4}]
    assert not out.exists()


def test_dump_spec_of_bad_input_exits_2(tmp_path):
    child = write(tmp_path, "child.yaml", {"extends": "_nope.yaml"})
    res = pirem("train", child, "--dump-spec")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"{child}: extends: base spec file not found" in res.stderr and res.stdout == ""
    res = pirem("train", "--resume", tmp_path, "--dump-spec")
    assert res.returncode == 2 and "Traceback" not in res.stderr


def test_the_stored_run_keeps_the_merged_spec(tmp_path):
    """``meta.mcap`` holds the merged spec: the run reads back without its base file."""
    from pirem.store import RunReader

    child, whole = split(tmp_path)
    res = pirem("train", child, "--out", tmp_path / "runs")
    assert res.returncode == 0, res.stderr
    (run,) = (p for p in (tmp_path / "runs").iterdir() if p.is_dir())
    (tmp_path / "_base.yaml").unlink()
    assert RunReader(run).metadata()["spec"] == json.loads(json.dumps(load_spec(whole).model_dump(mode="json")))


def test_spec_files_skip_base_files(tmp_path):
    write(tmp_path, "_base.yaml", {"horizon": 3})
    a = write(tmp_path, "study/a.yaml", {"extends": "../_base.yaml"})
    write(tmp_path, "study/_inner.yaml", {"horizon": 3})
    assert spec_files(tmp_path) == [a]


def test_a_manifest_that_lists_a_base_file(tmp_path):
    from pirem.sweep.manifest import ManifestError, load_manifest, plan_runs

    write(tmp_path, "_base.yaml", WHOLE)
    write(tmp_path, "one.yaml", {"extends": "_base.yaml", "name": "one"})
    manifest = write(tmp_path, "m.yaml", {"profiles": {"quick": "q"}, "studies": {"s": {
        "regenerates": ["table 3.1"], "seeds": {"quick": [0]}, "specs": ["one.yaml", "_base.yaml"]}}})
    with pytest.raises(ManifestError) as e:
        plan_runs(load_manifest(manifest), tmp_path, "quick")
    assert e.value.lines == ["studies.s.specs.1: _base.yaml is a base file (a spec's extends: target, named "
                             "_*.yaml), not a runnable spec; list the specs that extend it"]
    write(manifest.parent, "m.yaml", {"profiles": {"quick": "q"}, "studies": {"s": {
        "regenerates": ["table 3.1"], "seeds": {"quick": [0]}, "specs": ["one.yaml"]}}})
    whole = write(tmp_path, "whole.yaml", {**WHOLE, "name": "one"})
    (run,) = plan_runs(load_manifest(manifest), tmp_path, "quick")
    assert run.spec == {**load_spec(whole).model_dump(mode="json"), "seed": 0}


#: Every runnable spec of the study folders, validated before the folders were split into a
#: ``_base.yaml`` and overrides: ``{path: {"spec": model_dump, "settings_hash": ...}}``.
CONVERTED = Path(__file__).resolve().parent / "spec_fixtures" / "converted_specs.json"
STUDIES = ("pendulum", "ball_plate_1d", "ball_plate_2d", "ball_plate_1d_rigid", "ball_plate_2d_rigid", "robot")


def validated_studies() -> dict:
    """What :data:`CONVERTED` holds, from the spec files as they are now."""
    out = {}
    for study in STUDIES:
        for path in spec_files(ROOT / "experiments" / study):
            spec = load_spec(path)
            out[path.relative_to(ROOT).as_posix()] = {"spec": spec.model_dump(mode="json"),
                                                      "settings_hash": settings_hash(flat_settings(settings_of(spec)))}
    return out


def write_converted() -> None:
    """Rewrite :data:`CONVERTED` from the current files (after a deliberate change of a spec's settings)."""
    CONVERTED.write_text(json.dumps(validated_studies(), indent=1, sort_keys=True) + "\n")


def test_every_converted_spec_validates_to_the_spec_before_the_split():
    expected = json.loads(CONVERTED.read_text())
    found = validated_studies()
    assert sorted(found) == sorted(expected)
    for path, before in expected.items():
        assert found[path] == before, path
    bases = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "experiments").rglob("_*.yaml"))
    assert bases == [f"experiments/{s}/_base.yaml" for s in sorted(STUDIES)]
