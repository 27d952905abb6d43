"""Depth images with their pinhole cameras, as a depth camera gives them, and the ``cameras.json`` that describes a
folder of them.

Conventions (those of OpenCV and ROS optical frames): the camera looks along its +z axis, +x is right in the image
and +y down; ``camera_to_world`` ``(4, 4)`` maps camera coordinates to world coordinates (m). A depth value is the
z coordinate of the surface point in the camera frame (not the length of the ray), in metres; 0, negative or
non-finite means "no measurement". On disk a depth image is a 16-bit PNG in millimetres or a float ``.npy`` in
metres.

``cameras.json``::

    {"format": "nfmp-cameras", "version": 1,
     "bounds": [[x0, y0, z0], [x1, y1, z1]],       # the box (m, world frame) the scene is fused in
     "cameras": [{"depth": "view_0.png", "width": 320, "height": 240,
                  "fx": 216.6, "fy": 216.6, "cx": 160.0, "cy": 120.0,
                  "camera_to_world": [[...], [...], [...], [0, 0, 0, 1]]}, ...]}
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from nfmp.errors import DatasetError

CAMERAS_FORMAT = "nfmp-cameras"
CAMERAS_VERSION = 1


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole depth camera: image size, focal lengths and principal point in pixels, and its pose.

    Attributes:
        width, height: image size in pixels.
        fx, fy: focal lengths (pixels).
        cx, cy: principal point (pixels; the centre of pixel (0, 0) is at (0, 0)).
        camera_to_world: ``(4, 4)`` rigid transform from the camera's optical frame to the world (m).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    camera_to_world: np.ndarray

    @classmethod
    def looking_at(cls, eye, target, width: int, height: int, vertical_fov_deg: float, up=(0.0, 0.0, 1.0)) -> PinholeCamera:
        """A camera at ``eye`` ``(3,)`` looking at ``target`` ``(3,)`` with square pixels and the given vertical field
        of view; image +y is as close to world ``-up`` as the view direction allows."""
        eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
        forward = target - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        if np.linalg.norm(right) < 1e-9:
            raise ValueError("the view direction is parallel to the up vector")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, eye
        focal = 0.5 * height / math.tan(math.radians(vertical_fov_deg) / 2)
        return cls(int(width), int(height), focal, focal, (width - 1) / 2, (height - 1) / 2, pose)

    def rays(self) -> np.ndarray:
        """``(H, W, 3)`` direction of each pixel's ray in the camera frame, scaled so that its z is 1."""
        cols, rows = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return np.stack([(cols - self.cx) / self.fx, (rows - self.cy) / self.fy, np.ones((self.height, self.width))], axis=-1)

    def to_dict(self, depth_file: str) -> dict:
        return {
            "depth": depth_file, "width": self.width, "height": self.height,
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "camera_to_world": np.asarray(self.camera_to_world, dtype=float).tolist(),
        }


@dataclass(frozen=True)
class DepthView:
    """One depth image ``depth (H, W)`` float32 m (0 where nothing was measured) and the camera that took it."""

    depth: np.ndarray
    camera: PinholeCamera

    def points(self) -> np.ndarray:
        """``(P, 3)`` world coordinates of every measured pixel."""
        valid = np.isfinite(self.depth) & (self.depth > 0)
        local = self.camera.rays()[valid] * self.depth[valid, None]
        pose = self.camera.camera_to_world
        return local @ pose[:3, :3].T + pose[:3, 3]


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """A depth image as ``(H, W)`` float32 metres, 0 where nothing was measured: a 16-bit PNG in millimetres or a
    float ``.npy`` in metres (never unpickled)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "depth image does not exist")
    if path.suffix.lower() == ".npy":
        try:
            depth = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as err:
            raise DatasetError(path, f"not a readable .npy array ({err})") from None
        if depth.ndim != 2 or depth.dtype.kind != "f":
            raise DatasetError(path, f"a depth .npy must be a 2-D float array in metres, got {depth.dtype} {depth.shape}")
        depth = depth.astype(np.float32)
    elif path.suffix.lower() == ".png":
        try:
            with Image.open(path) as image:
                image.load()
                if image.mode not in ("I;16", "I;16B", "I"):
                    raise DatasetError(path, f"a depth PNG must be 16-bit greyscale in millimetres, got mode {image.mode!r}")
                depth = np.asarray(image, dtype=np.float32) / 1000.0
        except (UnidentifiedImageError, OSError, SyntaxError) as err:
            raise DatasetError(path, f"unreadable image ({err})") from None
    else:
        raise DatasetError(path, f"unsupported depth file type {path.suffix!r}; use a 16-bit .png (mm) or a float .npy (m)")
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def write_depth(depth: np.ndarray, path: str | os.PathLike) -> None:
    """Write ``depth (H, W)`` m as a 16-bit PNG in millimetres (``.png``, rounded, at most 65.5 m) or ``.npy``."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        np.save(path, np.asarray(depth, dtype=np.float32), allow_pickle=False)
        return
    millimetres = np.where(np.isfinite(depth) & (depth > 0), np.round(np.asarray(depth, dtype=np.float64) * 1000.0), 0.0)
    Image.fromarray(np.clip(millimetres, 0, 65535).astype(np.uint16)).save(path)


