"""The CNMP network: a masked, mean-pooled observation encoder and a Gaussian decoder behind a conditioner."""

from __future__ import annotations

import torch
from torch import nn

from nfmp.fields.mlp import MLPShape, SharedMLP
from nfmp.methods.cnmp.config import CNMPConfig


class CNMP(nn.Module):
    """A conditional neural movement primitive over standardised trajectories.

    ``conditioner`` maps the raw conditioning of B demos ``(B, ...)`` to ``(B, cond_dim)`` (the identity for task
    parameters, :class:`ImageEncoder` for images).
    """

    def __init__(self, conditioner: nn.Module, cond_dim: int, num_joints: int, config: CNMPConfig) -> None:
        super().__init__()
        self.conditioner = conditioner
        self.encoder = SharedMLP(MLPShape(cond_dim + 1 + num_joints, config.width, config.encoder_layers - 1, config.width))
        query_dim = config.width + 1 + (cond_dim if config.condition_decoder else 0)
        self.decoder = SharedMLP(MLPShape(query_dim, config.width, config.decoder_hidden_layers, 2 * num_joints))
        self.min_std = config.min_std
        self.condition_decoder = config.condition_decoder

    def represent(self, code: torch.Tensor, obs_t: torch.Tensor, obs_q: torch.Tensor, obs_mask: torch.Tensor) -> torch.Tensor:
        """Masked mean of the encoded observations: ``code (B, cond_dim)`` (the conditioner's output),
        ``obs_t (B, O)``, ``obs_q (B, O, n)``, ``obs_mask (B, O)`` bool (at least one true per row) -> ``r (B, width)``."""
        tuples = torch.cat([code.unsqueeze(1).expand(-1, obs_t.shape[1], -1), obs_t.unsqueeze(-1), obs_q], dim=-1)
        weights = obs_mask.unsqueeze(-1).to(tuples.dtype)
        return (self.encoder(tuples) * weights).sum(1) / weights.sum(1)

    def decode(self, r: torch.Tensor, code: torch.Tensor, target_t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``r (B, width)``, ``code (B, cond_dim)`` (used with ``condition_decoder``), ``target_t (B, K)`` -> mean and
        std, each ``(B, K, n)``."""
        context = torch.cat([r, code], dim=-1) if self.condition_decoder else r
        queries = torch.cat([context.unsqueeze(1).expand(-1, target_t.shape[1], -1), target_t.unsqueeze(-1)], dim=-1)
        mean, raw_std = self.decoder(queries).chunk(2, dim=-1)
        return mean, nn.functional.softplus(raw_std) + self.min_std

    def forward(
        self, condition: torch.Tensor, obs_t: torch.Tensor, obs_q: torch.Tensor, obs_mask: torch.Tensor, target_t: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Encode ``condition (B, ...)`` with the conditioner, then :meth:`represent` and :meth:`decode`."""
        code = self.conditioner(condition)
        return self.decode(self.represent(code, obs_t, obs_q, obs_mask), code, target_t)
