"""The on-disk dataset format: a folder a person can read.

Layout::

    DATA_DIR/
      manifest.json
      <demo name>/scene.png            the scene, in its modality's file format (``rgb``: an 8-bit RGB image;
                                       RGBA and grey are converted)
      <demo name>/trajectory.csv       header row; optional first column ``t`` (or ``time``); one column per
                                       joint, named as in ``joint_names`` (any order)
                  (or trajectory.npy)  (T, n) float array, time stamps evenly spaced

``manifest.json``::

    {"format": "nfmp-dataset", "version": 1,
     "task": "peg-in-hole", "scene_modality": "rgb",
     "joint_names": ["shoulder_pan", ...], "units": "rad",
     "task_parameter_bounds": {"x": [0.5, 0.8], ...},      # optional
     "metadata": {...},                                    # optional, free-form
     "joint_limits": {"shoulder_pan": [-6.28, 6.28], ...}, # optional, every joint (nfmp.safety)
     "max_joint_step": 0.109,                              # optional, per step of 100 rows (nfmp.safety)
     "robot": {"urdf": "robot.urdf", "tool_frame": "tcp"}, # optional: the robot's URDF (beside the manifest or an
                                                           # absolute path) and tool frame (nfmp.kinematics)
     "demos": [{"name": "demo_000", "scene": "demo_000/scene.png",
                "trajectory": "demo_000/trajectory.csv",
                "task_parameters": {"x": 0.5, ...}}, ...]}

A scene with several demonstrated motions lists them instead of ``"trajectory"``:
``"trajectories": ["demo_000/trajectory_0.csv", "demo_000/trajectory_1.csv"]`` (one embedding for the scene, every
trajectory a valid motion in it); ``"trajectory": F`` means ``"trajectories": [F]``.

CSV columns are matched to ``joint_names`` by their header names (a missing or extra name is an error); a byte-order
mark (spreadsheets write one) is ignored. Time stamps in a CSV ``t`` or ``time`` column may be in any unit; they are normalised to [0, 1]. Trajectories may have any
number of rows; :meth:`DemonstrationSet.trajectories` resamples them onto a common grid. Writing then reading a
dataset gives back identical arrays.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from nfmp.codecs import SceneCodec, scene_codec
from nfmp.data.demonstration import Demonstration, DemonstrationSet, Trajectory, normalise_times
from nfmp.errors import ConfigError, DatasetError
from nfmp.kinematics import RobotDescription, read_robot_description

MANIFEST_NAME = "manifest.json"
FORMAT_NAME = "nfmp-dataset"
FORMAT_VERSION = 1
ROBOT_FILE = "robot.urdf"
"""Where :func:`write_dataset` writes a dataset's robot description."""
TIME_COLUMNS = ("t", "time")
_REQUIRED_KEYS = ("task", "scene_modality", "joint_names", "units", "demos")


def load_dataset(path: str | os.PathLike) -> DemonstrationSet:
    """Read and validate a dataset folder; raise :class:`DatasetError` naming the file and problem."""
    root = Path(path)
    if not root.is_dir():
        raise DatasetError(root, "dataset folder does not exist" if not root.exists() else "is not a folder")
    manifest_path = root / MANIFEST_NAME
    manifest = _read_manifest(manifest_path)
    joint_names = [str(n) for n in manifest["joint_names"]]
    bounds = _parse_bounds(manifest.get("task_parameter_bounds", {}), manifest_path)
    codec = _codec(manifest["scene_modality"], manifest_path)
    demos = [_read_demo(root, entry, index, codec, joint_names, manifest_path) for index, entry in enumerate(manifest["demos"])]
    dataset = DemonstrationSet(
        task=str(manifest["task"]),
        scene_modality=str(manifest["scene_modality"]),
        joint_names=joint_names,
        units=str(manifest["units"]),
        demos=demos,
        task_parameter_bounds=bounds,
        metadata=dict(manifest.get("metadata", {})),
        joint_limits=_parse_bounds(manifest.get("joint_limits", {}), manifest_path, "joint_limits"),
        max_joint_step=_parse_step(manifest.get("max_joint_step"), manifest_path),
        robot=_read_robot(root, manifest.get("robot"), manifest_path),
    )
    dataset.validate(str(manifest_path))
    return dataset