def read_cameras(path: str | os.PathLike, depth_dir: str | os.PathLike | None = None) -> tuple[list[DepthView], np.ndarray | None]:
    """The depth views a ``cameras.json`` lists (depth files relative to ``depth_dir``, default its folder) and
    its fusion box ``bounds (2, 3)`` (``None`` where the file gives none: the caller names the box); a
    :class:`DatasetError` naming the file and entry on any problem."""
    path = Path(path)
    folder = Path(depth_dir) if depth_dir is not None else path.parent
    if not path.is_file():
        raise DatasetError(path, "camera file does not exist")
    try:
        spec = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(path, f"not valid JSON ({err})") from None
    if not isinstance(spec, dict) or spec.get("format") != CAMERAS_FORMAT or spec.get("version") != CAMERAS_VERSION:
        raise DatasetError(path, f"expected an object with format {CAMERAS_FORMAT!r} and version {CAMERAS_VERSION}")
    bounds = None if spec.get("bounds") is None else _bounds(spec["bounds"], path)
    cameras = spec.get("cameras")
    if not isinstance(cameras, list) or not cameras:
        raise DatasetError(path, "cameras must be a non-empty list")
    views = []
    for index, entry in enumerate(cameras):
        where = f"{path}: cameras[{index}]"
        camera = camera_from_dict(entry, where)
        depth = read_depth(folder / str(entry["depth"]))
        if depth.shape != (camera.height, camera.width):
            raise DatasetError(folder / str(entry["depth"]), f"is {depth.shape[1]}x{depth.shape[0]} pixels, {where} says {camera.width}x{camera.height}")
        views.append(DepthView(depth, camera))
    return views, bounds


def write_cameras(views: list[DepthView], bounds: np.ndarray, folder: str | os.PathLike, suffix: str = ".png") -> Path:
    """Write each view's depth image (``view_<k><suffix>``) and a ``cameras.json`` listing them into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for index, view in enumerate(views):
        name = f"view_{index}{suffix}"
        write_depth(view.depth, folder / name)
        entries.append(view.camera.to_dict(name))
    spec = {"format": CAMERAS_FORMAT, "version": CAMERAS_VERSION, "bounds": np.asarray(bounds, dtype=float).tolist(), "cameras": entries}
    (folder / "cameras.json").write_text(json.dumps(spec, indent=2) + "\n")
    return folder / "cameras.json"


def _bounds(raw: object, where: Path) -> np.ndarray:
    try:
        bounds = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        bounds = np.zeros(0)
    if bounds.shape != (2, 3) or not np.isfinite(bounds).all() or not (bounds[1] > bounds[0]).all():
        raise DatasetError(where, f"bounds must be [[x0, y0, z0], [x1, y1, z1]] with every low below its high, got {raw!r}")
    return bounds


def camera_from_dict(entry: object, where: str) -> PinholeCamera:
    """The camera of a ``cameras.json`` entry (or of a dataset's ``depth_cameras`` metadata, :meth:`PinholeCamera.to_dict`);
    a :class:`DatasetError` naming ``where`` for a malformed one."""
    keys = ("depth", "width", "height", "fx", "fy", "cx", "cy", "camera_to_world")
    if not isinstance(entry, dict) or any(k not in entry for k in keys):
        raise DatasetError(where, f"each camera needs {', '.join(keys)}")
    try:
        pose = np.asarray(entry["camera_to_world"], dtype=np.float64)
        numbers = {k: float(entry[k]) for k in ("fx", "fy", "cx", "cy")}
        width, height = int(entry["width"]), int(entry["height"])
    except (TypeError, ValueError) as err:
        raise DatasetError(where, f"malformed camera ({err})") from None
    if width < 1 or height < 1 or not all(math.isfinite(v) for v in numbers.values()) or numbers["fx"] <= 0 or numbers["fy"] <= 0:
        raise DatasetError(where, "width, height, fx and fy must be positive and every number finite")
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise DatasetError(where, f"camera_to_world must be a 4x4 matrix, got shape {pose.shape}")
    rotation = pose[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0 or not np.allclose(pose[3], [0, 0, 0, 1]):
        raise DatasetError(where, "camera_to_world must be a rigid transform (a rotation and a translation, last row 0 0 0 1)")
    return PinholeCamera(width, height, camera_to_world=pose, **numbers)
