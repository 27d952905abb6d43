"""The recording's blueprint: one tab per scene (the robot and tool paths in 3D; the scene and its reconstruction;
the summary, the weights and the joint curves) up to :data:`MAX_TABS`, and a training tab (loss curves,
interpolation)."""

from __future__ import annotations

from nfmp.view import require_rerun
from nfmp.view.content import SceneRecord, ViewContent
from nfmp.view.scenes import scene_path

MAX_TABS = 32
"""Scenes that get a tab of their own; the viewer's load time grows with the views of the blueprint (200 scenes:
the tabs were drawn after 25 s with 16 tabs, after 90 s with 200), so the others are listed in one more tab."""
UNTABBED = "scenes_without_a_tab"
"""The text document listing the scenes beyond :data:`MAX_TABS`."""


def untabbed_text(content: ViewContent) -> str | None:
    """The list of the scenes without a tab of their own (markdown), or ``None`` when every scene has one."""
    rest = [record.name for record in content.scenes[MAX_TABS:]]
    if not rest:
        return None
    return (
        f"{len(rest)} more scenes are in this recording without a tab of their own (each under `scenes/<name>`): "
        "select one in the streams panel and drag it into a view, or record fewer scenes.\n\n" + ", ".join(rest)
    )


def blueprint(content: ViewContent):
    """The :class:`rerun.blueprint.Blueprint` of ``content``: a tab for each of the first :data:`MAX_TABS` scenes,
    one listing the others, and the training tab."""
    rrb = require_rerun().blueprint
    tabs = [_scene_tab(rrb, content, record) for record in content.scenes[:MAX_TABS]]
    if untabbed_text(content) is not None:
        tabs.append(rrb.TextDocumentView(origin=UNTABBED, name=f"{len(content.scenes) - MAX_TABS} more scenes"))
    if content.log or content.interpolation:
        tabs.append(_training_tab(rrb, content))
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(state="expanded"), collapse_panels=False)


def _scene_tab(rrb, content: ViewContent, record: SceneRecord):
    base = scene_path(record.name)
    world = rrb.Spatial3DView(origin=f"{base}/world", name="robot and tool paths")
    if content.scene_modality == "rgb":
        pictures = [rrb.Spatial2DView(origin=f"{base}/scene", name="scene")]
        if record.reconstruction is not None:
            pictures.append(rrb.Spatial2DView(origin=f"{base}/reconstruction", name="reconstruction"))
        # Without a robot or tool positions there is nothing 3-D to draw for an image scene.
        drawn = content.robot is not None or content.positions_are_tool
        left = rrb.Vertical(world, rrb.Horizontal(*pictures), row_shares=[2, 1]) if drawn else rrb.Horizontal(*pictures)
    else:
        left = world
    right = [rrb.TextDocumentView(origin=f"{base}/summary", name="summary")]
    if record.weights is not None:
        right.append(rrb.BarChartView(origin=f"{base}/weights", name="weights over the training demos"))
    right.append(rrb.TimeSeriesView(origin=f"{base}/joints", name=f"joints ({content.units})"))
    if record.expert is not None and record.modes is not None and (content.robot is not None or content.positions_are_tool):
        right.append(rrb.TimeSeriesView(origin=f"{base}/tool_distance", name="tool tip to the expert's (m)"))
    return rrb.Horizontal(left, rrb.Vertical(*right), column_shares=[3, 2], name=record.name)


def _training_tab(rrb, content: ViewContent):
    views = []
    if content.log:
        views.append(rrb.TimeSeriesView(origin="training/loss", name="losses", axis_y=rrb.ScalarAxis(zoom_lock=False)))
    if content.interpolation:
        first, last = content.interpolation_between
        view = rrb.Spatial2DView if content.scene_modality == "rgb" else rrb.Spatial3DView
        views.append(view(origin="training/interpolation" if content.scene_modality == "rgb" else "training/world/interpolation", name=f"interpolation {first} -> {last}"))
    return rrb.Horizontal(*views, name="training")
