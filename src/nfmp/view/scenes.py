"""One scene's entities in a recording, under ``scenes/<name>``:

- ``scene`` and ``reconstruction``: the observed scene and the run's reconstruction of it at the test-time embedding
  (RGB: images; surfaces: ``world/scene/mesh`` with the signed-distance samples ``world/scene/samples`` coloured by
  distance, and the decoded marching-cubes mesh ``world/reconstruction/mesh``);
- ``summary``: the reconstruction error, novelty and out-of-distribution verdict, the training demos blended most,
  the modes' costs (a text document, and the same numbers as values: ``reconstruction_error``, ``novelty``,
  ``in_distribution``, ``mode_costs``);
- ``weights``: a bar chart of the convex weights over the training demos;
- ``joints/predicted``, ``joints/expert`` and, with several modes, ``joints/mode_<k>``: the joint values at each
  step of the ``step`` timeline;
- ``world/robot/predicted`` and ``world/robot/expert``: the animated robot (:mod:`nfmp.view.robot`), or for
  motions that are tool positions their ``tool`` point at each step;
  ``world/tool_path/predicted``, ``world/tool_path/expert_<k>`` and ``world/modes/mode_<k>``: the tool-tip paths as
  line strips (every mode, best first, labelled with its cost); ``tool_distance``: the predicted tool tip's
  distance to the expert's at each step;
- ``world/cameras/view_<k>``: the depth cameras (a pinhole frustum at the camera's pose) and, where the scene's
  depth images were found, ``world/cameras/view_<k>/depth`` (metres).
"""

from __future__ import annotations

import io
from typing import TYPE_CHECKING, Any

import numpy as np

from nfmp.metrics import joint_error, nearest_trajectories, unit_factor
from nfmp.view import require_rerun
from nfmp.view.content import SceneRecord, ViewContent
from nfmp.view.robot import STEP_TIMELINE, RobotFigure, log_robot, log_tool

if TYPE_CHECKING:
    from nfmp.codecs.depth import PinholeCamera

PREDICTED = (230, 120, 30)
EXPERT = (40, 170, 60)
MODE_COLOURS = ((230, 120, 30), (60, 110, 220), (200, 50, 160), (120, 120, 120), (30, 170, 170))
SAMPLES_SHOWN = 20000
"""Signed-distance samples drawn per surface scene at most (an even subset of them)."""


def scene_path(name: str) -> str:
    """The entity of scene ``name``: ``scenes/<name>`` (the name escaped as one entity path part)."""
    return f"scenes/{require_rerun().escape_entity_path_part(name)}"


def log_scene(rec, content: ViewContent, record: SceneRecord, figure: RobotFigure | None) -> None:
    """Log every entity of ``record`` (see the module) to the recording stream ``rec``."""
    rr = require_rerun()
    base = scene_path(record.name)
    log_observation(rec, base, "scene", record.observation, content.scene_modality)
    if record.reconstruction is not None:
        log_observation(rec, base, "reconstruction", record.reconstruction, content.scene_modality)
    rec.log(f"{base}/summary", rr.TextDocument(summary_text(content, record), media_type=rr.MediaType.MARKDOWN), static=True)
    values = {
        key: value
        for key, value in (
            ("reconstruction_error", record.reconstruction_error),
            ("novelty", record.verdict.get("novelty")),
            ("in_distribution", record.verdict.get("in_distribution")),
            ("mode_costs", None if record.costs is None else list(map(float, record.costs))),
        )
        if value is not None
    }
    if values:
        rec.log(f"{base}/summary", rr.AnyValues(**values), static=True)
    if record.weights is not None:
        rec.log(f"{base}/weights", rr.BarChart(record.weights), static=True)
    steps = np.arange(content.steps)
    for kind, trajectory in _animated(record):
        log_series(rec, f"{base}/joints/{kind}", STEP_TIMELINE, steps, trajectory, [f"{kind} {j}" for j in content.joint_names])
    if record.modes is not None and len(record.modes) > 1:
        for k, (mode, cost) in enumerate(zip(record.modes, record.costs)):
            log_series(rec, f"{base}/joints/mode_{k}", STEP_TIMELINE, steps, mode, [f"mode {k} (cost {cost:.3g}) {j}" for j in content.joint_names])
    _log_motions(rec, base, content, record, figure)
    cameras = [view.camera for view in record.depth_views] or content.depth_cameras
    for k, camera in enumerate(cameras):
        log_camera(rec, f"{base}/world/cameras/view_{k}", camera, record.depth_views[k].depth if record.depth_views else None)


