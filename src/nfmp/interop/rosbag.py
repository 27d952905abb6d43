"""``nfmp import rosbag``: ROS 1 bags, ROS 2 bags (folders) and MCAP files, read by the ``rosbags`` library
without ROS, as an nfmp dataset.

Each bag is one demo, or one per segment with ``split_on``: a topic (every message on it starts a segment; joint
states received before the first are left out) or a gap in the joint states longer than some seconds (``2.5s``). A demo's trajectory is its ``sensor_msgs/JointState``
messages ordered by their header stamps (messages arrive out of order; a stamp of zero means the bag's receive
time), each message's positions matched to the joint names by name (a message may order them differently; one
with another set of joints is refused), resampled onto an even grid at ``rate`` Hz if asked. The scene is the
camera image (``sensor_msgs/Image`` in rgb8, bgr8, rgba8, bgra8 or mono8, or ``sensor_msgs/CompressedImage``)
received nearest the segment's first joint state; with depth topics it is a surface fused from depth images
(:mod:`nfmp.interop.rosbag_depth`).

The bag is read in passes (joint states and split markers; then only the chosen images' messages are decoded), so
memory holds the trajectories and one image, however long the bag.
"""

from __future__ import annotations

import io
import itertools
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from nfmp.data import Demonstration, DemonstrationSet, Trajectory, normalise_times
from nfmp.errors import DatasetError, NfmpError
from nfmp.interop.common import check_stamps, joint_values, not_found, require, resample, rgb_image, select, stored_units, write_demos

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
COLOUR_ENCODINGS = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]), "bgra8": (4, [2, 1, 0]), "mono8": (1, [0, 0, 0])}
"""Image encoding -> (channels, the channels that make RGB)."""


@dataclass(frozen=True)
class RosbagImportConfig:
    """``nfmp import rosbag``'s options.

    Attributes:
        joints: the ``sensor_msgs/JointState`` topic.
        image: the camera topic of the scene (``sensor_msgs/Image`` or ``CompressedImage``); not with depth.
        joint_names: comma-separated joints to take, in this order (default: the first message's, all of them).
        units: what the positions are in: ``rad``, ``deg`` (stored as radians) or ``m``.
        split_on: a topic whose messages start segments, or a gap such as ``2.5s``; default one demo per bag.
        rate: resample each trajectory onto an even grid at this many Hz (default: the messages as they are).
        episodes: which segments (positions over every bag's, in order): ``0:20``, ``5``, ``0,3``.
        task: the dataset's task name (default: the first bag's name).
    """

    joints: str = "/joint_states"
    image: str | None = None
    joint_names: str | None = None
    units: str = "rad"
    split_on: str | None = None
    rate: float | None = None
    episodes: str | None = None
    task: str | None = None


@dataclass
class Segment:
    """One demo's part of a bag.

    Attributes:
        bag: the bag it is in.
        name: the demo's name.
        start: the receive time (ns) of its first joint state, where its scene is taken.
        times: ``(T,)`` the joint states' stamps (s, increasing).
        values: ``(T, n)`` their positions, in the joint names' order.
    """

    bag: Path
    name: str
    start: int
    times: np.ndarray
    values: np.ndarray


class BagReader:
    """A bag opened with ``rosbags``' ``AnyReader`` (a ``.bag`` file, a ROS 2 folder, an ``.mcap`` or ``.db3``
    file), as a context manager."""

    def __init__(self, path: Path) -> None:
        highlevel, typesys = require("rosbags.highlevel", "rosbag"), require("rosbags.typesys", "rosbag")
        self.path = path
        if not path.exists():
            raise DatasetError(path, "bag does not exist")
        try:
            # A ROS 2 bag may lack its message definitions; Humble's standard ones cover sensor_msgs and tf2_msgs.
            self.reader = highlevel.AnyReader([path], default_typestore=typesys.get_typestore(typesys.Stores.ROS2_HUMBLE))
        except (highlevel.AnyReaderError, FileNotFoundError) as err:
            raise DatasetError(path, f"not a readable ROS bag ({err})") from None

    def __enter__(self) -> BagReader:
        try:
            self.reader.open()
        except Exception as err:  # rosbags raises several reader errors for a broken file
            raise DatasetError(self.path, f"not a readable ROS bag ({err})") from None
        return self

    def __exit__(self, *exc_info) -> None:
        self.reader.close()

    def connections(self, topic: str, types: Sequence[str] | None = None) -> list:
        """The connections of ``topic``; :class:`DatasetError` listing the bag's topics if it has none, or naming
        the type if it is not one of ``types``."""
        found = [c for c in self.reader.connections if c.topic == topic]
        if not found:
            raise not_found(self.path, "topic", topic, (f"{c.topic} ({c.msgtype})" for c in self.reader.connections))
        if types is not None and any(c.msgtype not in types for c in found):
            raise DatasetError(self.path, f"topic {topic} carries {found[0].msgtype}, expected {' or '.join(types)}")
        return found

    def messages(self, connections: list, start: int | None = None, stop: int | None = None) -> Iterator[tuple[int, object]]:
        """``(receive time ns, message)`` of ``connections`` in receive order within ``[start, stop)``."""
        for connection, stamp, raw in self.reader.messages(connections=connections, start=start, stop=stop):
            yield stamp, self.reader.deserialize(raw, connection.msgtype)

    def stamps(self, connections: list) -> np.ndarray:
        """The receive times (ns) of every message of ``connections``, without decoding them."""
        return np.array([stamp for _, stamp, _ in self.reader.messages(connections=connections)], dtype=np.int64)


