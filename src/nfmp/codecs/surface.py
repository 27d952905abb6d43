"""Surface observations (``sdf``): points of a scene's box with their signed distance to its surface.

An observation is a :class:`SurfaceSamples`: points of one scene with their signed distance (m, negative inside)
to its surface, each scene with its own points (near the surface at several noise scales and uniform in the box,
:func:`nfmp.codecs.fusion.signed_distance_samples`), all of a dataset in one box, ``bounds``. On disk:
``sdf.npz`` (arrays ``points (P, 3)``, ``distances (P,)``, ``bounds (2, 3)``) and, if the scene has one, the mesh
it was sampled from as ``mesh.ply`` beside it.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from nfmp.codecs.base import SceneCodec
from nfmp.codecs.mesh import SurfaceMesh, read_mesh, render_mesh, render_points, write_mesh
from nfmp.errors import DatasetError

MESH_FILE = "mesh.ply"
DEFAULT_TRUNCATION = 0.05
"""Signed distances beyond this (m) are clamped: the field's default truncation, and what previews and stacked
scenes are drawn at where no field names another."""
_ARRAYS = ("points", "distances", "bounds")
_STACK_GRID = 16


@dataclass(frozen=True)
class SurfaceSamples:
    """One surface scene.

    Attributes:
        points: ``(P, 3)`` float32 sample positions (m), inside ``bounds``.
        distances: ``(P,)`` float32 signed distance of each point to the surface (m, negative inside).
        bounds: ``(2, 3)`` float64 the scene box ``[[x0, y0, z0], [x1, y1, z1]]`` (m).
        mesh: the surface the samples came from (a fused or true mesh), for pictures and Chamfer distances; None
            when there is none.
    """

    points: np.ndarray
    distances: np.ndarray
    bounds: np.ndarray
    mesh: SurfaceMesh | None = None


class SurfaceCodec(SceneCodec):
    """Scenes are :class:`SurfaceSamples` in one box per dataset. :attr:`truncation` (m) is where signed distances
    are clamped when scenes are drawn (:meth:`preview`) or stacked (:meth:`stack`)."""

    name = "sdf"
    file_name = "sdf.npz"
    one_signature = True

    @property
    def truncation(self) -> float:
        return DEFAULT_TRUNCATION

    def read(self, path: Path) -> SurfaceSamples:
        """``sdf.npz`` (never unpickled) and the ``mesh.ply`` beside it, if any."""
        path = Path(path)
        self.check_file(path)
        try:
            with np.load(path, allow_pickle=False) as archive:
                missing = [name for name in _ARRAYS if name not in archive.files]
                if missing:
                    raise DatasetError(path, f"is missing array(s) {missing}; an sdf scene holds {list(_ARRAYS)}")
                arrays = {name: archive[name] for name in _ARRAYS}
        except (ValueError, OSError, EOFError) as err:
            raise DatasetError(path, f"not a readable .npz archive ({err})") from None
        for name, array in arrays.items():
            if array.dtype.kind != "f":
                raise DatasetError(path, f"array {name!r} must hold floats, got {array.dtype}")
        mesh_path = path.with_name(MESH_FILE)
        bounds = arrays["bounds"].astype(np.float64)
        mesh = dataclasses.replace(read_mesh(mesh_path), bounds=bounds) if mesh_path.is_file() else None
        scene = SurfaceSamples(arrays["points"].astype(np.float32), arrays["distances"].astype(np.float32), bounds, mesh)
        self.validate(scene, str(path))
        return scene

    def write(self, observation: SurfaceSamples, path: Path) -> None:
        path = Path(path)
        np.savez(path, points=observation.points, distances=observation.distances, bounds=observation.bounds)
        if observation.mesh is not None:
            write_mesh(observation.mesh, path.with_name(MESH_FILE))

    def validate(self, observation: object, where: str) -> None:
        if not isinstance(observation, SurfaceSamples):
            raise DatasetError(where, f"an sdf scene must be SurfaceSamples, got {type(observation).__name__}")
        points, distances, bounds = observation.points, observation.distances, observation.bounds
        if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
            raise DatasetError(where, f"points must have shape (P, 3) with P >= 1, got {points.shape}")
        if distances.shape != (len(points),):
            raise DatasetError(where, f"distances must have shape ({len(points)},), one per point, got {distances.shape}")
        if bounds.shape != (2, 3) or not np.isfinite(bounds).all() or not (bounds[1] > bounds[0]).all():
            raise DatasetError(where, f"bounds must be [[x0, y0, z0], [x1, y1, z1]] with every low below its high, got {bounds.tolist()}")
        for name, array in (("points", points), ("distances", distances)):
            bad = np.flatnonzero(~np.isfinite(array.reshape(len(points), -1)).all(axis=1))
            if bad.size:
                raise DatasetError(where, f"NaN or infinite {name} at sample(s) {bad[:5].tolist()}")
        slack = 1e-5 * float((bounds[1] - bounds[0]).max())
        outside = np.flatnonzero(((points < bounds[0] - slack) | (points > bounds[1] + slack)).any(axis=1))
        if outside.size:
            raise DatasetError(where, f"{outside.size} point(s) lie outside the scene box {bounds.tolist()}, e.g. {points[outside[0]].tolist()}")

    def signature(self, observation: SurfaceSamples) -> list:
        """The scene box ``[[x0, y0, z0], [x1, y1, z1]]`` (m)."""
        return np.asarray(observation.bounds, dtype=np.float64).tolist()

    def incompatibility(self, observation: SurfaceSamples, signature: list) -> str | None:
        if not np.allclose(observation.bounds, np.asarray(signature, dtype=np.float64), rtol=0, atol=1e-9):
            return (
                f"is sampled in the box {observation.bounds.tolist()} but the model was trained in {list(signature)}; fuse and sample it "
                "in the training box (nfmp fuse --bounds, or the bounds of cameras.json)"
            )
        return None

    def content_digest(self, observation: SurfaceSamples) -> bytes:
        digest = hashlib.sha256()
        for array in (observation.points, observation.distances, observation.bounds):
            array = np.ascontiguousarray(array)
            digest.update(f"{array.dtype.str}{array.shape}".encode() + array.tobytes())
        return digest.digest()

    def scaled(self, distances: np.ndarray) -> np.ndarray:
        """Signed distances (m) -> field values: clamped to ``±truncation`` and divided by it, in [-1, 1]
        (float32 in, float32 out)."""
        return np.clip(distances, -self.truncation, self.truncation) / self.truncation

    def preview(self, observation: SurfaceSamples | SurfaceMesh) -> np.ndarray:
        """A shaded view of a mesh, or of a scene's mesh, or (a scene without one) of its points within a tenth of
        the truncation of the surface."""
        if isinstance(observation, SurfaceMesh):
            return render_mesh(observation)
        if observation.mesh is not None:
            return render_mesh(observation.mesh, observation.bounds)
        near = np.abs(observation.distances) < 0.1 * self.truncation
        return render_points(observation.points[near], observation.bounds)

    def stack(self, observations: Sequence[SurfaceSamples]) -> np.ndarray:
        """Each scene's scaled distance at the nearest of its samples to every point of a fixed 16³ grid over the
        box: ``(N, 16, 16, 16)``, for methods that compare scenes directly (the nearest-scene reference)."""
        bounds = np.asarray(observations[0].bounds, dtype=np.float64)
        axes = [np.linspace(bounds[0, k], bounds[1, k], _STACK_GRID) for k in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        volumes = []
        for scene in observations:
            nearest = cKDTree(scene.points).query(grid)[1]
            volumes.append(self.scaled(scene.distances[nearest]).reshape((_STACK_GRID,) * 3))
        return np.stack(volumes)