def log_camera(rec, path: str, camera: PinholeCamera, depth: np.ndarray | None = None) -> None:
    """The depth camera ``camera`` as the pinhole frustum ``path`` at its pose (OpenCV axes: x right, y down, z
    forward) and, if given, its depth image ``depth (H, W)`` (m, 0 where nothing was measured) as ``path/depth``."""
    rr = require_rerun()
    pose = np.asarray(camera.camera_to_world, dtype=np.float64)
    rec.log(path, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]), static=True)
    intrinsics = [[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]]
    rec.log(path, rr.Pinhole(image_from_camera=intrinsics, resolution=[camera.width, camera.height], camera_xyz=rr.ViewCoordinates.RDF), static=True)
    if depth is not None:
        rec.log(f"{path}/depth", rr.DepthImage(np.asarray(depth, dtype=np.float32), meter=1.0), static=True)


def _log_motions(rec, base: str, content: ViewContent, record: SceneRecord, figure: RobotFigure | None) -> None:
    """The robot along the best predicted and the first expert trajectory, every tool path and mode."""
    rr = require_rerun()
    if figure is None and not content.positions_are_tool:
        return
    path = (lambda joints: joints) if figure is None else figure.tool_path
    # The expert's robot is thinner, so that the predicted one shows around it where the two overlap; only the first
    # robot drawn has meshes (two meshes at one pose flicker into each other, and each copy of them is ~0.4 MB).
    for k, (kind, trajectory) in enumerate(_animated(record)):
        colour, radius = (PREDICTED, 0.014) if kind == "predicted" else (EXPERT, 0.008)
        if figure is None:
            log_tool(rec, f"{base}/world/robot/{kind}/tool", trajectory, colour, 2.5 * radius)
        else:
            log_robot(rec, f"{base}/world/robot/{kind}", figure.poses(trajectory), colour, radius, meshes=k == 0)
    experts = [] if record.expert is None else [path(t) for t in record.expert]
    for k, tool in enumerate(experts):
        rec.log(f"{base}/world/tool_path/expert_{k}", rr.LineStrips3D([tool], colors=[EXPERT], radii=[0.004], labels=[f"expert {k}"]), static=True)
    if record.modes is None:
        return
    predicted = path(record.predicted)
    rec.log(f"{base}/world/tool_path/predicted", rr.LineStrips3D([predicted], colors=[PREDICTED], radii=[0.005], labels=["predicted"]), static=True)
    if len(record.modes) > 1:
        for k, (mode, cost) in enumerate(zip(record.modes, record.costs)):
            colour = MODE_COLOURS[k % len(MODE_COLOURS)]
            rec.log(f"{base}/world/modes/mode_{k}", rr.LineStrips3D([path(mode)], colors=[colour], radii=[0.004], labels=[f"mode {k}: cost {cost:.3g}"]), static=True)
    if experts:
        distance = np.min([np.linalg.norm(predicted - tool, axis=1) for tool in experts], axis=0)
        log_series(rec, f"{base}/tool_distance", STEP_TIMELINE, np.arange(len(distance)), distance, ["tool tip to the nearest expert's (m)"])


def log_series(rec, path: str, timeline: str, sequence: np.ndarray, values: np.ndarray, names: list[str]) -> None:
    """Curves: ``values (K,)`` or ``(K, c)`` at the ``sequence (K,)`` of ``timeline``, one series per column, named
    ``names (c,)``."""
    rr = require_rerun()
    rec.send_columns(path, indexes=[rr.TimeColumn(timeline, sequence=sequence)], columns=rr.Scalars.columns(scalars=values))
    rec.log(path, rr.SeriesLines(names=names), static=True)


