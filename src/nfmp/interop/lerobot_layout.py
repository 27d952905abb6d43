"""The LeRobot dataset layout that import and export share: ``meta/info.json``, the episode table and the path
templates, for format v3.0 and v2.1 (pyarrow reads the parquet files).

v3.0 (LeRobot >= 0.4)::

    meta/info.json                                  codebase_version "v3.0", fps, features, data_path, video_path
    meta/tasks.parquet                              task_index, task
    meta/stats.json                                 per feature min, max, mean, std, count
    meta/episodes/chunk-000/file-000.parquet        one row per episode: episode_index, tasks, length,
                                                    data/chunk_index, data/file_index, dataset_from_index,
                                                    dataset_to_index, videos/<camera>/{chunk_index, file_index,
                                                    from_timestamp, to_timestamp}
    data/chunk-000/file-000.parquet                 one row per frame, many episodes per file: the features
                                                    (observation.state, action, ...), timestamp, frame_index,
                                                    episode_index, index, task_index
    videos/<camera>/chunk-000/file-000.mp4          the camera's frames, many episodes one after another

v2.1 has one parquet file and one video per episode (``data/chunk-000/episode_000000.parquet``,
``videos/chunk-000/<camera>/episode_000000.mp4``) and ``meta/episodes.jsonl``. ``meta/nfmp.json`` is nfmp's own
(what an nfmp dataset has that LeRobot's layout does not: joint limits, robot, scenes with several trajectories);
LeRobot ignores it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nfmp.errors import DatasetError
from nfmp.interop.common import not_found, require

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
TASKS_PATH = "meta/tasks.parquet"
STATS_PATH = "meta/stats.json"
NFMP_PATH = "meta/nfmp.json"
IMAGE_DTYPES = ("video", "image")
FRAME_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
"""The columns LeRobot adds to every frame, beside the features."""


@dataclass
class Episode:
    """Where one episode's frames are.

    Attributes:
        index: its ``episode_index``.
        length: its number of frames (as the episode table says).
        data_file: the parquet file holding its rows (with other episodes' in v3).
        videos: ``{camera: (file, from_timestamp)}``: each camera's video file and the time (s) the episode starts
            at in it.
    """

    index: int
    length: int
    data_file: Path
    videos: dict[str, tuple[Path, float]] = field(default_factory=dict)


@dataclass
class LeRobotLayout:
    """A LeRobot dataset folder as read from its metadata.

    Attributes:
        root: the folder.
        version: ``codebase_version`` (``v3.0``, ``v2.1``, ...).
        fps: frames per second.
        features: ``info.json``'s features (``{key: {dtype, shape, names, ...}}``).
        episodes: every episode, by ``episode_index``.
        tasks: the task descriptions by ``task_index`` (empty if the dataset lists none).
    """

    root: Path
    version: str
    fps: float
    features: dict
    episodes: list[Episode]
    tasks: list[str]

    def feature(self, key: str, image: bool) -> dict:
        """The feature ``key``, an image/video one if ``image`` else a numeric one; :class:`DatasetError` listing
        the features of that kind there are."""
        kinds = {k: v for k, v in self.features.items() if (v.get("dtype") in IMAGE_DTYPES) == image and k not in FRAME_COLUMNS}
        if key not in kinds:
            raise not_found(self.root / INFO_PATH, "camera (image or video feature)" if image else "numeric feature", key, kinds)
        return kinds[key]

    def cameras(self) -> list[str]:
        """The image and video features."""
        return [k for k, v in self.features.items() if v.get("dtype") in IMAGE_DTYPES]


def read_layout(root: str | Path) -> LeRobotLayout:
    """Read ``root``'s ``meta/info.json`` and episode table (v3.0 or v2.x)."""
    root = Path(root)
    info_path = root / INFO_PATH
    if not info_path.is_file():
        raise DatasetError(root, f"not a LeRobot dataset folder: {INFO_PATH} is missing")
    try:
        info = json.loads(info_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(info_path, f"not valid JSON ({err})") from None
    missing = [k for k in ("codebase_version", "fps", "features", "data_path") if k not in info]
    if missing:
        raise DatasetError(info_path, f"missing key(s): {', '.join(missing)}")
    version = str(info["codebase_version"])
    if version.startswith("v3"):
        episodes, tasks = _v3_episodes(root, info), _v3_tasks(root)
    elif version.startswith("v2"):
        episodes, tasks = _v2_episodes(root, info), _v2_tasks(root)
    else:
        raise DatasetError(info_path, f"codebase_version {version!r} is not one this nfmp reads (v3.0, v2.1)")
    return LeRobotLayout(root, version, float(info["fps"]), dict(info["features"]), episodes, tasks)


def _video_keys(info: dict) -> list[str]:
    return [k for k, v in info["features"].items() if v.get("dtype") == "video"]


def _v3_episodes(root: Path, info: dict) -> list[Episode]:
    pq = require("pyarrow.parquet", "lerobot")
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise DatasetError(root, "a v3 LeRobot dataset needs meta/episodes/chunk-*/file-*.parquet; there is none")
    episodes = []
    cameras = _video_keys(info)
    for path in files:
        names = pq.read_schema(path).names
        wanted = ["episode_index", "length", "data/chunk_index", "data/file_index"]
        lacking = [c for c in wanted if c not in names]
        if lacking:
            raise DatasetError(path, f"the episode table lacks column(s) {', '.join(lacking)}")
        video_columns = [f"videos/{key}/{part}" for key in cameras for part in ("chunk_index", "file_index", "from_timestamp")]
        table = pq.read_table(path, columns=wanted + [c for c in video_columns if c in names]).to_pydict()
        for row in range(len(table["episode_index"])):
            data_file = root / info["data_path"].format(chunk_index=table["data/chunk_index"][row], file_index=table["data/file_index"][row])
            videos = {}
            for key in cameras:
                if f"videos/{key}/file_index" in table:
                    chunk, file = table[f"videos/{key}/chunk_index"][row], table[f"videos/{key}/file_index"][row]
                    video = root / info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)
                    videos[key] = (video, float(table[f"videos/{key}/from_timestamp"][row]))
            episodes.append(Episode(int(table["episode_index"][row]), int(table["length"][row]), data_file, videos))
    return sorted(episodes, key=lambda e: e.index)


def _v3_tasks(root: Path) -> list[str]:
    path = root / TASKS_PATH
    if not path.is_file():
        return []
    table = require("pyarrow.parquet", "lerobot").read_table(path).to_pydict()
    if "task" not in table or "task_index" not in table:
        return []
    by_index = dict(zip(table["task_index"], table["task"]))
    return [str(by_index[i]) for i in sorted(by_index)]


def _v2_episodes(root: Path, info: dict) -> list[Episode]:
    path = root / "meta" / "episodes.jsonl"
    if not path.is_file():
        raise DatasetError(root, "a v2 LeRobot dataset needs meta/episodes.jsonl; it is missing")
    chunk_size = int(info.get("chunks_size", CHUNKS_SIZE))
    episodes = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
            index, length = int(entry["episode_index"]), int(entry["length"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise DatasetError(path, f"line {number} is not an episode entry ({err})") from None
        chunk = index // chunk_size
        data_file = root / info["data_path"].format(episode_chunk=chunk, episode_index=index)
        videos = {
            key: (root / info["video_path"].format(episode_chunk=chunk, video_key=key, episode_index=index), 0.0)
            for key in _video_keys(info)
        }
        episodes.append(Episode(index, length, data_file, videos))
    return sorted(episodes, key=lambda e: e.index)


def _v2_tasks(root: Path) -> list[str]:
    path = root / "meta" / "tasks.jsonl"
    if not path.is_file():
        return []
    entries = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    by_index = {int(e["task_index"]): str(e["task"]) for e in entries if "task_index" in e and "task" in e}
    return [by_index[i] for i in sorted(by_index)]


class FrameTable:
    """The rows of one episode from the data files, keeping the last file's columns (v3 files hold many episodes,
    read once for all of them; memory is one file's columns, never the whole dataset).

    Args:
        columns: the columns to read (features, ``timestamp``, ``episode_index``).
    """

    def __init__(self, columns: list[str]) -> None:
        self._pq = require("pyarrow.parquet", "lerobot")
        self.columns = columns
        self._path: Path | None = None
        self._table = None
        self._episode_of_row: np.ndarray | None = None

    def rows(self, episode: Episode) -> dict:
        """``{column: pyarrow array}`` of ``episode``'s rows, in file order."""
        if episode.data_file != self._path:
            if not episode.data_file.is_file():
                raise DatasetError(episode.data_file, f"episode {episode.index}: data file does not exist")
            names = self._pq.read_schema(episode.data_file).names
            lacking = [c for c in self.columns if c not in names]
            if lacking:
                raise not_found(episode.data_file, "column", lacking[0], names)
            self._table = self._pq.read_table(episode.data_file, columns=self.columns)
            self._episode_of_row = self._table["episode_index"].to_numpy()
            self._path = episode.data_file
        picked = np.flatnonzero(self._episode_of_row == episode.index)
        return {c: self._table[c].take(picked) for c in self.columns}


def numeric(column, where: str) -> np.ndarray:
    """A parquet column of numbers or of equal-length lists of numbers as ``(T, n)`` float64 (``(T, 1)`` for
    scalars)."""
    pa = require("pyarrow", "lerobot")
    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    rows, kind = len(column), column.type
    if pa.types.is_list(kind) or pa.types.is_large_list(kind) or pa.types.is_fixed_size_list(kind):
        flat = column.flatten().to_numpy(zero_copy_only=False)
        if rows == 0 or flat.size % rows:
            raise DatasetError(where, f"its rows have lists of different lengths ({flat.size} values in {rows} rows)")
        values = flat.reshape(rows, flat.size // rows)
    else:
        values = column.to_numpy(zero_copy_only=False).reshape(rows, 1)
    if values.dtype.kind not in "fiub":
        raise DatasetError(where, f"is not numeric (type {column.type})")
    return values.astype(np.float64)


def feature_names(feature: dict) -> list[str] | None:
    """A numeric feature's per-column names (``names`` a list, or v2's ``{"motors": [...]}``), or ``None``."""
    names = feature.get("names")
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    return [str(n) for n in names] if isinstance(names, list) else None
