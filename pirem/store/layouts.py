"""Foxglove layouts of a run, built with the SDK's layout types (``foxglove.layouts``).

A layout shows, with no clicking: the 3D scene (ball and plate, with the arm on the KUKA
mount), per state the measured train rollout against the predicted mean and its ±2σ
band (a user script turns ``/prediction`` into ``/studio_script/prediction_band``), the
controls between their limits, the per-iteration cost and success, the evaluation
episodes of thesis fig. 3.8 (final distance per iteration; empty for a run without
evaluation episodes), the iLQR / L-BFGS traces
and the GP snapshot.  One layout per system ships in ``layouts/`` (built from the
reference specs); ``pirem replay RUN --layout FILE`` writes the one built for the run.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import foxglove.layouts as fl

#: Folder of the shipped layouts (package data).
LAYOUT_DIR = Path(__file__).resolve().parent / "layouts"
#: The system names of the shipped layouts.
SYSTEMS = ("pendulum", "plate", "robot")
#: Topic of the layout's user script: ``lo_i``, ``hi_i`` = predicted mean ∓ 2 std of state ``i``.
BAND_TOPIC = "/studio_script/prediction_band"

_BAND_SCRIPT = f"""// pirem: the predicted mean -+ 2 std of every state, for the prediction-vs-rollout plots.
import {{ Input }} from "./types";

export const inputs = ["/prediction"];
export const output = "{BAND_TOPIC}";

type Output = Record<string, number>;

export default function script(event: Input<"/prediction">): Output {{
  const message = event.message as {{ mean: number[]; std: number[] }};
  const out: Output = {{}};
  message.mean.forEach((m, i) => {{
    out[`lo_${{i}}`] = m - 2 * message.std[i];
    out[`hi_${{i}}`] = m + 2 * message.std[i];
  }});
  return out;
}}
"""

_TRAIN = '/rollout/step{kind=="train"}'
_MEASURED, _PREDICTED, _BAND = "#1f77b4", "#ff7f0e", "#ffbb78"


@dataclass(frozen=True)
class RunView:
    """What a layout needs to know of a run: its system, state names, control limits, the
    optimiser whose trace it stores (``"ilqr"``: ``/ilqr/iteration``, ``"lbfgs"``:
    ``/policy_search/iteration``) and whether it learns (``/gp``, ``/prediction``)."""

    system: str
    state_names: tuple[str, ...]
    u_max: tuple[float, ...]
    optimiser: str
    learns: bool

    @property
    def scene(self) -> bool:
        """Whether the run has a 3D scene (ball and plate, on the plate or the KUKA mount)."""
        return self.system in ("plate", "robot")


def _state_plot(view: RunView, i: int) -> fl.PlotPanel:
    name = view.state_names[i]
    paths = [fl.PlotSeries(value=f"{_TRAIN}.x_{i}", label=f"{name} measured", color=_MEASURED)]
    if view.learns:
        paths += [fl.PlotSeries(value=f"/prediction.mean_{i}", label=f"{name} predicted", color=_PREDICTED),
                  fl.PlotSeries(value=f"{BAND_TOPIC}.lo_{i}", label="-2σ", color=_BAND, line_style="dashed"),
                  fl.PlotSeries(value=f"{BAND_TOPIC}.hi_{i}", label="+2σ", color=_BAND, line_style="dashed")]
    title = f"{name}: rollout vs prediction ±2σ" if view.learns else f"{name}: rollout"
    return fl.PlotPanel(title=title, config=fl.PlotConfig(show_legend=True, legend_display="floating", paths=paths))


def _control_plot(view: RunView) -> fl.PlotPanel:
    limit = max(view.u_max)
    return fl.PlotPanel(title=f"controls (limits ±{limit:.4g})", config=fl.PlotConfig(
        show_legend=True, legend_display="floating", min_y_value=-limit, max_y_value=limit,
        paths=[fl.PlotSeries(value=f"{_TRAIN}.u_{j}", label=f"u_{j}") for j in range(len(view.u_max))]))


def _learning_panels(view: RunView) -> list:
    per_iteration = dict(x_axis_val="index", show_legend=True, legend_display="floating")
    panels = [fl.PlotPanel(title="per iteration: final cost, success", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value="/iteration/summary.final_cost", label="final cost"),
               fl.PlotSeries(value="/iteration/summary.success", label="success", line_interpolation="step")],
        **per_iteration))]
    panels.append(fl.PlotPanel(title="evaluation episodes (fig. 3.8): final distance per iteration",
                               config=fl.PlotConfig(paths=[
                                   fl.PlotSeries(value="/iteration/summary.evaluation.final_distance_mean",
                                                 label="mean"),
                                   fl.PlotSeries(value="/iteration/summary.evaluation.successes",
                                                 label="successes")], **per_iteration)))
    topic, name = (("/ilqr/iteration", "iLQR") if view.optimiser == "ilqr"
                   else ("/policy_search/iteration", "L-BFGS"))
    panels.append(fl.PlotPanel(title=f"{name} cost per optimiser iteration", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topic}.cost", label=name)], **per_iteration)))
    if view.learns:
        panels.append(fl.RawMessagesPanel(title="GP snapshot: negative log marginal likelihood",
                                          config=fl.RawMessagesConfig(topic_path="/gp.nlml")))
    return panels


def _scene_panel(view: RunView) -> fl.ThreeDeePanel:
    robot = view.system == "robot"
    camera = fl.ThreeDeeCameraState(distance=3.2 if robot else 2.8, phi=60.0, theta_offset=45.0,
                                    target=(-0.3, 0.0, -0.45) if robot else (0.0, 0.0, 0.0), perspective=True)
    return fl.ThreeDeePanel(title="scene", config=fl.ThreeDeeConfig(
        follow_tf="world", camera_state=camera,
        topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))


def layout_of(view: RunView) -> dict:
    """The layout of a run as the JSON document Foxglove imports."""
    plots = [_state_plot(view, i) for i in range(len(view.state_names))] + [_control_plot(view)]
    states = fl.StackContainer(title="states and controls",
                               panels=[fl.StackItem(panel=p, size=max(1.0 / len(plots), 0.25)) for p in plots])
    learning = fl.StackContainer(title="learning",
                                 panels=[fl.StackItem(panel=p, size=0.25) for p in _learning_panels(view)])
    columns = ([fl.SplitItem(proportion=1.2, content=_scene_panel(view))] if view.scene else [])
    columns += [fl.SplitItem(proportion=1, content=states), fl.SplitItem(proportion=1, content=learning)]
    band = fl.UserScript(name="prediction ±2σ", source_code=_BAND_SCRIPT)
    scripts = {"prediction_band": band} if view.learns else None
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=columns), user_scripts=scripts)
    return json.loads(layout.to_json())


def shipped_layout(system: str) -> dict:
    """The shipped layout of ``system`` (one of :data:`SYSTEMS`)."""
    return json.loads((LAYOUT_DIR / f"{system}.json").read_text())


def write_layout(view: RunView, path: Path) -> None:
    """Write :func:`layout_of` ``view`` to ``path`` (pretty-printed JSON)."""
    Path(path).write_text(json.dumps(layout_of(view), indent=1) + "\n")