def _animated(record: SceneRecord) -> list[tuple[str, np.ndarray]]:
    """The trajectories ``(T, n)`` drawn along the ``step`` timeline: ``predicted`` (the best mode) and ``expert``
    (the first demonstrated one), where the record has them."""
    shown = [("predicted", record.predicted), ("expert", None if record.expert is None else record.expert[0])]
    return [(kind, trajectory) for kind, trajectory in shown if trajectory is not None]


def log_observation(rec, base: str, kind: str, observation: Any, modality: str, static: bool = True) -> None:
    """A scene observation or reconstruction as ``base/<kind>`` (RGB image) or under ``base/world/<kind>``
    (surface: ``mesh``, and ``samples`` coloured by signed distance where the observation has them)."""
    rr = require_rerun()
    if modality == "rgb":
        rec.log(f"{base}/{kind}", rr.EncodedImage(contents=png_bytes(np.asarray(observation)), media_type="image/png"), static=static)
        return
    mesh = observation if hasattr(observation, "faces") else observation.mesh
    if mesh is not None and not mesh.empty:
        rec.log(f"{base}/world/{kind}/mesh", rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces, albedo_factor=(170, 170, 200)), static=static)
    if hasattr(observation, "distances"):
        stride = max(1, len(observation.points) // SAMPLES_SHOWN)
        points, distances = observation.points[::stride], observation.distances[::stride]
        rec.log(f"{base}/world/{kind}/samples", rr.Points3D(points, colors=distance_colours(distances), radii=0.002), static=static)


def png_bytes(image: np.ndarray) -> bytes:
    """An ``(H, W, 3)`` uint8 image as PNG (lossless, about a third of the raw size of a rendered scene)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def distance_colours(distances: np.ndarray) -> np.ndarray:
    """``(P, 3)`` uint8 colours of signed distances ``(P,)``: blue inside, red outside, white at the surface,
    saturated at the largest absolute distance."""
    scale = float(np.abs(distances).max()) or 1.0
    d = np.clip(np.asarray(distances, dtype=np.float64) / scale, -1.0, 1.0)[:, None]
    white, red, blue = np.array([255.0, 255, 255]), np.array([220.0, 40, 40]), np.array([40.0, 80, 220])
    return np.where(d >= 0, white + d * (red - white), white - d * (blue - white)).astype(np.uint8)


def summary_text(content: ViewContent, record: SceneRecord, shown: int = 3) -> str:
    """The scene's numbers in words (markdown)."""
    lines = [f"**{record.name}**"]
    verdict = record.verdict
    if "in_distribution" in verdict:
        lines.append("in distribution" if verdict["in_distribution"] else "**OUT OF DISTRIBUTION**")
    if record.reconstruction_error is not None:
        bound = f" (bound {verdict['scene_error_bound']:.3e})" if "scene_error_bound" in verdict else ""
        lines.append(f"reconstruction error {record.reconstruction_error:.3e}{bound}")
    if "novelty" in verdict:
        lines.append(f"novelty {verdict['novelty']:.3g} (limit {verdict['novelty_limit']:.3g})")
    if record.weights is not None and content.training_demos:
        order = np.argsort(-record.weights)[:shown]
        lines.append("blends " + ", ".join(f"{content.training_demos[k]} {record.weights[k]:.2f}" for k in order if record.weights[k] > 0))
    if record.costs is not None and len(record.costs) > 1:
        lines.append(f"{len(record.costs)} modes, costs " + ", ".join(f"{c:.3g}" for c in record.costs))
    if record.predicted is not None and record.expert is not None:
        nearest = nearest_trajectories(record.predicted[None], [record.expert])
        factor, unit = unit_factor(content.units)
        lines.append(f"joint error to the nearest expert motion {factor * joint_error(record.predicted[None], nearest)[0]:.3g} {unit}")
    return "\n\n".join(lines)
