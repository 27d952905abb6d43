"""What ``nfmp view`` shows, as plain data, gathered from a dataset, a run and a predictions file.

:func:`dataset_content` takes a dataset alone (its scenes and expert motions); :func:`run_content` a run with,
optionally, the dataset of its test scenes (predicted by the run, or read from a predictions ``.json`` of ``nfmp
predict``) and its training log. Every mismatch (a dataset of another task, predictions of another run) is refused
here, naming the file, before anything is recorded; nothing here needs rerun.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nfmp.errors import ConfigError, DatasetError
from nfmp.kinematics import RobotDescription

if TYPE_CHECKING:
    from nfmp.codecs.depth import DepthView, PinholeCamera
    from nfmp.data import DatasetSummary, DemonstrationSet
    from nfmp.methods import Method, MethodPrediction

DATASET_STEPS = 100
"""Time steps a dataset's expert motions are resampled onto when no run sets them (the training default)."""
INTERPOLATION_FRAMES = 9
"""Scenes along the interpolation between two training embeddings."""


@dataclass(frozen=True)
class SceneRecord:
    """One scene of the recording.

    Attributes:
        name: the scene (demo) name, its entity is ``scenes/<name>``.
        observation: the scene in its modality's form (RGB: ``(H, W, 3)`` uint8; sdf: surface samples).
        expert: ``(K, T, n)`` the demonstrated trajectories, or ``None`` (a scene without).
        modes: ``(K, T, n)`` the predicted trajectories, best first (one for a single-valued method), or ``None``.
        costs: ``(K,)`` the cost of each mode, or ``None``.
        reconstruction: the scene as the method explained it (its modality's export form), or ``None``.
        reconstruction_error: the scene reconstruction MSE at the test-time embedding, or ``None``.
        weights: ``(N_train,)`` the convex weights over the training demos, or ``None``.
        verdict: the out-of-distribution flag (``in_distribution``, ``novelty``, ``scene_error_bound``,
            ``novelty_limit`` where the run has them; empty for an uncalibrated run or a dataset).
        depth_views: the depth images the scene was fused from, with their cameras (empty where none are found).
    """

    name: str
    observation: Any
    expert: np.ndarray | None = None
    modes: np.ndarray | None = None
    costs: np.ndarray | None = None
    reconstruction: Any = None
    reconstruction_error: float | None = None
    weights: np.ndarray | None = None
    verdict: dict = field(default_factory=dict)
    depth_views: list[DepthView] = field(default_factory=list)

    @property
    def predicted(self) -> np.ndarray | None:
        """``(T, n)`` the best predicted trajectory, or ``None``."""
        return None if self.modes is None else self.modes[0]


@dataclass(frozen=True)
class ViewContent:
    """Everything one recording shows.

    Attributes:
        title: what it is of (the run or dataset folder), the recording's name.
        scene_modality: ``rgb`` or ``sdf``.
        joint_names: one name per trajectory column.
        units: the columns' unit (``rad``, ``m``).
        steps: the time steps ``T`` of every trajectory (the ``step`` timeline).
        scenes: one record per scene.
        robot: the robot the columns are the joints of, or ``None``.
        training_demos: the training demos the weights are over (empty for a dataset).
        log: the run's ``log.jsonl`` rows (empty without one).
        interpolation: the scenes the run reconstructs along the straight line between two training embeddings.
        interpolation_between: the names of those two training demos, or ``None``.
        depth_cameras: the depth cameras every scene is seen by (a surface dataset's ``depth_cameras`` metadata), drawn
            where a scene has no depth views of its own.
    """

    title: str
    scene_modality: str
    joint_names: list[str]
    units: str
    steps: int
    scenes: list[SceneRecord]
    robot: RobotDescription | None = None
    training_demos: list[str] = field(default_factory=list)
    log: list[dict] = field(default_factory=list)
    interpolation: list[Any] = field(default_factory=list)
    interpolation_between: tuple[str, str] | None = None
    depth_cameras: list[PinholeCamera] = field(default_factory=list)

    @property
    def positions_are_tool(self) -> bool:
        """Whether the columns are the tool's own position (three columns in m, as pick-place-wall's)."""
        return self.robot is None and self.units == "m" and len(self.joint_names) == 3


def is_dataset_folder(path: Path) -> bool:
    """Whether ``path`` is a dataset folder (it has a ``manifest.json``) rather than a run folder."""
    return (Path(path) / "manifest.json").is_file()


def dataset_content(dataset: DemonstrationSet, title: str, robot: RobotDescription | None = None, steps: int = DATASET_STEPS) -> ViewContent:
    """A dataset alone: each demo's scene and expert motions at ``steps`` steps; ``robot`` over the dataset's."""
    groups = dataset.trajectory_groups(steps)
    scenes = [SceneRecord(demo.name, demo.scene, expert) for demo, expert in zip(dataset.demos, groups)]
    return ViewContent(title, dataset.scene_modality, list(dataset.joint_names), dataset.units, steps, scenes, robot or dataset.robot)