def write_dataset(dataset: DemonstrationSet, path: str | os.PathLike, trajectory_format: str = "csv", overwrite: bool = False) -> Path:
    """Write ``dataset`` to the folder ``path`` and return the manifest path.

    The folder is written beside ``path`` and renamed into place when complete, so an interrupted write leaves no
    half-written dataset. A ``path`` that exists and is not an empty folder is refused unless ``overwrite``, which
    replaces it whole (no stale demo folders stay behind). ``trajectory_format`` is ``csv`` (with a ``t`` column) or
    ``npy`` (evenly spaced demos only).
    """
    dataset.validate("dataset to write")
    with DatasetWriter(dataset, path, trajectory_format, overwrite) as writer:
        for demo in dataset.demos:
            writer.add(demo)
        return writer.finish()


class DatasetWriter:
    """Writes a dataset folder one demo at a time, so that a dataset larger than memory can be written: each
    :meth:`add` checks the demo against the header and writes its files into a staging folder beside ``path``;
    :meth:`finish` writes the manifest and renames the folder into place. Leaving the ``with`` block without
    :meth:`finish` (an error, an interruption) removes the staging folder: the output is written whole or not at
    all.

    Args:
        header: the dataset's metadata (task, modality, joints, units, bounds, limits, robot); its ``demos`` are
            ignored.
        path: the dataset folder; one that exists and is not empty is refused unless ``overwrite`` (then it is
            replaced whole at :meth:`finish`).
        trajectory_format: ``csv`` (with a ``t`` column) or ``npy`` (evenly spaced demos only).
    """

    def __init__(self, header: DemonstrationSet, path: str | os.PathLike, trajectory_format: str = "csv", overwrite: bool = False) -> None:
        if trajectory_format not in ("csv", "npy"):
            raise ValueError(f"trajectory_format must be 'csv' or 'npy', got {trajectory_format!r}")
        self.header = dataclasses.replace(header, demos=[])
        self.header.validate_header("dataset to write")
        self.root = Path(path)
        check_dataset_folder(self.root, overwrite)
        self.trajectory_format = trajectory_format
        self.staging = staging_folder(self.root)
        self._entries: list[dict] = []
        self._signature: list | None = None

    def __enter__(self) -> DatasetWriter:
        self.root.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(self.staging, ignore_errors=True)
        self.staging.mkdir(parents=True)
        return self

    def __exit__(self, *exc_info) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, demo: Demonstration) -> Path:
        """Check ``demo`` (:meth:`DemonstrationSet.validate_demo`; its name must be new) and write its files;
        returns its folder (in the staging folder), where a caller may put more files (they are kept, not read)."""
        if any(entry["name"] == demo.name for entry in self._entries):
            raise DatasetError("dataset to write", f"duplicate demo names: [{demo.name!r}]")
        self._signature = self.header.validate_demo(demo, "dataset to write", self._signature)
        self._entries.append(_write_demo(demo, self.header, self.staging, self.trajectory_format))
        return self.staging / demo.name

    def finish(self) -> Path:
        """Write the manifest, move the folder into place (replacing what was there) and return the manifest path."""
        if not self._entries:
            raise DatasetError("dataset to write", "the dataset has no demonstrations")
        _write_manifest(self.header, self._entries, self.staging)
        publish_folder(self.staging, self.root)
        return self.root / MANIFEST_NAME


def staging_folder(path: str | os.PathLike) -> Path:
    """Where a folder meant for ``path`` is written before :func:`publish_folder` moves it there: beside it,
    hidden, named after this process."""
    root = Path(path)
    return root.parent / f".{root.name}.partial-{os.getpid()}"


