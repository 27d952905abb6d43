"""The interface of a motion modality: a motion field, its training targets, its loss and its decoding.

A motion modality is a module (it holds the motion field's weights) with four jobs:

- :meth:`MotionModality.prepare` turns the demonstrated trajectories, grouped by scene, into training targets
  (and may set buffers from them, such as a standardisation);
- :meth:`MotionModality.loss` is the motion term of the training loss for a batch of scenes;
- :meth:`MotionModality.decode` turns embeddings into one or more trajectories per scene, each with a cost;
- :attr:`MotionModality.bands` says how many Fourier bands the coarse-to-fine schedule has to open for it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
from torch import nn

from nfmp.config import MotionOptions
from nfmp.fields import BandMask

if TYPE_CHECKING:
    from nfmp.config import ModelConfig, TrainConfig
    from nfmp.data import Trajectory


@dataclass
class MotionSolutions:
    """The trajectories a motion field gives for one scene, best (lowest cost) first.

    Attributes:
        trajectories: ``(K, T, n)`` float64 in the dataset's units.
        costs: ``(K,)`` the field's cost of each (0 for an explicit field, which has no cost).
    """

    trajectories: np.ndarray
    costs: np.ndarray

    @property
    def best(self) -> np.ndarray:
        """The lowest-cost trajectory ``(T, n)``."""
        return self.trajectories[0]


def best_trajectories(solutions: list[MotionSolutions]) -> np.ndarray:
    """The lowest-cost trajectory of every scene: ``(M, T, n)``."""
    return np.stack([s.best for s in solutions])


class MotionModality(nn.Module, ABC):
    """A motion representation and its field; ``name`` is its registry key (written in checkpoints).

    Built as ``cls(motion_dim, embedding_dim, config)`` with the model's :class:`~nfmp.config.ModelConfig`, whose
    ``motion`` section is of the class ``options`` (a :class:`nfmp.config.MotionOptions` subclass beside the
    modality; the plain section for a modality without options); the same construction must give the same
    parameter names, so that a checkpoint loads into it.
    """

    name: ClassVar[str]
    options: ClassVar[type[MotionOptions]] = MotionOptions

    def __init__(self, motion_dim: int, embedding_dim: int, config: ModelConfig) -> None:
        super().__init__()
        self.motion_dim = motion_dim
        self.embedding_dim = embedding_dim

    @property
    @abstractmethod
    def bands(self) -> int:
        """The most Fourier bands of any of its encodings."""

    @abstractmethod
    def prepare(self, groups: list[list[Trajectory]], train: TrainConfig, device: torch.device) -> Any:
        """Training targets from the trajectories of every scene (``groups[i]``: one or more for scene i)."""

    @abstractmethod
    def loss(
        self, z: torch.Tensor, targets: Any, scene_index: torch.Tensor, mask: BandMask, generator: torch.Generator
    ) -> torch.Tensor:
        """The (unweighted) motion loss, a scalar, for embeddings ``z (B, k)`` of the scenes ``scene_index (B,)``."""

    def size_buffers(self, state: dict[str, torch.Tensor]) -> None:
        """Before a stored ``state`` (names without the module's prefix) loads: give the buffers whose shape the
        training data sets in :meth:`prepare` the stored shape. The default has none."""

    @abstractmethod
    def decode(self, z: torch.Tensor, steps: int, init: np.ndarray | None = None) -> list[MotionSolutions]:
        """Trajectories at ``steps`` evenly spaced times for each of ``z (M, k)``; ``init (M, T, n)`` (optional)
        are starting trajectories, for modalities that find their trajectory by optimisation."""
