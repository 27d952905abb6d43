"""The interface every scene modality implements (RGB image now; signed distance later)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import torch


class SceneModality(ABC):
    """How a scene observation becomes field samples, and how a field becomes an observation again.

    A modality turns raw scenes into a :class:`SceneBank` of coordinates and target values, from which training
    and test-time optimisation draw random samples each step.
    """

    name: str
    coord_dim: int
    value_dim: int

    @abstractmethod
    def bank(self, scenes: np.ndarray) -> SceneBank:
        """Convert raw scenes ``(N, ...)`` into samples for the field."""

    @abstractmethod
    def loss(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-scene loss ``(B,)`` from values ``(B, P, value_dim)``."""

    @abstractmethod
    def render_coords(self, shape: tuple[int, ...]) -> torch.Tensor:
        """Coordinates ``(P, d)`` at which to evaluate the field to rebuild a scene of ``shape``."""

    @abstractmethod
    def values_to_scene(self, values: torch.Tensor, shape: tuple[int, ...]) -> np.ndarray:
        """Field values ``(M, P, c)`` at :meth:`render_coords` -> scenes ``(M, *shape)``."""

    @abstractmethod
    def check_compatible(self, scenes: np.ndarray, reference_shape: tuple[int, ...], where: str) -> None:
        """Raise if ``scenes`` cannot be used with a model trained on scenes of ``reference_shape``."""


class SceneBank:
    """Field samples of N scenes: shared or per-scene coordinates and per-scene target values.

    Attributes:
        coords: ``(P_all, d)`` coordinates shared by every scene (e.g. pixel centres).
        values: ``(N, P_all, c)`` target values.
    """

    def __init__(self, coords: torch.Tensor, values: torch.Tensor) -> None:
        self.coords = coords
        self.values = values

    def __len__(self) -> int:
        return self.values.shape[0]

    def to(self, device: torch.device | str) -> SceneBank:
        return SceneBank(self.coords.to(device), self.values.to(device))

    def sample(self, scene_index: torch.Tensor, count: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw ``count`` random samples (with replacement) per scene: ``(B, count, d)``, ``(B, count, c)``."""
        picks = torch.randint(self.coords.shape[0], (len(scene_index), count), generator=generator).to(self.coords.device)
        coords = self.coords[picks]
        values = self.values[scene_index.unsqueeze(1).to(self.values.device), picks]
        return coords, values

    def everything(self, scene_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """All samples of the given scenes: ``(B, P_all, d)``, ``(B, P_all, c)``."""
        coords = self.coords.unsqueeze(0).expand(len(scene_index), -1, -1)
        return coords, self.values[scene_index.to(self.values.device)]
