"""ReLU coordinate MLPs whose weights are either shared (ordinary parameters) or given per instance."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

LayerParams = list[tuple[torch.Tensor, torch.Tensor]]
"""Per-instance parameters of an MLP: for each layer ``(W (B, in, out), b (B, out))``."""


@dataclass(frozen=True)
class MLPShape:
    """Layer sizes of a ReLU MLP: ``in_dim -> hidden_width x hidden_layers -> out_dim``, linear output."""

    in_dim: int
    hidden_width: int
    hidden_layers: int
    out_dim: int

    def layer_sizes(self) -> list[tuple[int, int]]:
        """``(fan_in, fan_out)`` of each linear layer, input to output."""
        widths = [self.in_dim] + [self.hidden_width] * self.hidden_layers + [self.out_dim]
        return list(zip(widths[:-1], widths[1:]))

    @property
    def num_params(self) -> int:
        return sum(fan_in * fan_out + fan_out for fan_in, fan_out in self.layer_sizes())


def default_layer_init(fan_in: int, fan_out: int, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """He-normal weights ``(fan_in, fan_out)`` for ReLU layers and zero biases ``(fan_out,)``."""
    weight = torch.randn(fan_in, fan_out, generator=generator) * math.sqrt(2.0 / fan_in)
    return weight, torch.zeros(fan_out)


def batched_mlp(x: torch.Tensor, params: LayerParams) -> torch.Tensor:
    """Run a per-instance MLP: ``x (B, N, in)`` with ``params`` for B instances -> ``(B, N, out)``.

    One batched matrix product per layer; no Python loop over instances.
    """
    h = x
    last = len(params) - 1
    for index, (weight, bias) in enumerate(params):
        h = torch.baddbmm(bias.unsqueeze(1), h, weight)
        if index < last:
            h = torch.relu(h)
    return h


class SharedMLP(nn.Module):
    """An MLP with its own weights, applied to inputs of shape ``(..., in_dim)`` -> ``(..., out_dim)``."""

    def __init__(self, shape: MLPShape) -> None:
        super().__init__()
        self.shape = shape
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in shape.layer_sizes():
            weight, bias = default_layer_init(fan_in, fan_out)
            self.weights.append(nn.Parameter(weight))
            self.biases.append(nn.Parameter(bias))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        last = len(self.weights) - 1
        for index, (weight, bias) in enumerate(zip(self.weights, self.biases)):
            h = torch.addmm(bias, h.reshape(-1, h.shape[-1]), weight).reshape(*h.shape[:-1], weight.shape[1])
            if index < last:
                h = torch.relu(h)
        return h
