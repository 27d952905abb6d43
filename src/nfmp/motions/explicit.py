"""Explicit motion field ``G_z(t) -> q``: normalised time to joint angles (or positions), any dimension."""

from __future__ import annotations

import torch
from torch import nn

from nfmp.config import FieldConfig, HyperConfig
from nfmp.fields import FourierEncoding, HyperNetwork, MLPShape, batched_mlp


class ExplicitMotionField(nn.Module):
    """A per-demo MLP on encoded time whose weights come from a hypernetwork of the embedding.

    Outputs are standardised values; ``mean`` and ``scale`` buffers (set from the training data) map them back
    to the dataset's units: ``q = mean + scale * output``.
    """

    def __init__(self, motion_dim: int, embedding_dim: int, field: FieldConfig, hyper: HyperConfig) -> None:
        super().__init__()
        self.encoding = FourierEncoding(1, field.bands)
        shape = MLPShape(self.encoding.out_dim, field.hidden_width, field.hidden_layers, motion_dim)
        self.hyper = HyperNetwork(embedding_dim, shape, hyper.hidden_width, hyper.hidden_layers, hyper.form)
        self.register_buffer("mean", torch.zeros(motion_dim))
        self.register_buffer("scale", torch.ones(motion_dim))

    def standardised(self, times: torch.Tensor, z: torch.Tensor, alpha: float | None) -> torch.Tensor:
        """Times ``(B, T)`` in [0, 1] and embeddings ``(B, k)`` -> standardised motion ``(B, T, n)``."""
        return batched_mlp(self.encoding((times - 0.5).unsqueeze(-1), alpha), self.hyper(z))

    def forward(self, times: torch.Tensor, z: torch.Tensor, alpha: float | None) -> torch.Tensor:
        """Times ``(B, T)`` in [0, 1] and embeddings ``(B, k)`` -> motion ``(B, T, n)`` in dataset units."""
        return self.mean + self.scale * self.standardised(times, z, alpha)

    def standardise(self, values: torch.Tensor) -> torch.Tensor:
        """Dataset units ``(..., n)`` -> standardised units."""
        return (values - self.mean) / self.scale