def header_seconds(message: object, received: int) -> float:
    """A message's header stamp in seconds; its receive time (ns) where the stamp is zero (not set)."""
    stamp = message.header.stamp
    seconds = stamp.sec + stamp.nanosec * 1e-9
    return seconds if seconds > 0 else received * 1e-9


def import_rosbag(bags: Sequence[str | os.PathLike], out: str | os.PathLike, config: RosbagImportConfig, overwrite: bool = False, progress: bool = True) -> Path:
    """Import the bags as the nfmp dataset ``out`` (a camera scene per segment); returns its manifest path."""
    if config.image is None:
        raise NfmpError("give the scene's camera topic (--image), or depth topics (--depth with --camera-info)")
    segments, names = read_segments(bags, config)
    header = DemonstrationSet(
        task=config.task or Path(bags[0]).stem, scene_modality="rgb", joint_names=names, units=stored_units(config.units), demos=[],
        metadata={"imported": {"format": "rosbag", "sources": [str(b) for b in bags], "joints": config.joints, "image": config.image, "split_on": config.split_on}},
    )
    return write_demos(header, _demos(segments, config), out, len(segments), overwrite, progress)


def read_segments(bags: Sequence[str | os.PathLike], config: RosbagImportConfig) -> tuple[list[Segment], list[str]]:
    """Every selected segment of the bags with its trajectory, and the joint names."""
    if config.rate is not None and not (np.isfinite(config.rate) and config.rate > 0):
        raise NfmpError(f"--rate must be a positive number of Hz, got {config.rate}")
    segments: list[Segment] = []
    names: list[str] | None = None
    for bag in bags:
        with BagReader(Path(bag)) as reader:
            found, names = _bag_segments(reader, config, names)
            segments.extend(found)
    picked = select(config.episodes, len(segments), ", ".join(str(b) for b in bags))
    return [segments[i] for i in picked], names


def _bag_segments(reader: BagReader, config: RosbagImportConfig, names: list[str] | None) -> tuple[list[Segment], list[str]]:
    where = f"{reader.path}: {config.joints}"
    received, stamps, rows = [], [], []
    order = None
    for stamp, message in reader.messages(reader.connections(config.joints, ("sensor_msgs/msg/JointState",))):
        given = list(message.name)
        if names is None:
            names = _wanted(config.joint_names, given, where)
        if order is None or given != order[0]:
            missing = [n for n in names if n not in given]
            if missing or (config.joint_names is None and sorted(given) != sorted(names)):
                raise DatasetError(where, f"the joint set changes at {stamp * 1e-9:.3f} s: {given}, but the first message has {names}")
            order = (given, [given.index(n) for n in names])
        position = np.asarray(message.position, dtype=np.float64)
        if len(position) != len(given):
            raise DatasetError(where, f"a message at {stamp * 1e-9:.3f} s has {len(given)} names but {len(position)} positions")
        received.append(stamp)
        stamps.append(header_seconds(message, stamp))
        rows.append(position[order[1]])
    if not rows:
        raise DatasetError(where, "the topic has no messages")
    received, stamps, values = np.array(received, dtype=np.int64), np.array(stamps), np.stack(rows)
    bounds = _boundaries(reader, config.split_on, received)
    segments = []
    for number, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        inside = (received >= start) & (received < stop)
        if not inside.any():
            continue
        name = reader.path.stem if len(bounds) == 2 else f"{reader.path.stem}_{number:03d}"
        at = f"{where} (segment {number})" if len(bounds) > 2 else where
        times, segment_values = stamps[inside], values[inside]
        sort = np.argsort(times, kind="stable")
        times = check_stamps(times[sort], at)
        segment_values = joint_values(segment_values[sort], config.units, at)
        if config.rate is not None:
            grid = np.arange(times[0], times[-1] + 0.5 / config.rate, 1.0 / config.rate)
            grid = grid[grid <= times[-1]]
            segment_values, times = resample(times, segment_values, grid), grid
            times = check_stamps(times, at)
        segments.append(Segment(reader.path, name, int(received[inside].min()), times, segment_values))
    if not segments:
        raise DatasetError(where, f"no segment of the bag (split on {config.split_on}) has joint states")
    return segments, names


