"""The explicit motion field (modality ``explicit``): ``G_z(t) -> q``, normalised time to joint values.

A per-scene MLP on encoded time whose weights come from a hypernetwork of the embedding. Outputs are
standardised; ``mean`` and ``scale`` buffers (set from the training data) map them back to the dataset's units:
``q = mean + scale * output``. It gives exactly one trajectory per scene: fed several demonstrations of one scene
it learns their mean.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from nfmp.data import resample_trajectory
from nfmp.errors import ConfigError
from nfmp.fields import ALL_BANDS, BandMask, FourierEncoding, HyperNetwork, MLPShape, batched_mlp
from nfmp.motions.base import MotionModality, MotionSolutions

if TYPE_CHECKING:
    from nfmp.config import ModelConfig, TrainConfig
    from nfmp.data import Trajectory

_MIN_SCALE = 1e-3


@dataclass
class ExplicitTargets:
    """Every demonstrated trajectory, standardised, on one time grid.

    Attributes:
        times: ``(T,)`` the grid in [0, 1].
        values: ``(P, T, n)`` one row per demonstrated trajectory (P >= number of scenes).
        trajectories_of: for each scene, the rows of ``values`` that belong to it.
    """

    times: torch.Tensor
    values: torch.Tensor
    trajectories_of: list[torch.Tensor]

    def pairs(self, scene_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """For a batch of scenes: the rows of :attr:`values` ``(P_batch,)`` and the batch position of each."""
        rows = [self.trajectories_of[s] for s in scene_index.tolist()]
        positions = torch.cat([torch.full((len(r),), b, dtype=torch.long) for b, r in enumerate(rows)])
        return torch.cat(rows).to(self.values.device), positions.to(self.values.device)


class ExplicitMotion(MotionModality):
    """Time ``(B, T)`` and embeddings ``(B, k)`` -> motion ``(B, T, n)``; sized by ``config.motion_field``."""

    name = "explicit"

    def __init__(self, motion_dim: int, embedding_dim: int, config: ModelConfig) -> None:
        super().__init__(motion_dim, embedding_dim, config)
        field, hyper = config.motion_field, config.hyper
        self.encoding = FourierEncoding(1, field.bands)
        shape = MLPShape(self.encoding.out_dim, field.hidden_width, field.hidden_layers, motion_dim)
        self.hyper = HyperNetwork(embedding_dim, shape, hyper.hidden_width, hyper.hidden_layers, hyper.form)
        self.register_buffer("mean", torch.zeros(motion_dim))
        self.register_buffer("scale", torch.ones(motion_dim))

    @property
    def bands(self) -> int:
        return self.encoding.bands

    def standardised(self, times: torch.Tensor, z: torch.Tensor, mask: BandMask = ALL_BANDS) -> torch.Tensor:
        """Times ``(B, T)`` in [0, 1] and embeddings ``(B, k)`` -> standardised motion ``(B, T, n)``."""
        return batched_mlp(self.encoding((times - 0.5).unsqueeze(-1), mask), self.hyper(z))

    def forward(self, times: torch.Tensor, z: torch.Tensor, mask: BandMask = ALL_BANDS) -> torch.Tensor:
        """Times ``(B, T)`` in [0, 1] and embeddings ``(B, k)`` -> motion ``(B, T, n)`` in dataset units."""
        return self.mean + self.scale * self.standardised(times, z, mask)

    def standardise(self, values: torch.Tensor) -> torch.Tensor:
        """Dataset units ``(..., n)`` -> standardised units."""
        return (values - self.mean) / self.scale

    def prepare(self, groups: list[list[Trajectory]], train: TrainConfig, device: torch.device) -> ExplicitTargets:
        """Resample every trajectory to ``train.trajectory_steps``, set the standardisation from all of them."""
        steps = train.trajectory_steps
        resampled = np.stack([resample_trajectory(t.times, t.values, steps) for group in groups for t in group])
        self.mean.copy_(torch.from_numpy(resampled.mean(axis=(0, 1))).float())
        self.scale.copy_(torch.from_numpy(np.maximum(resampled.std(axis=(0, 1)), _MIN_SCALE)).float())
        counts = [len(group) for group in groups]
        starts = np.cumsum([0, *counts])
        return ExplicitTargets(
            times=torch.linspace(0.0, 1.0, steps, device=device),
            values=self.standardise(torch.from_numpy(resampled).float().to(device)),
            trajectories_of=[torch.arange(start, start + count) for start, count in zip(starts, counts)],
        )

    def loss(
        self, z: torch.Tensor, targets: ExplicitTargets, scene_index: torch.Tensor, mask: BandMask, generator: torch.Generator
    ) -> torch.Tensor:
        """Mean squared standardised error over every demonstrated trajectory of the batch's scenes."""
        rows, positions = targets.pairs(scene_index)
        motion = self.standardised(targets.times.expand(len(scene_index), -1), z, mask)
        return ((motion[positions] - targets.values[rows]) ** 2).mean()

    def decode(self, z: torch.Tensor, steps: int, init: np.ndarray | None = None) -> list[MotionSolutions]:
        """One trajectory per embedding (cost 0); an explicit field takes no starting trajectory."""
        if init is not None:
            raise ConfigError("the explicit motion field gives one trajectory per scene and takes no init trajectory")
        if steps < 2:
            raise ConfigError(f"need at least 2 time steps, got {steps}")
        times = torch.linspace(0.0, 1.0, steps, device=z.device)
        with torch.no_grad():
            motion = self(times.expand(len(z), -1), z).cpu().double().numpy()
        return [MotionSolutions(motion[i : i + 1], np.zeros(1)) for i in range(len(z))]
