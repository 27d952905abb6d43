"""The template + deformation field ``F_z(x) = T(x + D_z(x))`` over any input and output dimension.

One template ``T`` (own weights, many bands) is shared by every instance; each instance warps the input
coordinates by a deformation ``D_z`` (few bands) whose weights come from a hypernetwork of its embedding ``z``.
The same class serves images (2 -> 3), surfaces (3 -> 1) and a cost over (state, time) (n + 1 -> 1).
"""

from __future__ import annotations

import torch
from torch import nn

from nfmp.fields.config import FieldConfig, HyperConfig
from nfmp.fields.encoding import FourierEncoding
from nfmp.fields.hyper import HyperNetwork
from nfmp.fields.mlp import MLPShape, SharedMLP, batched_mlp
from nfmp.fields.schedule import ALL_BANDS, BandMask


class DeformedTemplateField(nn.Module):
    """``(coords (B, P, in_dim), z (B, k)) -> values (B, P, out_dim), offsets (B, P, in_dim)``.

    ``D_z`` outputs exactly zero at initialisation (its generated last layer starts at zero), so training starts
    from the template alone.
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        embedding_dim: int,
        template: FieldConfig,
        deformation: FieldConfig,
        hyper: HyperConfig,
    ) -> None:
        super().__init__()
        self.in_dim, self.out_dim = in_dim, out_dim
        self.template_encoding = FourierEncoding(in_dim, template.bands)
        self.template = SharedMLP(MLPShape(self.template_encoding.out_dim, template.hidden_width, template.hidden_layers, out_dim))
        self.deformation_encoding = FourierEncoding(in_dim, deformation.bands)
        deformation_shape = MLPShape(self.deformation_encoding.out_dim, deformation.hidden_width, deformation.hidden_layers, in_dim)
        self.deformation_hyper = HyperNetwork(
            embedding_dim, deformation_shape, hyper.hidden_width, hyper.hidden_layers, hyper.form, zero_output=True
        )

    @property
    def bands(self) -> int:
        """The most bands of its two parts (what the coarse-to-fine schedule has to open)."""
        return max(self.template_encoding.bands, self.deformation_encoding.bands)

    def deformation(self, coords: torch.Tensor, z: torch.Tensor, mask: BandMask = ALL_BANDS) -> torch.Tensor:
        """``D_z(x)``: coordinates ``(B, P, d)``, embeddings ``(B, k)`` -> offsets ``(B, P, d)``."""
        return batched_mlp(self.deformation_encoding(coords, mask), self.deformation_hyper(z))

    def forward(self, coords: torch.Tensor, z: torch.Tensor, mask: BandMask = ALL_BANDS) -> tuple[torch.Tensor, torch.Tensor]:
        """Values ``(B, P, out_dim)`` and deformation offsets ``(B, P, in_dim)`` at coordinates ``(B, P, in_dim)``."""
        offsets = self.deformation(coords, z, mask)
        values = self.template(self.template_encoding(coords + offsets, mask))
        return values, offsets