def publish_folder(staging: Path, root: Path) -> None:
    """Move the complete folder ``staging`` to ``root``, replacing what is there whole (no stale files stay)."""
    if root.exists():
        retired = root.parent / f".{root.name}.replaced-{os.getpid()}"
        os.replace(root, retired)
        os.replace(staging, root)
        if retired.is_dir():
            shutil.rmtree(retired)
        else:
            retired.unlink()
    else:
        os.replace(staging, root)


def check_dataset_folder(path: str | os.PathLike, overwrite: bool) -> None:
    """Refuse to write a dataset to ``path`` if it exists and is not an empty folder, unless ``overwrite``."""
    root = Path(path)
    if root.exists() and not overwrite and (not root.is_dir() or any(root.iterdir())):
        raise DatasetError(root, "already exists and is not an empty folder; choose a new folder or overwrite it (--overwrite)")


def _write_demo(demo: Demonstration, dataset: DemonstrationSet, root: Path, trajectory_format: str) -> dict:
    """Write one demo's scene and trajectories under ``root``; returns its manifest entry."""
    codec = dataset.codec
    (root / demo.name).mkdir(parents=True, exist_ok=True)
    scene_file = f"{demo.name}/{codec.file_name}"
    codec.write(demo.scene, root / scene_file)
    stems = ["trajectory"] if len(demo.trajectories) == 1 else [f"trajectory_{k}" for k in range(len(demo.trajectories))]
    files = [f"{demo.name}/{stem}.{trajectory_format}" for stem in stems]
    for trajectory, file in zip(demo.trajectories, files):
        _write_trajectory(root / file, trajectory, dataset.joint_names, f"demo {demo.name!r}")
    listed = {"trajectory": files[0]} if len(files) == 1 else {"trajectories": files}
    return {"name": demo.name, "scene": scene_file, **listed, "task_parameters": demo.task_parameters}


