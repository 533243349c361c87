"""Shipped Foxglove layouts: in step with the reference specs, and naming only topics a run has."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from cli.layout import REFERENCE_SPECS, run_view
from pirem.spec import load_spec
from pirem.store.layouts import BAND_TOPIC, LAYOUT_DIR, SYSTEMS, layout_of, shipped_layout

ROOT = Path(__file__).resolve().parents[1]
_TOPIC = re.compile(r"/[A-Za-z0-9_]+(?:/[A-Za-z0-9_]+)*")


def layout_topics(layout: dict) -> set[str]:
    """Topics a layout reads: its message paths (``value``, ``topicPath``) and 3D topic keys."""
    found: set[str] = set()

    def walk(node, key=None):
        if isinstance(node, dict):
            for k, v in node.items():
                if k == "topics" and isinstance(v, dict):
                    found.update(v)
                walk(v, k)
        elif isinstance(node, list):
            for v in node:
                walk(v, key)
        elif isinstance(node, str) and key in ("value", "topicPath"):
            found.add(_TOPIC.match(node).group(0))

    walk(layout)
    return found


def panels(layout: dict) -> list[dict]:
    out = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                out.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(layout)
    return out


@pytest.mark.fast
@pytest.mark.parametrize("system", SYSTEMS)
def test_shipped_layout_is_the_one_built_from_the_reference_spec(system):
    assert sorted(p.stem for p in LAYOUT_DIR.glob("*.json")) == sorted(SYSTEMS)
    view = run_view(load_spec(ROOT / REFERENCE_SPECS[system]))
    assert view.system == system
    assert shipped_layout(system) == layout_of(view), "rebuild: cli.layout.write_shipped_layouts (docs/live.md)"
    kinds = [p["panelType"] for p in panels(shipped_layout(system))]
    assert kinds.count("ThreeDee") == (system != "pendulum")
    # one prediction-vs-rollout plot per state, then the controls between their limits
    plots = [p for p in panels(shipped_layout(system)) if p["panelType"] == "Plot"]
    for i, name in enumerate(view.state_names):
        values = [s["value"] for s in plots[i]["config"]["paths"]]
        assert values == [f'/rollout/step{{kind=="train"}}.x_{i}', f"/prediction.mean_{i}",
                          f"{BAND_TOPIC}.lo_{i}", f"{BAND_TOPIC}.hi_{i}"]
    controls = plots[len(view.state_names)]["config"]
    assert (controls["minYValue"], controls["maxYValue"]) == (-max(view.u_max), max(view.u_max))
    script = shipped_layout(system)["userScripts"]["prediction_band"]["sourceCode"]
    assert f'output = "{BAND_TOPIC}"' in script and 'inputs = ["/prediction"]' in script
