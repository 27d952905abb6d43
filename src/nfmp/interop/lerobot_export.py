"""``nfmp export lerobot``: an nfmp dataset as a LeRobot v3.0 dataset (:mod:`nfmp.interop.lerobot_layout`).

Every (scene, trajectory) pair is one episode with one frame per trajectory row: ``observation.state`` the joint
values (float64, so that they come back exactly; named by ``joint_names``), ``action`` the next row's values (the
target a position controller is sent; the last row repeats), ``observation.task_parameters`` where the dataset has
task parameters, ``timestamp`` the row's time in seconds at ``fps`` (``t * (T - 1) / fps``: ``frame_index / fps``
for an evenly spaced trajectory), and the camera ``observation.images.scene`` showing the scene, a still frame, for
every row. ``meta/nfmp.json`` keeps what LeRobot has no place for (units, joint limits, the robot, scene names and
which episodes share a scene), so that ``nfmp import lerobot`` gives the dataset back. Only ``rgb`` datasets: a
LeRobot camera is a video.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nfmp.data import DemonstrationSet, check_dataset_folder, load_dataset, publish_folder, staging_folder
from nfmp.errors import DatasetError, NfmpError
from nfmp.interop.common import require
from nfmp.interop.lerobot_layout import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    INFO_PATH,
    NFMP_PATH,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_PATH,
)
from nfmp.interop.video import CODECS, VideoWriter

CAMERA = "observation.images.scene"
STATE = "observation.state"
PARAMETERS = "observation.task_parameters"
TASKS_PANDAS = {
    "index_columns": ["task"],
    "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
    "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
    ],
    "creator": {"library": "pyarrow"},
    "pandas_version": "2.2.3",
}
"""The pandas metadata of ``meta/tasks.parquet``: LeRobot reads it with pandas and looks tasks up by the frame's
index, the task text (as ``pandas.DataFrame.to_parquet`` of a task-indexed frame writes it)."""


@dataclass(frozen=True)
class LeRobotExportConfig:
    """``nfmp export lerobot``'s options.

    Attributes:
        fps: frames per second of the episodes (each trajectory row is a frame).
        codec: ``h264`` or ``av1`` (:data:`nfmp.interop.video.CODECS`).
        episodes_per_file: episodes in one data file and one video file before the next starts.
        robot_type: LeRobot's ``robot_type`` (default: none).
        lossless: H.264 on RGB at quantiser 0 (:data:`nfmp.interop.video.LOSSLESS`): scenes come back exactly, for
            LeRobot's decoders but not a browser's.
    """

    fps: int = 10
    codec: str = "h264"
    episodes_per_file: int = 500
    robot_type: str | None = None
    lossless: bool = False

    def check(self) -> None:
        if self.fps < 1:
            raise NfmpError(f"--fps must be a positive whole number, got {self.fps}")
        if self.codec not in CODECS:
            raise NfmpError(f"--codec must be one of {', '.join(CODECS)}, got {self.codec!r}")
        if self.episodes_per_file < 1:
            raise NfmpError(f"--episodes-per-file must be at least 1, got {self.episodes_per_file}")


def export_lerobot(data_dir: str | os.PathLike, out: str | os.PathLike, config: LeRobotExportConfig = LeRobotExportConfig(), overwrite: bool = False, progress: bool = True) -> int:
    """Write the dataset ``data_dir`` as the LeRobot v3.0 dataset ``out`` (whole or not at all; an ``out`` that is
    not empty is refused unless ``overwrite``); returns the number of episodes."""
    config.check()
    require("pyarrow.parquet", "lerobot")
    require("av", "lerobot")
    dataset = load_dataset(data_dir)
    if dataset.scene_modality != "rgb":
        raise DatasetError(data_dir, f"has {dataset.scene_modality!r} scenes; a LeRobot camera is a video, so only rgb datasets export")
    root = Path(out)
    check_dataset_folder(root, overwrite)
    staging = staging_folder(root)
    shutil.rmtree(staging, ignore_errors=True)
    try:
        staging.mkdir(parents=True)
        episodes = _write(dataset, staging, config, progress)
        publish_folder(staging, root)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return episodes


class _Files:
    """The data and video file being filled, rolled over every ``episodes_per_file`` episodes."""

    def __init__(self, root: Path, config: LeRobotExportConfig, height: int, width: int) -> None:
        self.root, self.config, self.size = root, config, (width, height)
        self.number = -1
        self.video: VideoWriter | None = None
        self.rows: list[dict] = []

    @property
    def indices(self) -> dict:
        return {"chunk_index": self.number // CHUNKS_SIZE, "file_index": self.number % CHUNKS_SIZE}

    def start(self) -> None:
        self.close()
        self.number += 1
        self.video = VideoWriter(self.root / VIDEO_PATH.format(video_key=CAMERA, **self.indices), self.config.fps, *self.size, self.config.codec, self.config.lossless)

    def close(self) -> None:
        if self.video is None:
            return
        self.video.close()
        self.video = None
        pa, pq = require("pyarrow", "lerobot"), require("pyarrow.parquet", "lerobot")
        columns = {key: np.concatenate([r[key] for r in self.rows]) for key in self.rows[0]}
        arrays = {}
        for key, values in columns.items():
            if values.ndim == 2:
                arrays[key] = pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])
            else:
                arrays[key] = pa.array(values)
        path = self.root / DATA_PATH.format(**self.indices)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(arrays), path)
        self.rows = []


def _write(dataset: DemonstrationSet, root: Path, config: LeRobotExportConfig, progress: bool) -> int:
    height, width, _ = dataset.demos[0].scene.shape
    files = _Files(root, config, height, width)
    parameters = dataset.task_parameter_names
    episodes, groups = [], []
    stats = _Stats()
    index = 0
    matrix = dataset.task_parameter_matrix()
    pairs = [(k, demo, trajectory) for k, demo in enumerate(dataset.demos) for trajectory in demo.trajectories]
    for number, (scene, demo, trajectory) in enumerate(tqdm(pairs, desc="exporting episodes", unit="episode", disable=not progress)):
        if number % config.episodes_per_file == 0:
            files.start()
        if not groups or groups[-1]["name"] != demo.name:
            groups.append({"name": demo.name, "episodes": []})
        groups[-1]["episodes"].append(number)
        values = trajectory.values
        length = len(values)
        from_timestamp = files.video.frames / config.fps
        for _ in range(length):
            files.video.add(demo.scene)
        row = {
            STATE: values,
            "action": np.concatenate([values[1:], values[-1:]]),
            "timestamp": (trajectory.times * ((length - 1) / config.fps)).astype(np.float32),
            "frame_index": np.arange(length, dtype=np.int64),
            "episode_index": np.full(length, number, dtype=np.int64),
            "index": np.arange(index, index + length, dtype=np.int64),
            "task_index": np.zeros(length, dtype=np.int64),
        }
        if parameters:
            row[PARAMETERS] = np.repeat(matrix[scene][None], length, axis=0)
        files.rows.append(row)
        stats.add(row, demo.scene, length)
        episodes.append({
            "episode_index": number, "tasks": [dataset.task], "length": length,
            "data/chunk_index": files.indices["chunk_index"], "data/file_index": files.indices["file_index"],
            "dataset_from_index": index, "dataset_to_index": index + length,
            f"videos/{CAMERA}/chunk_index": files.indices["chunk_index"], f"videos/{CAMERA}/file_index": files.indices["file_index"],
            f"videos/{CAMERA}/from_timestamp": from_timestamp, f"videos/{CAMERA}/to_timestamp": from_timestamp + length / config.fps,
            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
        })
        index += length
    files.close()
    _write_meta(dataset, root, config, episodes, index, (height, width), stats)
    _write_nfmp(dataset, root, groups)
    return len(episodes)


class _Stats:
    """Running min, max, sum and sum of squares of every numeric column and of the camera's pixels (in [0, 1],
    per channel), for ``meta/stats.json``."""

    def __init__(self) -> None:
        self.columns: dict[str, list] = {}

    def add(self, row: dict, scene: np.ndarray, length: int) -> None:
        entries = {k: v.reshape(len(v), -1).astype(np.float64) for k, v in row.items()}
        entries[CAMERA] = scene.reshape(-1, 3).astype(np.float64) / 255.0
        for key, values in entries.items():
            weight = length if key == CAMERA else 1
            found = [values.min(0), values.max(0), weight * values.sum(0), weight * (values**2).sum(0), weight * len(values)]
            if key in self.columns:
                low, high, total, squares, count = self.columns[key]
                found = [np.minimum(low, found[0]), np.maximum(high, found[1]), total + found[2], squares + found[3], count + found[4]]
            self.columns[key] = found

    def as_json(self) -> dict:
        stats = {}
        for key, (low, high, total, squares, count) in self.columns.items():
            mean = total / count
            std = np.sqrt(np.maximum(squares / count - mean**2, 0.0))
            shape = (3, 1, 1) if key == CAMERA else (-1,)
            stats[key] = {name: np.reshape(v, shape).tolist() for name, v in (("min", low), ("max", high), ("mean", mean), ("std", std))}
            stats[key]["count"] = [int(count)]
        return stats


def _write_meta(dataset: DemonstrationSet, root: Path, config: LeRobotExportConfig, episodes: list[dict], frames: int, size: tuple[int, int], stats: _Stats) -> None:
    pa, pq = require("pyarrow", "lerobot"), require("pyarrow.parquet", "lerobot")
    height, width = size
    features = {
        CAMERA: {
            "dtype": "video", "shape": [height, width, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": height, "video.width": width, "video.codec": config.codec, "video.pix_fmt": "rgb24" if config.lossless else "yuv420p",
                     "video.is_depth_map": False, "video.fps": config.fps, "video.channels": 3, "has_audio": False},
        },
        STATE: _numbers("float64", dataset.num_joints, dataset.joint_names),
        "action": _numbers("float64", dataset.num_joints, dataset.joint_names),
        **({PARAMETERS: _numbers("float64", len(dataset.task_parameter_names), dataset.task_parameter_names)} if dataset.task_parameter_names else {}),
        "timestamp": _numbers("float32", 1, None),
        **{key: _numbers("int64", 1, None) for key in ("frame_index", "episode_index", "index", "task_index")},
    }
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": config.robot_type, "total_episodes": len(episodes),
        "total_frames": frames, "total_tasks": 1, "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200, "fps": config.fps, "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features,
    }
    (root / INFO_PATH).parent.mkdir(parents=True, exist_ok=True)
    (root / INFO_PATH).write_text(json.dumps(info, indent=4) + "\n")
    (root / STATS_PATH).write_text(json.dumps(stats.as_json(), indent=4) + "\n")
    tasks = pa.table({"task_index": pa.array([0], pa.int64()), "task": [dataset.task]})
    pq.write_table(tasks.replace_schema_metadata({b"pandas": json.dumps(TASKS_PANDAS).encode()}), root / TASKS_PATH)
    table = {key: [e[key] for e in episodes] for key in episodes[0]}
    path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(table), path)


def _numbers(dtype: str, size: int, names: list[str] | None) -> dict:
    """An ``info.json`` feature of ``size`` numbers per frame."""
    return {"dtype": dtype, "shape": [size], "names": names}


def _write_nfmp(dataset: DemonstrationSet, root: Path, groups: list[dict]) -> None:
    """``meta/nfmp.json``: the nfmp dataset's metadata and its scenes as groups of episodes."""
    nfmp = {
        "task": dataset.task, "units": dataset.units, "state": STATE, "camera": CAMERA,
        "task_parameters": [PARAMETERS] if dataset.task_parameter_names else [],
        "joint_names": dataset.joint_names, "metadata": dataset.metadata,
        "task_parameter_bounds": {k: list(v) for k, v in dataset.task_parameter_bounds.items()},
        "joint_limits": {k: list(v) for k, v in dataset.joint_limits.items()},
        "max_joint_step": dataset.max_joint_step,
        "robot": None if dataset.robot is None else dataset.robot.to_dict(),
        "scenes": groups,
    }
    (root / NFMP_PATH).write_text(json.dumps(nfmp, indent=2) + "\n")
