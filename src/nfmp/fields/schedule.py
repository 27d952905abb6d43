"""The coarse-to-fine schedule (BARF): which Fourier bands of every field are open at a point of training.

One object, :class:`BandMask`, is what every field and encoding takes; :class:`CoarseToFine` is the schedule that
gives the mask at a training-progress fraction. Band ``j`` of every field opens at the same time, so a field with
few bands (the deformation) is fully open early while a field with many (the template) keeps opening.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class BandMask:
    """How many Fourier bands are open: ``open_bands`` counts them (0: all closed, fractional: the next one is
    opening), ``None`` opens every band."""

    open_bands: float | None = None

    def weights(self, bands: int) -> torch.Tensor:
        """Weights ``(bands,)``: band j gets ``(1 - cos(pi * clamp(open_bands - j, 0, 1))) / 2``."""
        if self.open_bands is None:
            return torch.ones(bands)
        offsets = torch.clamp(self.open_bands - torch.arange(bands, dtype=torch.float32), 0.0, 1.0)
        return (1.0 - torch.cos(math.pi * offsets)) / 2.0


ALL_BANDS = BandMask()
"""Every band open: what inference and evaluation use."""


@dataclass(frozen=True)
class CoarseToFine:
    """Opens ``bands`` bands linearly between training progress 0 and ``open_at`` (a fraction in (0, 1])."""

    bands: int
    open_at: float

    def at(self, progress: float) -> BandMask:
        """The mask at training progress ``progress`` in [0, 1] (clamped)."""
        return BandMask(self.bands * min(max(progress / self.open_at, 0.0), 1.0))