def with_depth(content: ViewContent, dataset: DemonstrationSet, folder: Path | None = None, depth_dir: Path | None = None) -> ViewContent:
    """``content`` with the depth cameras of ``dataset``'s metadata and each scene's depth views: the
    ``cameras.json`` of ``depth_dir/<demo>`` (``nfmp generate --depth-views DIR``) or, without ``depth_dir``, of the
    dataset ``folder``'s ``<demo>/views`` (``nfmp import rosbag --depth``); :class:`ConfigError` for a ``depth_dir``
    that holds no scene's views."""
    from nfmp.codecs.depth import camera_from_dict, read_cameras
    from nfmp.interop.rosbag_depth import VIEWS_FOLDER

    cameras = [camera_from_dict(entry, f"{folder or content.title}: metadata depth_cameras[{k}]") for k, entry in enumerate(dataset.metadata.get("depth_cameras", []))]
    if depth_dir is not None:
        places = {r.name: Path(depth_dir) / r.name for r in content.scenes}
    else:
        places = {} if folder is None else {r.name: Path(folder) / r.name / VIEWS_FOLDER for r in content.scenes}
    found = {name: read_cameras(place / "cameras.json")[0] for name, place in places.items() if (place / "cameras.json").is_file()}
    if depth_dir is not None and not found:
        raise ConfigError(f"{depth_dir}: --depth-views has no <demo>/cameras.json of any scene here (as nfmp generate --depth-views DIR writes)")
    scenes = [replace(r, depth_views=found.get(r.name, [])) for r in content.scenes]
    return replace(content, scenes=scenes, depth_cameras=cameras)


def run_content(
    method: Method,
    run_dir: Path,
    dataset: DemonstrationSet | None = None,
    predictions: Path | None = None,
    robot: RobotDescription | None = None,
    show_progress: bool = False,
    prediction: MethodPrediction | None = None,
) -> ViewContent:
    """A run: its training log and interpolation and, with ``dataset``, every scene of it with the run's motions
    (predicted now, given as ``prediction`` (an evaluation's), or read from the ``predictions`` file of ``nfmp
    predict``), reconstruction, error, verdict and weights."""
    info = method.dataset
    log = read_log(Path(run_dir) / "log.jsonl")
    between, interpolation = None, []
    if method.renders_scenes and len(info.demo_names) > 1:
        first, last = 0, len(info.demo_names) - 1
        mix = np.linspace(0.0, 1.0, INTERPOLATION_FRAMES)[:, None]
        weights = np.zeros((INTERPOLATION_FRAMES, len(info.demo_names)))
        weights[:, first], weights[:, last] = 1.0 - mix[:, 0], mix[:, 0]
        interpolation, between = method.reconstructions_at(weights), (info.demo_names[first], info.demo_names[last])
    robot = robot or (dataset.robot if dataset is not None else None) or (method.tool_space.robot if method.tool_space is not None else None)
    common = dict(robot=robot, training_demos=list(info.demo_names), log=log, interpolation=interpolation, interpolation_between=between)
    title = str(run_dir)
    if dataset is None:
        if predictions is not None:
            raise ConfigError("--predictions needs --data: the dataset whose scenes the predictions are of")
        return ViewContent(title, info.scene_modality, list(info.joint_names), info.units, info.trajectory_steps, [], **common)
    check_dataset_of_run(dataset, info, run_dir)
    if prediction is not None:
        scenes, steps = prediction_scenes(method, dataset, prediction), len(prediction.times)
    elif predictions is None:
        scenes, steps = _predicted_scenes(method, dataset, show_progress)
    else:
        scenes, steps = _scenes_of_file(predictions, method, dataset)
    return ViewContent(title, info.scene_modality, list(info.joint_names), info.units, steps, scenes, **common)


def check_dataset_of_run(dataset: DemonstrationSet, info: DatasetSummary, run_dir: Path) -> None:
    """Refuse a dataset whose task, scene modality or joints are not the run's (``info``: its
    :class:`nfmp.data.DatasetSummary`)."""
    for what, theirs, ours in (("task", dataset.task, info.task), ("scene modality", dataset.scene_modality, info.scene_modality)):
        if theirs != ours:
            raise DatasetError("--data", f"is a dataset of {what} {theirs!r}, but {run_dir} was trained on {what} {ours!r}")
    if list(dataset.joint_names) != list(info.joint_names):
        raise DatasetError("--data", f"has the joints {dataset.joint_names}, but {run_dir} was trained on {info.joint_names}")


def _predicted_scenes(method: Method, dataset: DemonstrationSet, show_progress: bool) -> tuple[list[SceneRecord], int]:
    """Every scene of ``dataset`` predicted by ``method`` at its training resolution."""
    steps = method.dataset.trajectory_steps
    parameters = dataset.task_parameter_matrix() if dataset.task_parameter_bounds else None
    prediction = method.predict(dataset.scene_list(), parameters, steps, show_progress=show_progress)
    return prediction_scenes(method, dataset, prediction), steps


