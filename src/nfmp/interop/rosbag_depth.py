"""``nfmp import rosbag --depth TOPIC --camera-info TOPIC``: surface scenes fused from a bag's depth images.

For each segment (:mod:`nfmp.interop.rosbag`) and each depth camera: the depth image received nearest the
segment's first joint state (``16UC1`` in millimetres or ``32FC1`` in metres; 0 or NaN: no measurement), the
camera info received nearest it (the pinhole ``K``; images are taken as rectified), and the camera's pose: from a
``--camera-pose`` file (a 4 x 4 ``camera_to_world`` of the optical frame, JSON) or from ``/tf`` and
``/tf_static``: the chain of transforms from the world frame (``--world-frame``, default the root of the tf tree)
to the depth image's ``frame_id`` (ROS names optical frames so: z forward, x right, y down), each dynamic one the
latest at or before the image's stamp. The views are fused by :func:`nfmp.codecs.fusion.fuse_scene`, the code of
``nfmp fuse``, in one box for every demo, and written beside the scene as ``<demo>/views/cameras.json`` with the
depth images, so that ``nfmp fuse <demo>/views`` gives the same scene again.
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nfmp.codecs.depth import DepthView, PinholeCamera, write_cameras
from nfmp.codecs.fusion import FusionConfig, fuse_scene
from nfmp.data import Demonstration, DemonstrationSet, Trajectory, normalise_times
from nfmp.errors import ConfigError, DatasetError, NfmpError
from nfmp.interop.common import stored_units, write_demos
from nfmp.interop.rosbag import BagReader, RosbagImportConfig, header_seconds, nearest_message, read_segments

DEPTH_ENCODINGS = {"16uc1": (np.uint16, 0.001), "mono16": (np.uint16, 0.001), "32fc1": (np.float32, 1.0)}
"""Depth image encoding -> (pixel type, metres per unit)."""
TF_TOPICS = ("/tf", "/tf_static")
VIEWS_FOLDER = "views"


@dataclass(frozen=True)
class DepthTopics:
    """The depth cameras of ``nfmp import rosbag``.

    Attributes:
        depth: the depth image topics, one per camera.
        camera_info: their ``sensor_msgs/CameraInfo`` topics, in the same order.
        camera_pose: files of their ``camera_to_world`` poses (JSON 4 x 4), in the same order; empty: from /tf.
        world_frame: the /tf frame the poses are in (default: the root of the tf tree).
        bounds: ``(x0, y0, z0, x1, y1, z1)`` the box the views are fused in (m).
    """

    depth: tuple[str, ...]
    camera_info: tuple[str, ...]
    camera_pose: tuple[Path, ...] = ()
    world_frame: str | None = None
    bounds: tuple[float, ...] | None = None

    def check(self) -> np.ndarray:
        """The fusion box ``(2, 3)``; :class:`NfmpError` for topics without camera info or poses, or no box."""
        if not self.depth:
            raise NfmpError("--camera-info and --camera-pose go with a --depth topic")
        if len(self.camera_info) != len(self.depth):
            lacking = ", ".join(self.depth[len(self.camera_info):]) or "(none)"
            raise NfmpError(f"depth without camera info: every --depth needs a --camera-info topic, in the same order; got {len(self.depth)} depth and {len(self.camera_info)} camera info topics (without one: {lacking})")
        if self.camera_pose and len(self.camera_pose) != len(self.depth):
            raise NfmpError(f"give one --camera-pose per --depth topic, or none (poses from /tf); got {len(self.camera_pose)} for {len(self.depth)}")
        if self.bounds is None:
            raise NfmpError("--depth needs --bounds X0 Y0 Z0 X1 Y1 Z1: the box (m) every demo's surface is fused in")
        bounds = np.asarray(self.bounds, dtype=np.float64).reshape(2, 3)
        if not (bounds[1] > bounds[0]).all():
            raise ConfigError(f"--bounds: every low must be below its high, got {bounds.tolist()}")
        return bounds


def import_rosbag_depth(bags: Sequence[str | os.PathLike], out: str | os.PathLike, config: RosbagImportConfig, topics: DepthTopics, overwrite: bool = False, progress: bool = True) -> Path:
    """Import the bags as the nfmp dataset ``out`` with ``sdf`` scenes fused from their depth images."""
    bounds = topics.check()
    poses = [_pose_file(path) for path in topics.camera_pose]
    segments, names = read_segments(bags, config)
    header = DemonstrationSet(
        task=config.task or Path(bags[0]).stem, scene_modality="sdf", joint_names=names, units=stored_units(config.units), demos=[],
        metadata={"imported": {"format": "rosbag", "sources": [str(b) for b in bags], "joints": config.joints, "depth": list(topics.depth), "split_on": config.split_on}},
    )
    views: dict[str, list[DepthView]] = {}

    def demos() -> Iterator[Demonstration]:
        for bag, members in itertools.groupby(segments, key=lambda segment: segment.bag):
            with BagReader(bag) as reader:
                cameras = [_Camera(reader, depth, info) for depth, info in zip(topics.depth, topics.camera_info)]
                tree = None if poses else TransformTree.read(reader)
                for segment in members:
                    found = []
                    for k, camera in enumerate(cameras):
                        depth, frame, stamp = camera.depth_at(segment.start)
                        pose = poses[k] if poses else tree.camera_to_world(frame, stamp, topics.world_frame, f"{bag}: {camera.depth_topic}")
                        found.append(DepthView(depth, camera.intrinsics_at(segment.start, pose, depth.shape)))
                    views[segment.name] = found
                    yield Demonstration(segment.name, fuse_scene(found, bounds, FusionConfig()), [Trajectory(segment.values, normalise_times(segment.times))])

    def attach(demo: Demonstration, folder: Path) -> None:
        write_cameras(views.pop(demo.name), bounds, folder / VIEWS_FOLDER, suffix=".npy")

    return write_demos(header, demos(), out, len(segments), overwrite, progress, attach)


def _pose_file(path: Path) -> np.ndarray:
    """A ``--camera-pose`` file: a JSON 4 x 4 rigid transform (or ``{"camera_to_world": ...}``)."""
    try:
        raw = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DatasetError(path, "camera pose file does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(path, f"not valid JSON ({err})") from None
    pose = np.asarray(raw["camera_to_world"] if isinstance(raw, dict) and "camera_to_world" in raw else raw, dtype=np.float64)
    if pose.shape != (4, 4) or not np.isfinite(pose).all() or not np.allclose(pose[3], [0, 0, 0, 1]):
        raise DatasetError(path, "a camera pose must be a 4 x 4 rigid transform [[r, r, r, x], [r, r, r, y], [r, r, r, z], [0, 0, 0, 1]]")
    return pose


class _Camera:
    """One depth camera's topics in an open bag."""

    def __init__(self, reader: BagReader, depth_topic: str, info_topic: str) -> None:
        self.reader, self.depth_topic, self.info_topic = reader, depth_topic, info_topic
        self.depth = reader.connections(depth_topic, ("sensor_msgs/msg/Image",))
        self.info = reader.connections(info_topic, ("sensor_msgs/msg/CameraInfo",))
        self.depth_received, self.info_received = reader.stamps(self.depth), reader.stamps(self.info)
        if not self.info_received.size:
            raise DatasetError(reader.path, f"depth without camera info: {info_topic} has no messages for {depth_topic}")

    def depth_at(self, at: int) -> tuple[np.ndarray, str, float]:
        """The depth image received nearest ``at`` (ns): ``(H, W)`` float32 m, its frame and stamp (s)."""
        return nearest_message(self.reader, self.depth, self.depth_received, at, self.depth_topic, _depth)

    def intrinsics_at(self, at: int, pose: np.ndarray, shape: tuple[int, int]) -> PinholeCamera:
        def read(message, where):
            k = np.asarray(message.k if hasattr(message, "k") else message.K, dtype=np.float64).reshape(-1)  # ROS 1 spells it K
            if k.size != 9 or k[0] <= 0 or k[4] <= 0:
                raise DatasetError(where, f"the camera info has no pinhole K (got {k.tolist()})")
            if (message.height, message.width) != shape:
                raise DatasetError(where, f"the camera info is {message.width}x{message.height}, the depth image of {self.depth_topic} {shape[1]}x{shape[0]}")
            return PinholeCamera(int(message.width), int(message.height), float(k[0]), float(k[4]), float(k[2]), float(k[5]), pose)

        return nearest_message(self.reader, self.info, self.info_received, at, self.info_topic, read)


