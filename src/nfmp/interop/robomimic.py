"""``nfmp import robomimic``: a robomimic HDF5 file (h5py) as an nfmp dataset.

robomimic's layout: group ``data`` (attribute ``env_args``, JSON with ``env_name``), one group ``data/demo_<k>`` per
demonstration with ``obs/<key>`` datasets of one row per step (images ``(N, H, W, 3)`` uint8, joint positions
``(N, n)``), and ``mask/<filter>`` datasets listing demo names (``train``, ``valid``, ...). One demo per
``demo_<k>``: the trajectory ``obs/<state key>`` evenly spaced in time (robomimic keeps no time stamps), the scene
``obs/<image key>`` at the scene frame. Only the scene frame of an image dataset is read, so memory holds the
trajectories and one image.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from nfmp.data import Demonstration, DemonstrationSet, Trajectory
from nfmp.errors import DatasetError
from nfmp.interop.common import joint_names, joint_values, not_found, require, rgb_image, select, stored_units, write_demos


@dataclass(frozen=True)
class RobomimicImportConfig:
    """``nfmp import robomimic``'s options.

    Attributes:
        image_key: the ``obs`` key of the scene camera (e.g. ``agentview_image``).
        state_key: the ``obs`` key of the joint values (e.g. ``robot0_joint_pos``).
        filter: a ``mask`` name: only the demos it lists (e.g. ``train``); default every demo.
        joint_names: comma-separated names of the state's columns (default ``joint_0``, ...).
        units: what the state is in: ``rad``, ``deg`` (stored as radians) or ``m``.
        scene_frame: the step of each demo that is its scene (default 0, before the robot moves).
        episodes: which demos (positions after the filter, in demo number order): ``0:20``, ``5``, ``0,3``.
        task: the dataset's task name (default: ``env_args``' ``env_name``, else the file name).
    """

    image_key: str
    state_key: str
    filter: str | None = None
    joint_names: str | None = None
    units: str = "rad"
    scene_frame: int = 0
    episodes: str | None = None
    task: str | None = None


def import_robomimic(source: str | os.PathLike, out: str | os.PathLike, config: RobomimicImportConfig, overwrite: bool = False, progress: bool = True) -> Path:
    """Import the robomimic file ``source`` as the nfmp dataset ``out``; returns its manifest path."""
    h5py = require("h5py", "robomimic")
    path = Path(source)
    if not path.is_file():
        raise DatasetError(path, "file does not exist")
    try:
        handle = h5py.File(path, "r")
    except OSError as err:
        raise DatasetError(path, f"not a readable HDF5 file ({err})") from None
    with handle:
        if "data" not in handle:
            raise not_found(path, "group", "data", handle.keys())
        names = _demo_names(handle, path, config.filter)
        names = [names[i] for i in select(config.episodes, len(names), str(path))]
        trajectories = [_trajectory(handle["data"][name], path, name, config) for name in names]
        width = trajectories[0].values.shape[1]
        for name, trajectory in zip(names, trajectories):
            if trajectory.values.shape[1] != width:
                raise DatasetError(f"{path}: data/{name}", f"obs/{config.state_key} has {trajectory.values.shape[1]} values per step, {names[0]}'s has {width}")
        header = DemonstrationSet(
            task=config.task or _env_name(handle["data"]) or path.stem,
            scene_modality="rgb",
            joint_names=joint_names(config.joint_names, None, width, f"{path}: obs/{config.state_key}"),
            units=stored_units(config.units),
            demos=[],
            metadata={"imported": {"format": "robomimic", "source": str(path), "image_key": config.image_key, "state_key": config.state_key, "filter": config.filter}},
        )
        return write_demos(header, _demos(handle["data"], path, names, trajectories, config), out, len(names), overwrite, progress)


def _demo_names(handle, path: Path, mask: str | None) -> list[str]:
    """The demos (``demo_<k>`` in number order), only those the mask ``mask`` lists if given."""
    names = sorted(handle["data"].keys(), key=lambda n: [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", n)])
    if mask is None:
        if not names:
            raise DatasetError(path, "data has no demos")
        return names
    masks = handle["mask"] if "mask" in handle else {}
    if mask not in masks:
        raise not_found(path, "filter mask", mask, masks.keys())
    listed = [n.decode() if isinstance(n, bytes) else str(n) for n in masks[mask][()]]
    unknown = [n for n in listed if n not in handle["data"]]
    if unknown:
        raise DatasetError(path, f"mask/{mask} lists demos that data lacks: {unknown[:5]}")
    if not listed:
        raise DatasetError(path, f"mask/{mask} lists no demos")
    return [n for n in names if n in set(listed)]


def _obs(group, path: Path, name: str, key: str):
    if "obs" not in group:
        raise not_found(path, f"group in data/{name}", "obs", group.keys())
    if key not in group["obs"]:
        raise not_found(f"{path}: data/{name}", "obs key", key, group["obs"].keys())
    return group["obs"][key]


def _trajectory(group, path: Path, name: str, config: RobomimicImportConfig) -> Trajectory:
    where = f"{path}: data/{name}/obs/{config.state_key}"
    data = _obs(group, path, name, config.state_key)
    if data.shape[0] == 0:
        raise DatasetError(where, "the demo has no steps")
    values = data[()]
    values = joint_values(values.reshape(len(values), -1), config.units, where)
    if len(values) < 2:
        raise DatasetError(where, f"the demo needs at least 2 steps, has {len(values)}")
    return Trajectory(values)


def _demos(data, path: Path, names: list[str], trajectories: list[Trajectory], config: RobomimicImportConfig) -> Iterator[Demonstration]:
    for name, trajectory in zip(names, trajectories):
        where = f"{path}: data/{name}"
        images = _obs(data[name], path, name, config.image_key)
        if not 0 <= config.scene_frame < images.shape[0]:
            raise DatasetError(f"{where}/obs/{config.image_key}", f"has {images.shape[0]} frames; --scene-frame {config.scene_frame} is not one of them")
        scene = rgb_image(images[config.scene_frame], f"{where}/obs/{config.image_key}")
        yield Demonstration(name, scene, [trajectory])


def _env_name(data) -> str | None:
    raw = data.attrs.get("env_args")
    if raw is None:
        return None
    try:
        name = json.loads(raw).get("env_name")
    except (json.JSONDecodeError, TypeError, AttributeError):
        return None
    return str(name) if name else None

