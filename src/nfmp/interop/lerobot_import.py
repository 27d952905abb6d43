"""``nfmp import lerobot``: a local LeRobot dataset folder (v3.0 or v2.1, :mod:`nfmp.interop.lerobot_layout`) as an
nfmp dataset: one demo per episode, its trajectory the ``--state`` feature over the episode's ``timestamp`` column,
its scene one frame of the ``--camera`` (the first by default: the scene before the robot moves).

Two passes: the first reads every selected episode's rows (the numeric columns only, one data file at a time) and
checks them, so a bad episode is refused before any video is decoded; the second decodes one frame per episode
and writes the demo, so memory holds the trajectories and one image. A folder written by
:func:`nfmp.interop.lerobot_export.export_lerobot` carries ``meta/nfmp.json``, which gives back what LeRobot has no
place for (units, limits, robot, scene names and scenes with several trajectories).
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from nfmp.data import Demonstration, DemonstrationSet, Trajectory, normalise_times
from nfmp.errors import DatasetError, NfmpError
from nfmp.interop.common import check_stamps, joint_names, joint_values, rgb_image, select, stored_units, write_demos
from nfmp.interop.lerobot_layout import NFMP_PATH, Episode, FrameTable, LeRobotLayout, feature_names, numeric, read_layout
from nfmp.interop.video import FrameReader
from nfmp.kinematics import RobotDescription

SYNC_TOLERANCE_S = 1e-4
"""LeRobot's own tolerance between a frame's ``timestamp`` and ``frame_index / fps``."""


@dataclass(frozen=True)
class LeRobotImportConfig:
    """``nfmp import lerobot``'s options.

    Attributes:
        camera: the image or video feature the scene is taken from (default: the dataset's only one).
        state: the numeric feature whose rows are the trajectory.
        joint_names: comma-separated names for the state's columns, over the feature's (LeRobot's are often generic).
        units: what the state is in: ``rad``, ``deg`` (stored as radians) or ``m``.
        scene_frame: which frame of the episode is the scene: a frame number ``N`` or a time ``1.5s`` from the
            episode's start.
        episodes: which episodes (positions in episode order): ``0:20``, ``5``, ``0,3,7``; default all.
        task_parameters: numeric features whose first frame gives each demo's task parameters (named by the
            feature's names).
        task: the dataset's task name (default: the dataset's first task description, else the folder name).
    """

    camera: str | None = None
    state: str = "observation.state"
    joint_names: str | None = None
    units: str = "rad"
    scene_frame: str = "0"
    episodes: str | None = None
    task_parameters: tuple[str, ...] = ()
    task: str | None = None


@dataclass
class _Episode:
    episode: Episode
    trajectory: Trajectory
    parameters: dict[str, float]
    scene_row: int
    scene_seconds: float


def import_lerobot(source: str | os.PathLike, out: str | os.PathLike, config: LeRobotImportConfig = LeRobotImportConfig(), overwrite: bool = False, progress: bool = True) -> Path:
    """Import the LeRobot dataset folder ``source`` as the nfmp dataset ``out``; returns its manifest path."""
    layout = read_layout(source)
    camera = _camera(layout, config.camera)
    state = layout.feature(config.state, image=False)
    saved = _saved(layout, config.state, camera)
    if saved and not config.task_parameters:
        config = dataclasses.replace(config, task_parameters=tuple(saved.get("task_parameters", ())))
    for key in config.task_parameters:
        layout.feature(key, image=False)
    if not layout.episodes:
        raise DatasetError(layout.root, "has no episodes")
    chosen = [layout.episodes[i] for i in select(config.episodes, len(layout.episodes), str(layout.root))]
    read = _read_episodes(layout, chosen, config)
    names = saved["joint_names"] if saved and config.joint_names is None else joint_names(config.joint_names, feature_names(state), read[0].trajectory.values.shape[1], f"{layout.root}: {config.state}")
    header = DemonstrationSet(
        task=config.task or (saved or {}).get("task") or (layout.tasks[0] if layout.tasks else layout.root.name),
        scene_modality="rgb",
        joint_names=names,
        units=saved["units"] if saved else stored_units(config.units),
        demos=[],
        task_parameter_bounds=_bounds(read, saved),
        metadata={**(saved or {}).get("metadata", {}), "imported": {"format": f"lerobot {layout.version}", "source": str(layout.root), "camera": camera, "state": config.state, "scene_frame": config.scene_frame}},
        joint_limits={k: tuple(v) for k, v in (saved or {}).get("joint_limits", {}).items()},
        max_joint_step=(saved or {}).get("max_joint_step"),
        robot=None if not saved or saved.get("robot") is None else RobotDescription.from_dict(saved["robot"], str(layout.root / NFMP_PATH)),
    )
    groups = _groups(read, saved)
    return write_demos(header, _demos(layout, camera, groups), out, len(groups), overwrite, progress)


def _camera(layout: LeRobotLayout, given: str | None) -> str:
    if given is not None:
        layout.feature(given, image=True)
        return given
    cameras = layout.cameras()
    if len(cameras) != 1:
        listed = ", ".join(cameras) if cameras else "none"
        raise DatasetError(layout.root, f"has {len(cameras)} cameras ({listed}); choose the scene's with --camera")
    return cameras[0]


def _saved(layout: LeRobotLayout, state: str, camera: str) -> dict | None:
    """``meta/nfmp.json`` where the dataset came from nfmp and the same state and camera are imported."""
    path = layout.root / NFMP_PATH
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(path, f"not valid JSON ({err})") from None
    return saved if isinstance(saved, dict) and saved.get("state") == state and saved.get("camera") == camera else None


def _scene_row(text: str, stamps: np.ndarray, where: str) -> int:
    """The row of the scene frame: ``N`` or ``1.5s`` (the first row at or after that time from the start)."""
    try:
        seconds, row = (float(text[:-1]), None) if text.endswith("s") else (None, int(text))
    except ValueError:
        raise NfmpError(f"--scene-frame {text!r}: expected a frame number N or a time like 1.5s") from None
    if seconds is not None:
        later = np.flatnonzero(stamps - stamps[0] >= seconds - 1e-9)
        if not later.size:
            raise DatasetError(where, f"lasts {stamps[-1] - stamps[0]:.3f} s; --scene-frame {text} is after its end")
        return int(later[0])
    if not 0 <= row < len(stamps):
        raise DatasetError(where, f"has {len(stamps)} frames; --scene-frame {row} is not one of them")
    return row


def _read_episodes(layout: LeRobotLayout, chosen: list[Episode], config: LeRobotImportConfig) -> list[_Episode]:
    table = FrameTable(["episode_index", "timestamp", config.state, *config.task_parameters])
    read = []
    width = None
    for episode in chosen:
        where = f"{episode.data_file}: episode {episode.index}"
        rows = table.rows(episode)
        if len(rows["timestamp"]) == 0:
            raise DatasetError(where, "has no frames")
        stamps = check_stamps(numeric(rows["timestamp"], where)[:, 0], where)
        values = joint_values(numeric(rows[config.state], f"{where}: {config.state}"), config.units, f"{where}: {config.state}")
        if width is not None and values.shape[1] != width:
            raise DatasetError(where, f"{config.state} has {values.shape[1]} values per frame, the first episode's has {width}")
        width = values.shape[1]
        parameters = {}
        for key in config.task_parameters:
            first = numeric(rows[key], f"{where}: {key}")[0]
            parameters.update(zip(joint_names(None, feature_names(layout.features[key]), len(first), key), (float(v) for v in first)))
        row = _scene_row(config.scene_frame, stamps, where)
        read.append(_Episode(episode, Trajectory(values, even_times(stamps)), parameters, row, float(stamps[row])))
    return read


def even_times(stamps: np.ndarray) -> np.ndarray:
    """An episode's ``timestamp`` column ``(T,)`` (s) as normalised times ``(T,)``: exactly ``linspace(0, 1, T)``
    where every stamp is within :data:`SYNC_TOLERANCE_S` of an even grid (LeRobot writes ``frame_index / fps`` as
    float32, whose rounding would otherwise move every resampled row a little), else the stamps normalised."""
    grid = stamps[0] + (stamps[-1] - stamps[0]) * np.linspace(0.0, 1.0, len(stamps))
    return np.linspace(0.0, 1.0, len(stamps)) if np.abs(stamps - grid).max() < SYNC_TOLERANCE_S else normalise_times(stamps)


def _bounds(read: list[_Episode], saved: dict | None) -> dict[str, tuple[float, float]]:
    if saved and saved.get("task_parameter_bounds") and all(set(e.parameters) == set(saved["task_parameter_bounds"]) for e in read):
        return {k: (float(lo), float(hi)) for k, (lo, hi) in saved["task_parameter_bounds"].items()}
    names = list(read[0].parameters)
    return {n: (min(e.parameters[n] for e in read), max(e.parameters[n] for e in read)) for n in names}


def _groups(read: list[_Episode], saved: dict | None) -> list[tuple[str, list[_Episode]]]:
    """``(demo name, its episodes)``: nfmp's scenes where ``meta/nfmp.json`` lists them and every episode of a
    scene was imported, else one demo per episode."""
    by_index = {e.episode.index: e for e in read}
    if saved and isinstance(saved.get("scenes"), list):
        groups = [(str(s["name"]), [by_index[i] for i in s["episodes"] if i in by_index]) for s in saved["scenes"]]
        if sum(len(members) for _, members in groups) == len(read):
            return [(name, members) for name, members in groups if members]
    return [(f"episode_{e.episode.index:06d}", [e]) for e in read]


def _demos(layout: LeRobotLayout, camera: str, groups: list[tuple[str, list[_Episode]]]) -> Iterator[Demonstration]:
    kind = layout.features[camera]["dtype"]
    frames = FrameTable(["episode_index", camera]) if kind == "image" else None
    with FrameReader() as reader:
        for name, members in groups:
            first = members[0]
            where = f"episode {first.episode.index}"
            if kind == "video":
                if camera not in first.episode.videos:
                    raise DatasetError(layout.root, f"{where}: the episode table gives no video file for {camera}")
                path, start = first.episode.videos[camera]
                image = reader.frame(path, start + first.scene_seconds, layout.fps, where)
            else:
                image = _stored_image(frames.rows(first.episode)[camera], first, where)
            scene = rgb_image(image, f"{layout.root}: {where}: {camera}")
            yield Demonstration(name, scene, [m.trajectory for m in members], first.parameters)


def _stored_image(column, episode: _Episode, where: str) -> np.ndarray:
    """The scene frame of an ``image`` feature (a struct of encoded ``bytes`` per row)."""
    value = column[episode.scene_row].as_py()
    data = value.get("bytes") if isinstance(value, dict) else None
    if not data:
        raise DatasetError(where, "its image has no encoded bytes")
    try:
        with Image.open(io.BytesIO(data)) as image:
            return np.asarray(image.convert("RGB"))
    except (UnidentifiedImageError, OSError) as err:
        raise DatasetError(where, f"unreadable image ({err})") from None
