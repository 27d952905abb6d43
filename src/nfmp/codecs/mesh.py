"""Triangle meshes of surface scenes: PLY files, marching cubes of a sampled field, Chamfer distance, volume and a
shaded picture.

Mesh files are read and written by point-cloud-utils and isosurfaces extracted by scikit-image (the ``surface``
extra: ``pip install 'nfmp[surface]'``); both are imported only when used.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nfmp.errors import DatasetError, NfmpError

_SURFACE_EXTRA = "pip install 'nfmp[surface]'"


def require(module: str):
    """Import one of the ``surface`` extra's libraries (``point_cloud_utils``, ``skimage.measure``), or say how to
    install it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise NfmpError(f"surface scenes need {module.split('.')[0]}; install the surface extra: {_SURFACE_EXTRA}") from None


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh: ``vertices (V, 3)`` float64 m and ``faces (F, 3)`` int64 vertex indices (may be empty);
    ``bounds (2, 3)``, if known, the scene box it belongs to (what its pictures frame)."""

    vertices: np.ndarray
    faces: np.ndarray
    bounds: np.ndarray | None = None

    @property
    def empty(self) -> bool:
        return len(self.faces) == 0

    def face_normals(self) -> np.ndarray:
        """``(F, 3)`` unit normals (by the right-hand rule of each face's vertex order)."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        normals = np.cross(b - a, c - a)
        return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)

    def volume(self) -> float:
        """Enclosed volume (m³) by the divergence theorem; meaningful for a closed, consistently oriented mesh."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return float(abs(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)

    def sample(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``count`` points uniformly on the surface (by area) ``(count, 3)`` and the normals of their faces
        ``(count, 3)``."""
        if self.empty:
            raise NfmpError("cannot sample points on an empty mesh")
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        faces = rng.choice(len(areas), size=count, p=areas / areas.sum())
        u, v = rng.random(count), rng.random(count)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        points = a[faces] + u[:, None] * (b[faces] - a[faces]) + v[:, None] * (c[faces] - a[faces])
        return points, self.face_normals()[faces]


