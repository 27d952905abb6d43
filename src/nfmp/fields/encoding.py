"""Fourier positional encoding with a coarse-to-fine band mask (BARF, :mod:`nfmp.fields.schedule`)."""

from __future__ import annotations

import math

import torch
from torch import nn

from nfmp.fields.schedule import ALL_BANDS, BandMask


class FourierEncoding(nn.Module):
    """``Γ(x) = [x, cos(2^0 π x), sin(2^0 π x), …, cos(2^(L-1) π x), sin(2^(L-1) π x)]`` with band masks.

    The raw coordinates are always passed through unmasked; band j (both its cosine and sine, all input
    dimensions) is scaled by :meth:`BandMask.weights`.
    """

    def __init__(self, in_dim: int, bands: int) -> None:
        super().__init__()
        if in_dim < 1 or bands < 0:
            raise ValueError(f"need in_dim >= 1 and bands >= 0, got {in_dim}, {bands}")
        self.in_dim = in_dim
        self.bands = bands
        self.register_buffer("frequencies", math.pi * 2.0 ** torch.arange(bands, dtype=torch.float32), persistent=False)

    @property
    def out_dim(self) -> int:
        return self.in_dim * (1 + 2 * self.bands)

    def forward(self, x: torch.Tensor, mask: BandMask = ALL_BANDS) -> torch.Tensor:
        """Encode ``x`` of shape ``(..., in_dim)`` into ``(..., in_dim * (1 + 2 * bands))``.

        Feature order after the raw input: for each band j, the cosines of all input dims, then their sines.
        """
        if self.bands == 0:
            return x
        angles = x.unsqueeze(-2) * self.frequencies.unsqueeze(-1)  # (..., L, d)
        weights = mask.weights(self.bands).to(x.device, x.dtype).unsqueeze(-1)  # (L, 1)
        features = torch.cat([torch.cos(angles) * weights, torch.sin(angles) * weights], dim=-1)  # (..., L, 2d)
        return torch.cat([x, features.flatten(-2)], dim=-1)