def _write_manifest(dataset: DemonstrationSet, entries: list[dict], root: Path) -> None:
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "task": dataset.task,
        "scene_modality": dataset.scene_modality,
        "joint_names": dataset.joint_names,
        "units": dataset.units,
        "task_parameter_bounds": {k: [float(lo), float(hi)] for k, (lo, hi) in dataset.task_parameter_bounds.items()},
        "metadata": dataset.metadata,
        **({"joint_limits": {k: [float(lo), float(hi)] for k, (lo, hi) in dataset.joint_limits.items()}} if dataset.joint_limits else {}),
        **({"max_joint_step": dataset.max_joint_step} if dataset.max_joint_step is not None else {}),
        **({"robot": {"urdf": ROBOT_FILE, "tool_frame": dataset.robot.tool_frame}} if dataset.robot is not None else {}),
        "demos": entries,
    }
    if dataset.robot is not None:
        (root / ROBOT_FILE).write_text(dataset.robot.urdf, encoding="utf-8")
    (root / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n")


def read_scene_file(path: str | os.PathLike, modality: str = "rgb") -> Any:
    """Read one scene file of the named modality (for ``rgb`` a PNG/JPEG as an ``(H, W, 3)`` uint8 array)."""
    return _codec(modality, Path(path)).read(Path(path))


def read_trajectory_file(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, list[str] | None]:
    """Read a trajectory file: returns ``(times (T,), values (T, n), column names or None)``.

    CSV files have a header; a first column named ``t`` or ``time`` gives time stamps, otherwise they are evenly
    spaced.
    NPY files hold a float ``(T, n)`` array and are never unpickled.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "trajectory file does not exist")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return _read_trajectory_csv(path)
    if suffix == ".npy":
        try:
            values = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as err:
            raise DatasetError(path, f"not a readable .npy array ({err})") from None
        if values.dtype.kind not in "fiu":
            raise DatasetError(path, f"expected a numeric array, got dtype {values.dtype}")
        if values.ndim != 2:
            raise DatasetError(path, f"expected a 2-D array (T, n), got shape {values.shape}")
        values = values.astype(np.float64)
        return np.linspace(0.0, 1.0, len(values)), values, None
    raise DatasetError(path, f"unsupported trajectory file type {suffix!r}; use .csv or .npy")


def _read_manifest(path: Path) -> dict:
    if not path.is_file():
        raise DatasetError(path, "manifest.json is missing; every dataset folder needs one")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(path, f"not valid JSON ({err})") from None
    if not isinstance(manifest, dict):
        raise DatasetError(path, "the manifest must be a JSON object")
    if manifest.get("format", FORMAT_NAME) != FORMAT_NAME:
        raise DatasetError(path, f"format is {manifest.get('format')!r}, expected {FORMAT_NAME!r}")
    if manifest.get("version", FORMAT_VERSION) != FORMAT_VERSION:
        raise DatasetError(path, f"unsupported format version {manifest.get('version')!r}; this nfmp reads {FORMAT_VERSION}")
    missing = [k for k in _REQUIRED_KEYS if k not in manifest]
    if missing:
        raise DatasetError(path, f"missing required key(s): {', '.join(missing)}")
    for key in ("task", "scene_modality", "units"):
        if not isinstance(manifest[key], str):
            raise DatasetError(path, f"{key} must be a string, got {manifest[key]!r}")
    if not isinstance(manifest["joint_names"], list) or not all(isinstance(n, str) and n for n in manifest["joint_names"]):
        raise DatasetError(path, "joint_names must be a list of non-empty strings")
    if not isinstance(manifest["demos"], list):
        raise DatasetError(path, "demos must be a list")
    if not isinstance(manifest.get("metadata", {}), dict):
        raise DatasetError(path, "metadata must be an object")
    return manifest


def _parse_bounds(raw: object, manifest_path: Path, key: str = "task_parameter_bounds") -> dict[str, tuple[float, float]]:
    if not isinstance(raw, dict):
        raise DatasetError(manifest_path, f"{key} must be an object {{name: [low, high]}}")
    bounds = {}
    for name, value in raw.items():
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise DatasetError(manifest_path, f"{key}[{name!r}] must be [low, high], got {value!r}")
        bounds[str(name)] = (float(value[0]), float(value[1]))
    return bounds


def _parse_step(raw: object, manifest_path: Path) -> float | None:
    if raw is None:
        return None
    if not isinstance(raw, (int, float)) or isinstance(raw, bool):
        raise DatasetError(manifest_path, f"max_joint_step must be a number, got {raw!r}")
    return float(raw)


def _read_robot(root: Path, raw: object, manifest_path: Path) -> RobotDescription | None:
    """The manifest's ``robot`` entry, its URDF read (relative paths from the dataset folder), or ``None``."""
    if raw is None:
        return None
    if not isinstance(raw, dict) or not isinstance(raw.get("urdf"), str) or not isinstance(raw.get("tool_frame"), str):
        raise DatasetError(manifest_path, f'robot must be {{"urdf": FILE, "tool_frame": FRAME}}, got {raw!r}')
    return read_robot_description(root / raw["urdf"], raw["tool_frame"])


def _codec(name: object, where: Path) -> SceneCodec:
    try:
        return scene_codec(str(name))
    except ConfigError as err:
        raise DatasetError(where, str(err)) from None


def _read_demo(root: Path, entry: object, index: int, codec: SceneCodec, joint_names: list[str], manifest_path: Path) -> Demonstration:
    where = f"{manifest_path}: demos[{index}]"
    if not isinstance(entry, dict):
        raise DatasetError(where, "each demo must be an object with name, scene and trajectory (or trajectories)")
    for key in ("name", "scene"):
        if key not in entry:
            raise DatasetError(where, f"missing key {key!r}")
    if not isinstance(entry["name"], str) or not entry["name"]:
        raise DatasetError(where, f"name must be a non-empty string, got {entry['name']!r}")
    if ("trajectory" in entry) == ("trajectories" in entry):
        raise DatasetError(where, "give exactly one of 'trajectory' (a file) and 'trajectories' (a list of files)")
    files = [entry["trajectory"]] if "trajectory" in entry else entry["trajectories"]
    if not isinstance(files, list) or not files:
        raise DatasetError(where, f"'trajectories' must be a non-empty list of files, got {files!r}")
    scene = codec.read(_inside(root, entry["scene"], where))
    trajectories = [_read_checked_trajectory(_inside(root, file, where), joint_names) for file in files]
    parameters = entry.get("task_parameters", {})
    if not isinstance(parameters, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in parameters.values()):
        raise DatasetError(where, f"task_parameters must be an object {{name: number}}, got {parameters!r}")
    return Demonstration(name=str(entry["name"]), scene=scene, trajectories=trajectories, task_parameters=parameters)


def _read_checked_trajectory(path: Path, joint_names: list[str]) -> Trajectory:
    """A trajectory file's values with its columns in the manifest's joint order (CSV columns are matched by name)."""
    times, values, columns = read_trajectory_file(path)
    num_joints = len(joint_names)
    if columns is not None:
        missing = [name for name in joint_names if name not in columns]
        extra = [name for name in columns if name not in joint_names]
        if missing or extra or len(columns) != num_joints:
            raise DatasetError(
                path, f"its columns {columns} do not match the manifest's joint_names {joint_names} (missing {missing}, unexpected {extra})"
            )
        values = values[:, [columns.index(name) for name in joint_names]]
    if values.shape[1] != num_joints:
        raise DatasetError(path, f"has {values.shape[1]} columns but the manifest declares {num_joints} joints")
    bad_rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad_rows.size:
        raise DatasetError(path, f"NaN or infinite values in data row(s) {(bad_rows[:5] + 1).tolist()}")
    return Trajectory(values, times)


def _inside(root: Path, relative: object, where: str) -> Path:
    if not isinstance(relative, str) or not relative:
        raise DatasetError(where, f"file path must be a non-empty string, got {relative!r}")
    path = (root / relative).resolve()
    if root.resolve() not in path.parents:
        raise DatasetError(where, f"file path {relative!r} points outside the dataset folder")
    return path


def _read_trajectory_csv(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    try:
        text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's byte-order mark is not part of the header
    except UnicodeDecodeError:
        raise DatasetError(path, "not a text CSV file") from None
    rows = [row for row in csv.reader(io.StringIO(text)) if row]
    if len(rows) < 2:
        raise DatasetError(path, "needs a header row and at least one data row")
    header = [h.strip() for h in rows[0]]
    data = []
    for line_number, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise DatasetError(path, f"line {line_number} has {len(row)} values, the header has {len(header)}")
        try:
            data.append([float(v) for v in row])
        except ValueError:
            raise DatasetError(path, f"line {line_number} has a non-numeric value: {row}") from None
    values = np.array(data, dtype=np.float64)
    if header[0].lower() in TIME_COLUMNS:
        stamps, values, header = values[:, 0], values[:, 1:], header[1:]
        if not np.isfinite(stamps).all():
            raise DatasetError(path, "the t column has NaN or infinite values")
        if np.any(np.diff(stamps) <= 0):
            raise DatasetError(path, "the t column must be strictly increasing")
        times = normalise_times(stamps)
    else:
        times = np.linspace(0.0, 1.0, len(values))
    return times, values, header


def _write_trajectory(path: Path, trajectory: Trajectory, joint_names: list[str], where: str) -> None:
    if path.suffix == ".npy":
        if not np.array_equal(trajectory.times, np.linspace(0.0, 1.0, len(trajectory.times))):
            raise ValueError(f"{where} has uneven time stamps; write it as csv")
        np.save(path, trajectory.values, allow_pickle=False)
        return
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", *joint_names])
        for stamp, row in zip(trajectory.times, trajectory.values):
            writer.writerow([repr(float(stamp)), *(repr(float(v)) for v in row)])
