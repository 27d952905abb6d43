"""Hypernetworks: an embedding ``z`` -> every weight and bias of a target MLP.

The generated parameters are ``base + head(z)``: the output layer's bias holds an ordinary initialisation of the
target MLP (the "base" network) and its weights start small, so at initialisation every instance gets a
well-scaled network and ``z`` modulates it. With ``zero_output=True`` the base and the generating weights of the
target's last layer start at zero, so the target outputs exactly zero for every ``z`` until trained (used for
deformation fields).

Two forms:
- ``fused``: one trunk MLP and one linear output layer producing all target parameters at once;
- ``per-tensor``: one small MLP per generated tensor, as in the authors' code (SIREN/DIF-Net style).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from nfmp.fields.config import HYPER_FORMS
from nfmp.fields.mlp import LayerParams, MLPShape, default_layer_init

_HEAD_WEIGHT_SCALE = 1e-2


class _GeneratorMLP(nn.Module):
    """``z (B, k) -> (B, out)``: ReLU trunk, linear output whose bias is ``base`` and weights start small."""

    def __init__(self, embedding_dim: int, hidden_width: int, hidden_layers: int, base: torch.Tensor, frozen_rows: torch.Tensor) -> None:
        super().__init__()
        trunk = []
        fan_in = embedding_dim
        for _ in range(hidden_layers):
            layer = nn.Linear(fan_in, hidden_width)  # default init: non-zero biases keep z = 0 off ReLU's kink
            nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")
            trunk += [layer, nn.ReLU()]
            fan_in = hidden_width
        self.trunk = nn.Sequential(*trunk)
        self.output = nn.Linear(fan_in, base.numel())
        with torch.no_grad():
            self.output.weight.normal_(0.0, _HEAD_WEIGHT_SCALE * math.sqrt(2.0 / fan_in))
            self.output.weight[frozen_rows] = 0.0
            self.output.bias.copy_(base)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.output(self.trunk(z))


class HyperNetwork(nn.Module):
    """Maps embeddings ``z (B, k)`` to per-instance parameters of an MLP of shape ``target``.

    Returns :data:`~nfmp.fields.mlp.LayerParams`: for each layer ``W (B, in, out)`` and ``b (B, out)``,
    ready for :func:`~nfmp.fields.mlp.batched_mlp`.
    """

    def __init__(
        self,
        embedding_dim: int,
        target: MLPShape,
        hidden_width: int,
        hidden_layers: int,
        form: str = "fused",
        zero_output: bool = False,
    ) -> None:
        super().__init__()
        if form not in HYPER_FORMS:
            raise ValueError(f"unknown hypernetwork form {form!r}; choose one of {', '.join(HYPER_FORMS)}")
        self.target = target
        self.form = form
        self._tensor_shapes: list[tuple[int, ...]] = []
        bases: list[torch.Tensor] = []
        zero_flags: list[bool] = []
        last_layer = len(target.layer_sizes()) - 1
        for index, (fan_in, fan_out) in enumerate(target.layer_sizes()):
            weight, bias = default_layer_init(fan_in, fan_out)
            is_zero = zero_output and index == last_layer
            for tensor in (weight, bias):
                self._tensor_shapes.append(tuple(tensor.shape))
                bases.append(torch.zeros_like(tensor) if is_zero else tensor)
                zero_flags.append(is_zero)

        def make(base_list: list[torch.Tensor], flags: list[bool]) -> _GeneratorMLP:
            base = torch.cat([b.flatten() for b in base_list])
            frozen = torch.cat([torch.full((b.numel(),), f) for b, f in zip(base_list, flags)])
            return _GeneratorMLP(embedding_dim, hidden_width, hidden_layers, base, frozen)

        if form == "fused":
            self.generators = nn.ModuleList([make(bases, zero_flags)])
        else:
            self.generators = nn.ModuleList([make([b], [f]) for b, f in zip(bases, zero_flags)])

    def forward(self, z: torch.Tensor) -> LayerParams:
        """``z (B, k)`` -> ``[(W (B, in, out), b (B, out)), ...]`` for every target layer."""
        outputs = [generator(z) for generator in self.generators]
        flat = outputs[0] if len(outputs) == 1 else torch.cat(outputs, dim=1)
        sizes = [math.prod(shape) for shape in self._tensor_shapes]
        tensors = [
            chunk.reshape(z.shape[0], *shape) for chunk, shape in zip(torch.split(flat, sizes, dim=1), self._tensor_shapes)
        ]
        return list(zip(tensors[0::2], tensors[1::2]))
