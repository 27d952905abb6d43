"""From depth images to a surface scene: TSDF fusion, a mesh, and signed-distance samples for the ``sdf`` modality.

:func:`fuse_depth` integrates depth views (:mod:`nfmp.codecs.depth`) into a truncated signed distance volume over
the scene box (voxels of ``voxel`` m; projective distances truncated at ``truncation``; each view's update weighted
equally) and :func:`extract_mesh` takes its zero level set where some view saw the voxel: an open mesh, as a real
scan is. :func:`signed_distance_samples` then draws the points a field trains on (near the surface at several
noise scales, plus uniform in the box) and their signed distances to that mesh (point-cloud-utils; the sign from
the side of the nearest surface the points lie on). :func:`fuse_scene` does all three.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nfmp.codecs.depth import DepthView, read_cameras
from nfmp.codecs.mesh import SurfaceMesh, marching_cubes, require
from nfmp.codecs.surface import SurfaceSamples
from nfmp.errors import ConfigError


@dataclass(frozen=True)
class FusionConfig:
    """How depth views become a surface scene (lengths in m).

    Attributes:
        voxel: TSDF voxel side.
        truncation: distance beyond which projective distances are truncated (a few voxels).
        near_samples: samples near the surface: a point on the mesh plus Gaussian noise of a scale drawn from
            ``noise_scales``.
        uniform_samples: samples uniform in the scene box.
        noise_scales: standard deviations of the noise near the surface.
        seed: seed of the sampling.
    """

    voxel: float = 0.003
    truncation: float = 0.012
    near_samples: int = 40000
    uniform_samples: int = 10000
    noise_scales: tuple[float, ...] = (0.002, 0.008, 0.03)
    seed: int = 0

    def validate(self) -> None:
        if not (self.voxel > 0 and self.truncation >= self.voxel):
            raise ConfigError(f"fusion needs voxel > 0 and truncation >= voxel, got {self.voxel} and {self.truncation}")
        if self.near_samples < 0 or self.uniform_samples < 0 or self.near_samples + self.uniform_samples < 1:
            raise ConfigError("fusion needs a non-negative number of near and uniform samples, at least one in all")
        if not self.noise_scales or any(s <= 0 for s in self.noise_scales):
            raise ConfigError(f"noise_scales must be one or more positive lengths, got {self.noise_scales}")


@dataclass(frozen=True)
class TSDFVolume:
    """A fused volume: ``values (X, Y, Z)`` truncated signed distance in units of the truncation (1 in free space,
    negative behind surfaces), ``weights (X, Y, Z)`` how many views updated each voxel, voxel ``(i, j, k)`` at
    ``bounds[0] + voxel * (i, j, k)``."""

    values: np.ndarray
    weights: np.ndarray
    bounds: np.ndarray
    voxel: float


def fuse_depth(views: Sequence[DepthView], bounds: np.ndarray, config: FusionConfig = FusionConfig()) -> TSDFVolume:
    """Integrate ``views`` into a TSDF over the box ``bounds (2, 3)`` (m)."""
    config.validate()
    bounds = np.asarray(bounds, dtype=np.float64)
    counts = np.floor((bounds[1] - bounds[0]) / config.voxel).astype(int) + 1
    axes = [(bounds[0, k] + config.voxel * np.arange(counts[k])).astype(np.float32) for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.ones(len(centres), dtype=np.float32)
    weights = np.zeros(len(centres), dtype=np.float32)
    for view in views:
        camera = view.camera
        pose = camera.camera_to_world.astype(np.float32)
        local = (centres - pose[:3, 3]) @ pose[:3, :3]  # world -> optical frame
        z = local[:, 2]
        ahead = z > 1e-6
        cols = np.full(len(z), -1)
        rows = np.full(len(z), -1)
        cols[ahead] = np.round(camera.fx * local[ahead, 0] / z[ahead] + camera.cx).astype(int)
        rows[ahead] = np.round(camera.fy * local[ahead, 1] / z[ahead] + camera.cy).astype(int)
        seen = ahead & (cols >= 0) & (cols < camera.width) & (rows >= 0) & (rows < camera.height)
        measured = np.zeros(len(z), dtype=np.float32)
        measured[seen] = view.depth[rows[seen], cols[seen]]
        distance = measured - z  # along the optical axis, positive in front of the surface
        update = seen & (measured > 0) & (distance >= -config.truncation)
        new = np.minimum(1.0, distance[update] / config.truncation)
        values[update] = (values[update] * weights[update] + new) / (weights[update] + 1)
        weights[update] += 1
    shape = tuple(counts)
    return TSDFVolume(values.reshape(shape), weights.reshape(shape), bounds, config.voxel)


def extract_mesh(volume: TSDFVolume) -> SurfaceMesh:
    """The zero level set of a fused volume in the cells whose eight corners were all seen (m), oriented outwards:
    a cell with an unseen corner would put a false surface where the seen band behind a surface ends."""
    seen = volume.weights > 0
    cells = seen[:-1, :-1, :-1].copy()
    for di, dj, dk in itertools.product((0, 1), repeat=3):
        cells &= seen[di : di + seen.shape[0] - 1, dj : dj + seen.shape[1] - 1, dk : dk + seen.shape[2] - 1]
    mask = np.zeros_like(seen)
    mask[1:, 1:, 1:] = cells  # scikit-image reads the mask of a cell at its far corner
    return marching_cubes(volume.values, volume.bounds, volume.voxel, mask=mask)


def mesh_signed_distance(mesh: SurfaceMesh) -> Callable[[np.ndarray], np.ndarray]:
    """``points (P, 3) -> (P,)`` signed distance (m) to ``mesh``, negative behind its faces: the distance to the
    nearest point of the mesh (point-cloud-utils), its sign that of the offset along the mesh's normal there
    (vertex normals interpolated over the face). A fused scan is open (the undersides were never seen), so it has
    no inside for a winding number to find; the side of the nearest surface is what the cameras saw."""
    pcu = require("point_cloud_utils")
    vertices, faces = np.ascontiguousarray(mesh.vertices), np.ascontiguousarray(mesh.faces, dtype=np.int32)
    normals = np.asarray(pcu.estimate_mesh_vertex_normals(vertices, faces, weighting_type="angle"))

    def distance(points: np.ndarray) -> np.ndarray:
        points = np.ascontiguousarray(points, dtype=np.float64)
        unsigned, face, barycentric = pcu.closest_points_on_mesh(points, vertices, faces)
        corners = faces[np.asarray(face)]
        weights = np.asarray(barycentric)[:, :, None]
        nearest = (vertices[corners] * weights).sum(axis=1)
        normal = (normals[corners] * weights).sum(axis=1)
        side = np.where(np.einsum("ij,ij->i", points - nearest, normal) < 0, -1.0, 1.0)
        return side * np.asarray(unsigned)

    return distance


def signed_distance_samples(
    distance: Callable[[np.ndarray], np.ndarray], surface: SurfaceMesh, bounds: np.ndarray, config: FusionConfig = FusionConfig()
) -> SurfaceSamples:
    """Samples of a scene whose signed distance is ``distance`` (``(P, 3) -> (P,)``, m) and whose surface
    ``surface`` is sampled for the near points; every point inside ``bounds``. The samples keep ``surface`` as
    their mesh."""
    config.validate()
    bounds = np.asarray(bounds, dtype=np.float64)
    rng = np.random.default_rng(config.seed)
    near = np.zeros((0, 3))
    if config.near_samples:
        on_surface, _ = surface.sample(config.near_samples, rng)
        scales = rng.choice(np.asarray(config.noise_scales, dtype=np.float64), size=config.near_samples)
        near = np.clip(on_surface + rng.normal(size=on_surface.shape) * scales[:, None], bounds[0], bounds[1])
    uniform = rng.uniform(bounds[0], bounds[1], size=(config.uniform_samples, 3))
    points = np.concatenate([near, uniform])
    return SurfaceSamples(points.astype(np.float32), distance(points).astype(np.float32), bounds, surface)


def fuse_scene(views: Sequence[DepthView], bounds: np.ndarray, config: FusionConfig = FusionConfig()) -> SurfaceSamples:
    """Depth views -> TSDF -> mesh -> signed-distance samples (with the fused mesh) in the box ``bounds (2, 3)``."""
    mesh = extract_mesh(fuse_depth(views, bounds, config))
    if mesh.empty:
        measured = np.concatenate([view.depth[view.depth > 0] for view in views])
        read = "no view has a measured pixel" if not len(measured) else f"the depths read lie in {measured.min():.3g}-{measured.max():.3g} m"
        raise ConfigError(
            f"the depth views show no surface inside the box {np.asarray(bounds).tolist()} ({read}; 16-bit PNGs are read as "
            "millimetres and .npy files as metres); check the depth unit, the camera poses and the box"
        )
    return signed_distance_samples(mesh_signed_distance(mesh), mesh, bounds, config)


def fuse_folder(depth_dir: Path, cameras: Path | None = None, bounds: np.ndarray | None = None, config: FusionConfig = FusionConfig()) -> tuple[SurfaceSamples, int]:
    """The surface scene of the depth images of ``depth_dir`` (:func:`fuse_scene`), as ``cameras``
    (default ``depth_dir/cameras.json``) lists them, in the fusion box ``bounds (2, 3)`` (default: the file's), and
    how many views it fused; :class:`ConfigError` for bounds whose low is not below their high, or for no bounds
    in either place."""
    path = cameras or depth_dir / "cameras.json"
    views, listed = read_cameras(path, depth_dir)
    if bounds is None and listed is None:
        raise ConfigError(f"{path} gives no fusion bounds; name the box to fuse in (nfmp fuse --bounds X0 Y0 Z0 X1 Y1 Z1, m)")
    if bounds is not None:
        bounds = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
        if not (bounds[1] > bounds[0]).all():
            raise ConfigError(f"bounds: every low must be below its high, got {bounds.tolist()}")
    return fuse_scene(views, listed if bounds is None else bounds, config), len(views)
