"""Surface scenes (modality ``sdf``) as a field: a point's position in the scene's box -> its signed distance to the
surface (observations: :class:`nfmp.codecs.SurfaceSamples`).

The field sees coordinates normalised isotropically to the box (its centre at 0, its longest side spanning
[-0.5, 0.5], so distances keep their proportions) and values clamped to ``±truncation`` and divided by it
(``model.scene``, :class:`SurfaceOptions`): the field's zero level set is the surface, and marching cubes of it is
the exported mesh.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from nfmp.codecs import SurfaceCodec, SurfaceSamples
from nfmp.codecs.mesh import SurfaceMesh, marching_cubes, write_mesh
from nfmp.codecs.surface import DEFAULT_TRUNCATION
from nfmp.config import SceneOptions
from nfmp.scenes.base import FieldEvaluator, PointBank, SceneModality
from nfmp.scenes.surface_support import DEFAULT_SURFACE_NOVELTY_LIMIT, SurfaceSupport

SURFACE_LOSSES = ("squared", "clamped-l1")
SURFACE_ERROR_MARGIN = 0.5
"""The surface modality's out-of-distribution bound: this x the largest leave-one-out reconstruction error. On a
grid of training poses a left-out pose lies a whole grid step from the others, twice as far as any unseen pose in
range: on tilted-box unseen poses (with and without depth noise) stay below 0.46 of the largest leave-one-out
error, boxes turned a quarter of the range past it reach 0.49 and more, and every one whose motion fails 0.64 and
more (BENCHMARKS.md, "Out-of-distribution flag"). A stand set past its range is explained about as well as an
unseen pose; the novelty (:mod:`nfmp.scenes.surface_support`) flags it."""
_CHUNK = 65536


@dataclass(frozen=True)
class SurfaceOptions(SceneOptions):
    """``model.scene`` of the ``sdf`` modality.

    The field fits signed distances clamped to ``±truncation`` (m) and divided by it; ``loss`` is ``squared`` (the
    paper's) or ``clamped-l1`` (DeepSDF's: absolute error, the prediction clamped too). Exported meshes are marching
    cubes on a grid of ``mesh_resolution`` cells along the scene box's longest side.
    """

    name: str = "sdf"
    truncation: float = DEFAULT_TRUNCATION
    loss: str = "squared"
    mesh_resolution: int = 96

    def problems(self) -> list[str]:
        """What is wrong with these values, in words (empty when nothing is)."""
        checks = [
            (self.truncation > 0, "truncation must be positive (m)"),
            (self.loss in SURFACE_LOSSES, f"loss must be one of {SURFACE_LOSSES}, got {self.loss!r}"),
            (self.mesh_resolution >= 4, "mesh_resolution must be at least 4 cells"),
        ]
        return [f"model.scene: {message}" for ok, message in checks if not ok]


@dataclass(frozen=True)
class BoxFrame:
    """The isotropic normalisation of a scene box ``bounds (2, 3)``: field coordinates = (x - centre) / side."""

    centre: np.ndarray
    side: float

    @classmethod
    def of(cls, bounds: np.ndarray) -> BoxFrame:
        bounds = np.asarray(bounds, dtype=np.float64)
        return cls(bounds.mean(axis=0), float((bounds[1] - bounds[0]).max()))

    def to_field(self, points: np.ndarray) -> torch.Tensor:
        """World points ``(P, 3)`` m -> field coordinates ``(P, 3)`` float32."""
        return torch.from_numpy(((np.asarray(points, dtype=np.float64) - self.centre) / self.side).astype(np.float32))


class SignedDistanceModality(SurfaceCodec, SceneModality):
    """Scenes are :class:`SurfaceSamples` in one box per dataset; the field is a truncated, scaled signed distance.

    ``settings`` (:class:`SurfaceOptions`) sets the truncation, the loss (``squared``: the paper's mean squared
    error; ``clamped-l1``: DeepSDF's mean absolute error with the prediction clamped to the truncation too) and the
    export grid.
    """

    coord_dim = 3
    value_dim = 1
    options = SurfaceOptions
    error_margin = SURFACE_ERROR_MARGIN

    settings: SurfaceOptions

    @property
    def truncation(self) -> float:
        return self.settings.truncation

    def bank(self, observations: Sequence[SurfaceSamples]) -> PointBank:
        frame = BoxFrame.of(observations[0].bounds)
        values = [torch.from_numpy(self.scaled(np.asarray(s.distances, dtype=np.float32))).unsqueeze(1) for s in observations]
        return PointBank([frame.to_field(s.points) for s in observations], values)

    def fit_support(self, observations: Sequence[SurfaceSamples], limit: float | None = None) -> SurfaceSupport:
        """The range of the training surfaces' shape moments (:class:`nfmp.scenes.surface_support.SurfaceSupport`)."""
        return SurfaceSupport.fit(observations, DEFAULT_SURFACE_NOVELTY_LIMIT if limit is None else limit)

    def restore_support(self, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, where: str) -> SurfaceSupport:
        return SurfaceSupport.from_state(tensors, meta, prefix, where)

    def loss(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per scene: the mean squared error of the scaled distances, or with ``clamped-l1`` the mean absolute
        error of the prediction clamped to [-1, 1] (the truncation)."""
        if self.settings.loss == "clamped-l1":
            return (predicted.clamp(-1.0, 1.0) - target).abs().mean(dim=(1, 2))
        return ((predicted - target) ** 2).mean(dim=(1, 2))

    def export(self, field: FieldEvaluator, signature: list) -> list[SurfaceMesh]:
        """The zero level set of the field for each embedding, by marching cubes on a grid of
        ``surface.mesh_resolution`` cells along the box's longest side (vertices in m)."""
        bounds = np.asarray(signature, dtype=np.float64)
        spacing = float((bounds[1] - bounds[0]).max()) / self.settings.mesh_resolution
        counts = np.maximum(np.round((bounds[1] - bounds[0]) / spacing).astype(int) + 1, 2)
        axes = [bounds[0, k] + spacing * np.arange(counts[k]) for k in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        coords = BoxFrame.of(bounds).to_field(grid)
        values = torch.cat([field(coords[start : start + _CHUNK]) for start in range(0, len(coords), _CHUNK)], dim=1)
        volumes = values[..., 0].float().cpu().numpy().reshape(-1, *counts)
        return [marching_cubes(volume, bounds, spacing) for volume in volumes]

    def save_export(self, exported: SurfaceMesh, stem: Path) -> Path:
        """A mesh as ``<stem>.ply``."""
        path = Path(f"{stem}.ply")
        write_mesh(exported, path)
        return path
