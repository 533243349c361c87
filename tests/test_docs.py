"""The documentation stays true: the generated spec reference matches the spec models, and the
README is short and links only to files that exist."""
import re
from pathlib import Path

import pytest

from pirem.spec_doc import spec_reference

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.fast
def test_the_spec_reference_is_generated_from_the_spec():
    assert (ROOT / "docs" / "spec.md").read_text() == spec_reference(), (
        "docs/spec.md is stale: regenerate it with the command in its header")


@pytest.mark.fast
def test_the_spec_reference_names_every_field():
    text = spec_reference()
    from pirem.spec import BallPlateSystem, ExperimentSpec, StopSpec, SuccessSpec

    for model in (ExperimentSpec, BallPlateSystem, StopSpec, SuccessSpec):
        for name in model.model_fields:
            assert f"| `{name}` |" in text, name


@pytest.mark.fast
def test_the_readme_is_short_and_its_links_exist():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    for target in re.findall(r"\]\(([^)#]+)\)", readme):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target