def prediction_scenes(method: Method, dataset: DemonstrationSet, prediction: MethodPrediction) -> list[SceneRecord]:
    """The records of ``dataset``'s scenes from ``method``'s ``prediction`` of them (:meth:`Method.predict`, e.g.
    an evaluation's): every mode with its cost, the reconstruction at the test-time embedding, its error, the
    verdict and the weights."""
    steps = len(prediction.times)
    reconstructions = method.reconstructions(prediction) if method.renders_scenes else [None] * len(dataset)
    tto, verdict = prediction.tto, prediction.verdict
    scenes = []
    for i, (demo, expert, solutions) in enumerate(zip(dataset.demos, dataset.trajectory_groups(steps), prediction.solutions)):
        scenes.append(
            SceneRecord(
                demo.name, demo.scene, expert, solutions.trajectories, np.asarray(solutions.costs, dtype=np.float64), reconstructions[i],
                None if tto is None else float(tto.reconstruction_error[i]), None if tto is None else np.asarray(tto.weights[i]),
                {} if verdict is None else {**verdict.bounds(), **verdict.entry(i)},
            )
        )
    return scenes


def _scenes_of_file(path: Path, method: Method, dataset: DemonstrationSet) -> tuple[list[SceneRecord], int]:
    """Every scene of ``dataset`` with the motions, weights and verdict of the predictions file ``path``; the
    reconstructions rendered at the file's weights."""
    content = read_predictions(path, method, dataset)
    trajectories = np.asarray(content["trajectories"], dtype=np.float64)
    steps = trajectories.shape[1]
    entries = content["scenes"]
    weights = [None if "weights" not in e else np.asarray(e["weights"], dtype=np.float64) for e in entries]
    reconstructions = [None] * len(entries)
    if method.renders_scenes and all(w is not None for w in weights):
        reconstructions = method.reconstructions_at(np.stack(weights))
    scenes = []
    for i, (demo, expert, entry) in enumerate(zip(dataset.demos, dataset.trajectory_groups(steps), entries)):
        if "modes" in entry:
            modes = np.asarray([m["trajectory"] for m in entry["modes"]], dtype=np.float64)
            costs = np.asarray([m["cost"] for m in entry["modes"]], dtype=np.float64)
        else:
            modes, costs = trajectories[i][None], np.zeros(1)
        verdict = {k: entry[k] for k in ("scene_error_bound", "novelty_limit", "novelty", "in_distribution") if k in entry}
        scenes.append(SceneRecord(demo.name, demo.scene, expert, modes, costs, reconstructions[i], entry.get("reconstruction_mse"), weights[i], verdict))
    return scenes, steps


def read_predictions(path: Path, method: Method, dataset: DemonstrationSet) -> dict:
    """The JSON of ``nfmp predict --out FILE.json`` (``--modes all`` too), checked against the run and the
    dataset: :class:`DatasetError` naming ``path`` for a file that is not one, or of another run (other joints,
    weights over other training demos) or of other scenes (another count)."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise ConfigError(f"{path}: --predictions reads the .json file of nfmp predict --out FILE.json (it keeps the weights and every mode)")
    try:
        content = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(path, "does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(path, f"is not a readable predictions file ({err})") from None
    if not isinstance(content, dict) or not {"joint_names", "trajectories", "scenes"} <= set(content):
        raise DatasetError(path, "is not a predictions file of nfmp predict (it needs joint_names, trajectories and scenes)")
    info = method.dataset
    if list(content["joint_names"]) != list(info.joint_names):
        raise DatasetError(path, f"holds predictions of the joints {content['joint_names']}, but the run predicts {info.joint_names}: predictions of another run")
    try:
        trajectories = np.asarray(content["trajectories"], dtype=np.float64)
    except (TypeError, ValueError):
        raise DatasetError(path, "its trajectories are not a (scenes, steps, joints) array of numbers") from None
    entries = content["scenes"]
    if trajectories.ndim != 3 or trajectories.shape[2] != len(info.joint_names) or not isinstance(entries, list) or len(entries) != len(trajectories):
        raise DatasetError(path, f"its trajectories have the shape {trajectories.shape}, not (scenes, steps, {len(info.joint_names)}) with one scene entry each")
    if not np.isfinite(trajectories).all():
        raise DatasetError(path, "its trajectories have NaN or infinite values")
    if len(entries) != len(dataset):
        raise DatasetError(path, f"holds {len(entries)} scenes, but --data has {len(dataset)}: predictions of other scenes")
    training = len(info.demo_names)
    for entry in entries:
        if "weights" in entry and len(entry["weights"]) != training:
            raise DatasetError(path, f"its weights are over {len(entry['weights'])} training demos, but the run was trained on {training}: predictions of another run")
    return content


def read_log(path: Path) -> list[dict]:
    """The rows of a run's ``log.jsonl`` (empty when there is none); :class:`DatasetError` naming the file and
    line for a row that is not JSON."""
    if not path.is_file():
        return []
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            raise DatasetError(path, f"line {number} is not JSON ({err})") from None
        if isinstance(row, dict) and "step" in row:
            rows.append(row)
    return rows
