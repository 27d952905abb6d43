"""The scene field ``F_z(x) = T(x + D_z(x))``: a template shared by all demos and a per-demo deformation."""

from __future__ import annotations

import torch
from torch import nn

from nfmp.config import FieldConfig, HyperConfig
from nfmp.fields import FourierEncoding, HyperNetwork, MLPShape, SharedMLP, batched_mlp


class SceneField(nn.Module):
    """Template field ``T`` (own weights) evaluated at coordinates moved by a deformation ``D_z``.

    ``D_z``'s weights come from a hypernetwork of the embedding ``z``; it outputs exactly zero at initialisation.
    """

    def __init__(
        self,
        coord_dim: int,
        value_dim: int,
        embedding_dim: int,
        template: FieldConfig,
        deformation: FieldConfig,
        hyper: HyperConfig,
    ) -> None:
        super().__init__()
        self.template_encoding = FourierEncoding(coord_dim, template.bands)
        self.template = SharedMLP(MLPShape(self.template_encoding.out_dim, template.hidden_width, template.hidden_layers, value_dim))
        self.deformation_encoding = FourierEncoding(coord_dim, deformation.bands)
        deformation_shape = MLPShape(self.deformation_encoding.out_dim, deformation.hidden_width, deformation.hidden_layers, coord_dim)
        self.deformation_hyper = HyperNetwork(
            embedding_dim, deformation_shape, hyper.hidden_width, hyper.hidden_layers, hyper.form, zero_output=True
        )

    def deformation(self, coords: torch.Tensor, z: torch.Tensor, alpha: float | None) -> torch.Tensor:
        """``D_z(x)``: coordinates ``(B, P, d)``, embeddings ``(B, k)`` -> offsets ``(B, P, d)``."""
        return batched_mlp(self.deformation_encoding(coords, alpha), self.deformation_hyper(z))

    def forward(self, coords: torch.Tensor, z: torch.Tensor, alpha: float | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Values ``(B, P, value_dim)`` and deformation offsets ``(B, P, d)`` at coordinates ``(B, P, d)``."""
        offsets = self.deformation(coords, z, alpha)
        values = self.template(self.template_encoding(coords + offsets, alpha))
        return values, offsets