def read_mesh(path: str | os.PathLike) -> SurfaceMesh:
    """A triangle mesh file (PLY, OBJ, OFF, STL: whatever point-cloud-utils reads); :class:`DatasetError` if it is
    missing, unreadable or not a triangle mesh."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "mesh file does not exist")
    pcu = require("point_cloud_utils")
    try:
        vertices, faces = pcu.load_mesh_vf(str(path))
    except (ValueError, RuntimeError, OSError) as err:
        raise DatasetError(path, f"unreadable mesh ({err})") from None
    vertices, faces = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.isfinite(vertices).all():
        raise DatasetError(path, "mesh vertices must be finite 3-D points")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise DatasetError(path, "mesh faces refer to vertices that do not exist")
    return SurfaceMesh(vertices, faces)


def write_mesh(mesh: SurfaceMesh, path: str | os.PathLike) -> None:
    """Write ``mesh`` to ``path`` (PLY by its suffix, or any format point-cloud-utils writes)."""
    pcu = require("point_cloud_utils")
    pcu.save_mesh_vf(str(path), np.ascontiguousarray(mesh.vertices, dtype=np.float64), np.ascontiguousarray(mesh.faces, dtype=np.int32))


def marching_cubes(values: np.ndarray, bounds: np.ndarray, spacing: float, mask: np.ndarray | None = None) -> SurfaceMesh:
    """The zero level set of a field sampled on a grid: ``values (X, Y, Z)`` at ``bounds[0] + spacing * (i, j, k)``
    (m), cells only where ``mask (X, Y, Z)`` is true if given; an empty mesh where the field never changes sign.
    Faces are oriented with normals pointing towards positive values (outwards for a signed distance)."""
    measure = require("skimage.measure")
    bounds = np.asarray(bounds, dtype=np.float64)
    empty = SurfaceMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), bounds)
    if values.min() > 0 or values.max() < 0 or min(values.shape) < 2:
        return empty
    try:
        vertices, faces, _, _ = measure.marching_cubes(values, level=0.0, spacing=(spacing,) * 3, mask=mask)
    except (ValueError, RuntimeError):  # no crossing inside the mask
        return empty
    return SurfaceMesh(vertices.astype(np.float64) + bounds[0], faces.astype(np.int64), bounds)


def distance_to_mesh(points: np.ndarray, mesh: SurfaceMesh) -> np.ndarray:
    """Distance ``(P,)`` m from each of ``points (P, 3)`` to the nearest point of ``mesh`` (point-cloud-utils)."""
    pcu = require("point_cloud_utils")
    vertices, faces = np.ascontiguousarray(mesh.vertices), np.ascontiguousarray(mesh.faces, dtype=np.int32)
    return np.asarray(pcu.closest_points_on_mesh(np.ascontiguousarray(points, dtype=np.float64), vertices, faces)[0])


def chamfer_distance(first: SurfaceMesh, second: SurfaceMesh, count: int = 30000, seed: int = 0) -> float:
    """Symmetric Chamfer distance (m): the mean distance from ``count`` points sampled on each mesh to the other
    mesh (its nearest point, not its nearest sample), averaged over both directions; ``inf`` if either is empty."""
    if first.empty or second.empty:
        return float("inf")
    rng = np.random.default_rng(seed)
    a, _ = first.sample(count, rng)
    b, _ = second.sample(count, rng)
    return float(0.5 * (distance_to_mesh(a, second).mean() + distance_to_mesh(b, first).mean()))


def render_mesh(
    mesh: SurfaceMesh, bounds: np.ndarray | None = None, size: int = 192, azimuth_deg: float = 200.0, elevation_deg: float = 35.0, seed: int = 0
) -> np.ndarray:
    """A shaded picture ``(size, size, 3)`` uint8 of ``mesh`` framing the box ``bounds (2, 3)``, seen
    orthographically from the direction ``azimuth``/``elevation`` (degrees, from the box centre towards the viewer;
    azimuth 0 is +x, 180 the side of a robot at the origin): points sampled densely on the surface, the nearest
    kept per pixel, lit from the viewer."""
    if mesh.empty:
        return np.full((size, size, 3), 255, dtype=np.uint8)
    if bounds is None:
        bounds = mesh.bounds if mesh.bounds is not None else np.stack([mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)])
    points, normals = mesh.sample(size * size * 6, np.random.default_rng(seed))
    return _splat(points, normals, bounds, size, azimuth_deg, elevation_deg)


def render_points(points: np.ndarray, bounds: np.ndarray, size: int = 192, azimuth_deg: float = 200.0, elevation_deg: float = 35.0) -> np.ndarray:
    """:func:`render_mesh` for points without normals ``(P, 3)``, shaded by their distance to the viewer."""
    return _splat(np.asarray(points, dtype=np.float64), None, bounds, size, azimuth_deg, elevation_deg)


def _splat(points: np.ndarray, normals: np.ndarray | None, bounds: np.ndarray, size: int, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    azimuth, elevation = np.radians(azimuth_deg), np.radians(elevation_deg)
    towards_viewer = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    right = np.cross([0.0, 0.0, 1.0], towards_viewer)
    right /= np.linalg.norm(right)
    up = np.cross(towards_viewer, right)
    bounds = np.asarray(bounds, dtype=np.float64)
    centre, radius = bounds.mean(axis=0), 0.5 * np.linalg.norm(bounds[1] - bounds[0])
    local = points - centre
    cols = np.floor((local @ right / radius + 1) * 0.5 * size).astype(int)
    rows = np.floor((1 - local @ up / radius) * 0.5 * size).astype(int)
    depth = local @ towards_viewer  # larger is nearer
    inside = (cols >= 0) & (cols < size) & (rows >= 0) & (rows < size)
    pixel = rows[inside] * size + cols[inside]
    depth = depth[inside]
    order = np.lexsort((-depth, pixel))  # per pixel, nearest first
    pixel, first = np.unique(pixel[order], return_index=True)
    chosen = np.flatnonzero(inside)[order[first]]
    if normals is not None:
        shade = 0.25 + 0.75 * np.abs(normals[chosen] @ towards_viewer)
    else:
        near = depth[order[first]]
        shade = 0.35 + 0.65 * (near - near.min()) / max(float(np.ptp(near)), 1e-9)
    image = np.full((size * size, 3), 255.0)
    image[pixel] = shade[:, None] * np.array([120.0, 160.0, 215.0])
    return image.reshape(size, size, 3).round().astype(np.uint8)