def _depth(message, where: str) -> tuple[np.ndarray, str, float]:
    encoding = message.encoding.lower()
    if encoding not in DEPTH_ENCODINGS:
        raise DatasetError(where, f"depth encoding {message.encoding!r} is not supported; use one of 16UC1 (mm), 32FC1 (m)")
    dtype, scale = DEPTH_ENCODINGS[encoding]
    dtype = np.dtype(dtype).newbyteorder(">" if message.is_bigendian else "<")
    data = np.frombuffer(bytes(message.data), dtype=np.uint8)
    if data.size < message.step * message.height or message.step < message.width * dtype.itemsize:
        raise DatasetError(where, f"a {message.width}x{message.height} {encoding} image has {data.size} bytes, step {message.step}")
    rows = data[: message.step * message.height].reshape(message.height, message.step)[:, : message.width * dtype.itemsize]
    depth = np.ascontiguousarray(rows).view(dtype).reshape(message.height, message.width).astype(np.float32) * scale
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth, str(message.header.frame_id), header_seconds(message, 0)


class TransformTree:
    """A bag's /tf and /tf_static: ``{child: (parent, stamps (K,), transforms (K, 4, 4))}`` (a static one has one
    entry, stamp -inf)."""

    def __init__(self, edges: dict[str, tuple[str, np.ndarray, np.ndarray]], where: str) -> None:
        self.edges, self.where = edges, where

    @classmethod
    def read(cls, reader: BagReader) -> TransformTree:
        found: dict[str, list] = {}
        topics = [t for t in TF_TOPICS if any(c.topic == t for c in reader.reader.connections)]
        if not topics:
            raise DatasetError(reader.path, "has no /tf or /tf_static to pose the depth cameras by; give --camera-pose files")
        for topic in topics:
            for received, message in reader.messages(reader.connections(topic, ("tf2_msgs/msg/TFMessage",))):
                for transform in message.transforms:
                    stamp = -np.inf if topic == "/tf_static" else header_seconds(transform, received)
                    found.setdefault(transform.child_frame_id.lstrip("/"), []).append((stamp, transform.header.frame_id.lstrip("/"), _matrix(transform.transform)))
        edges = {}
        for child, entries in found.items():
            entries.sort(key=lambda e: e[0])
            edges[child] = (entries[0][1], np.array([e[0] for e in entries]), np.stack([e[2] for e in entries]))
        return cls(edges, f"{reader.path}: /tf")

    def camera_to_world(self, frame: str, stamp: float, world: str | None, where: str) -> np.ndarray:
        """``(4, 4)``: the pose of ``frame`` in ``world`` (default the tree's root) at ``stamp`` (s)."""
        frame = frame.lstrip("/")
        pose, at, chain = np.eye(4), frame, [frame]
        while at != world and at in self.edges:
            parent, stamps, transforms = self.edges[at]
            index = max(int(np.searchsorted(stamps, stamp, side="right")) - 1, 0)
            pose = transforms[index] @ pose
            at = parent
            chain.append(at)
            if len(chain) > len(self.edges) + 1:
                raise DatasetError(self.where, f"the transforms from {frame} loop: {' -> '.join(chain)}")
        if world is not None and at != world:
            frames = sorted(set(self.edges) | {p for p, _, _ in self.edges.values()})
            raise DatasetError(self.where, f"no chain of transforms from {frame} (the frame of {where}) to {world}: it ends at {at}; frames: {', '.join(frames)}")
        if len(chain) == 1 and world is None:
            raise DatasetError(self.where, f"has no transform of {frame!r}, the frame of {where}")
        return pose


def _matrix(transform) -> np.ndarray:
    """A ``geometry_msgs/Transform`` as ``(4, 4)``."""
    q = transform.rotation
    x, y, z, w = q.x, q.y, q.z, q.w
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    matrix = np.eye(4)
    matrix[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    t = transform.translation
    matrix[:3, 3] = [t.x, t.y, t.z]
    return matrix
