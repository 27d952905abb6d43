"""NFMP: per-demo scene-motion embeddings, a scene field (template + deformation) and a motion field."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from nfmp.config import ModelConfig
from nfmp.motions import ExplicitMotionField
from nfmp.scenes import SceneField


@dataclass(frozen=True)
class ModelSpec:
    """What the model is built for, besides its sizes: enough to rebuild it from a checkpoint."""

    num_demos: int
    scene_modality: str
    coord_dim: int
    value_dim: int
    motion_dim: int

    def to_dict(self) -> dict:
        return asdict(self)


class NFMP(nn.Module):
    """Neural Field Movement Primitives.

    Attributes:
        embeddings: ``(N, k)`` one scene-motion embedding per training demo, initialised at zero.
        scene_field: ``(coords (B, P, d), z (B, k)) -> values (B, P, c), offsets (B, P, d)``.
        motion_field: ``(times (B, T), z (B, k)) -> motion (B, T, n)``.
    """

    def __init__(self, config: ModelConfig, spec: ModelSpec) -> None:
        super().__init__()
        self.config = config
        self.spec = spec
        self.embeddings = nn.Parameter(torch.zeros(spec.num_demos, config.embedding_dim))
        self.scene_field = SceneField(
            spec.coord_dim, spec.value_dim, config.embedding_dim, config.template, config.deformation, config.hyper
        )
        self.motion_field = ExplicitMotionField(spec.motion_dim, config.embedding_dim, config.motion, config.hyper)
        self._schedule_bands = max(config.template.bands, config.deformation.bands, config.motion.bands)

    def alpha(self, progress: float | None) -> float | None:
        """Coarse-to-fine state for a training-progress fraction in [0, 1] (``None``: all bands open)."""
        if progress is None:
            return None
        return self._schedule_bands * min(max(progress / self.config.open_bands_at, 0.0), 1.0)

    def network_parameters(self) -> list[nn.Parameter]:
        """Every trainable parameter except the embeddings."""
        return [p for name, p in self.named_parameters() if name != "embeddings"]

    def scene(self, coords: torch.Tensor, z: torch.Tensor, progress: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Scene values ``(B, P, c)`` and deformation offsets ``(B, P, d)`` at ``coords (B, P, d)`` for ``z (B, k)``."""
        return self.scene_field(coords, z, self.alpha(progress))

    def motion(self, times: torch.Tensor, z: torch.Tensor, progress: float | None = None) -> torch.Tensor:
        """Motion ``(B, T, n)`` in dataset units at ``times (B, T)`` in [0, 1] for ``z (B, k)``."""
        return self.motion_field(times, z, self.alpha(progress))

    def motion_standardised(self, times: torch.Tensor, z: torch.Tensor, progress: float | None = None) -> torch.Tensor:
        """As :meth:`motion`, in standardised units (what the motion loss compares)."""
        return self.motion_field.standardised(times, z, self.alpha(progress))