def _wanted(given: str | None, first: list[str], where: str) -> list[str]:
    if given is None:
        return first
    wanted = [n.strip() for n in given.split(",") if n.strip()]
    missing = [n for n in wanted if n not in first]
    if missing:
        raise DatasetError(where, f"has no joint(s) {missing}; its messages name {first}")
    return wanted


def _boundaries(reader: BagReader, split_on: str | None, received: np.ndarray) -> list[int]:
    """The receive times (ns) where segments start, and the end: ``[start_0, ..., end]``."""
    end = int(received.max()) + 1
    if split_on is None:
        return [int(received.min()), end]
    if split_on.endswith("s") and not split_on.startswith("/"):
        try:
            gap = float(split_on[:-1])
        except ValueError:
            raise NfmpError(f"--split-on {split_on!r}: expected a topic (/name) or a gap in seconds such as 2.5s") from None
        ordered = np.sort(received)
        breaks = np.flatnonzero(np.diff(ordered) > gap * 1e9)
        return [int(ordered[0]), *(int(ordered[i + 1]) for i in breaks), end]
    markers = np.sort(reader.stamps(reader.connections(split_on)))
    if not markers.size:
        raise DatasetError(reader.path, f"the split topic {split_on} has no messages")
    return [*(int(m) for m in markers), max(end, int(markers[-1]) + 1)]


def _demos(segments: list[Segment], config: RosbagImportConfig) -> Iterator[Demonstration]:
    for bag, members in itertools.groupby(segments, key=lambda segment: segment.bag):
        with BagReader(bag) as reader:
            connections = reader.connections(config.image, IMAGE_TYPES)
            received = reader.stamps(connections)
            for segment in members:
                scene = rgb_image(nearest_message(reader, connections, received, segment.start, config.image, decode_image), f"{bag}: {config.image}")
                yield Demonstration(segment.name, scene, [Trajectory(segment.values, normalise_times(segment.times))])


def nearest_message(reader: BagReader, connections: list, received: np.ndarray, at: int, topic: str, decode):
    """``decode(message, where)`` of the message of ``connections`` (whose receive times are ``received``, ns)
    received nearest ``at`` (ns)."""
    where = f"{reader.path}: {topic}"
    if not received.size:
        raise DatasetError(where, "the topic has no messages")
    wanted = int(received[int(np.argmin(np.abs(received - at)))])
    for _, message in reader.messages(connections, wanted, wanted + 1):
        return decode(message, where)
    raise DatasetError(where, f"no message at {wanted * 1e-9:.3f} s")


def decode_image(message: object, where: str) -> np.ndarray:
    """A ``sensor_msgs/Image`` (8-bit colour or mono encodings) or ``CompressedImage`` (JPEG, PNG) as
    ``(H, W, 3)`` uint8; another encoding is refused naming it."""
    if hasattr(message, "format"):
        try:
            with Image.open(io.BytesIO(bytes(message.data))) as image:
                return np.asarray(image.convert("RGB"))
        except (UnidentifiedImageError, OSError) as err:
            raise DatasetError(where, f"a compressed image ({message.format}) is unreadable ({err})") from None
    encoding = message.encoding.lower()
    if encoding not in COLOUR_ENCODINGS:
        raise DatasetError(where, f"image encoding {message.encoding!r} is not supported for a scene; use one of {', '.join(COLOUR_ENCODINGS)}")
    channels, rgb = COLOUR_ENCODINGS[encoding]
    data = np.frombuffer(bytes(message.data), dtype=np.uint8)
    if message.step < message.width * channels or data.size < message.step * message.height:
        raise DatasetError(where, f"a {message.width}x{message.height} {encoding} image has {data.size} bytes, step {message.step}")
    rows = data[: message.step * message.height].reshape(message.height, message.step)[:, : message.width * channels]
    return rows.reshape(message.height, message.width, channels)[:, :, rgb]
