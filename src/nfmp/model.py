"""NFMP: one scene-motion embedding per training scene, a scene field (template + deformation) and a motion
field, the modalities named by the config."""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import torch
from torch import nn

from nfmp.config import AUTO, ModelConfig
from nfmp.errors import ConfigError
from nfmp.fields import ALL_BANDS, BandMask, CoarseToFine, DeformedTemplateField
from nfmp.motions import MotionModality, motion_modality
from nfmp.scenes import SceneModality, scene_modality


@dataclass(frozen=True)
class ModelSpec:
    """What the model is built for, besides its config: enough to rebuild it from a checkpoint.

    ``num_demos`` training scenes (one embedding each), ``coord_dim -> value_dim`` the scene field,
    ``motion_dim`` joints or coordinates of a motion.
    """

    num_demos: int
    coord_dim: int
    value_dim: int
    motion_dim: int

    def to_dict(self) -> dict:
        return asdict(self)


class NFMP(nn.Module):
    """Neural Field Movement Primitives.

    Attributes:
        embeddings: ``(N, k)`` one scene-motion embedding per training scene, initialised at zero.
        scene_modality: the (stateless) scene modality the config names.
        scene_field: ``(coords (B, P, d), z (B, k), mask) -> values (B, P, c), offsets (B, P, d)``.
        motion_field: the motion modality the config names (:class:`nfmp.motions.MotionModality`).
        schedule: the coarse-to-fine schedule of every field (:class:`nfmp.fields.CoarseToFine`).
    """

    def __init__(self, config: ModelConfig, spec: ModelSpec) -> None:
        super().__init__()
        if config.scene.name == AUTO:
            raise ConfigError("model.scene.name is 'auto'; training resolves it from the dataset before building (nfmp.auto.resolved_config)")
        self.scene_modality: SceneModality = scene_modality(config.scene.name, config.scene)
        motion_class = motion_modality(config.motion.name)
        config = dataclasses.replace(config, motion=motion_class.options.taken_by(config.motion, config.motion.name))
        self.config = config
        self.spec = spec
        if (spec.coord_dim, spec.value_dim) != (self.scene_modality.coord_dim, self.scene_modality.value_dim):
            raise ConfigError(
                f"the model spec's scene field is {spec.coord_dim} -> {spec.value_dim}, but {config.scene.name!r} "
                f"scenes are {self.scene_modality.coord_dim} -> {self.scene_modality.value_dim}"
            )
        self.embeddings = nn.Parameter(torch.zeros(spec.num_demos, config.embedding_dim))
        self.scene_field = DeformedTemplateField(
            spec.coord_dim, spec.value_dim, config.embedding_dim, config.template, config.deformation, config.hyper
        )
        self.motion_field: MotionModality = motion_class(spec.motion_dim, config.embedding_dim, config)
        self.schedule = CoarseToFine(max(self.scene_field.bands, self.motion_field.bands), config.open_bands_at)

    def network_parameters(self) -> list[nn.Parameter]:
        """Every trainable parameter except the embeddings."""
        return [p for name, p in self.named_parameters() if name != "embeddings"]

    def scene(self, coords: torch.Tensor, z: torch.Tensor, mask: BandMask = ALL_BANDS) -> tuple[torch.Tensor, torch.Tensor]:
        """Scene values ``(B, P, c)`` and deformation offsets ``(B, P, d)`` at ``coords (B, P, d)`` for ``z (B, k)``."""
        return self.scene_field(coords, z, mask)
