"""The denoiser of the diffusion baselines: Diffusion Policy's 1-D temporal convolutional U-Net, conditioned by FiLM
(:class:`ConditionalUNet1D`), behind an observation encoder (:class:`DiffusionPolicyNetwork`)."""

from __future__ import annotations

import math

import torch
from torch import nn

from nfmp.methods.diffusion.config import UNET_LEVELS, DiffusionPolicyConfig


def step_embedding(steps: torch.Tensor, size: int) -> torch.Tensor:
    """Sinusoidal embedding of diffusion steps ``(B,)`` -> ``(B, size)`` (sines then cosines, periods up to 10^4)."""
    frequencies = torch.exp(-math.log(10_000.0) * torch.arange(size // 2, device=steps.device) / (size // 2 - 1 if size > 2 else 1))
    angles = steps.float().unsqueeze(1) * frequencies
    return torch.cat([angles.sin(), angles.cos()], dim=1)


class ConvBlock(nn.Sequential):
    """Conv1d, group norm, Mish: ``(B, in, T) -> (B, out, T)``."""

    def __init__(self, fan_in: int, fan_out: int, kernel: int, groups: int) -> None:
        super().__init__(nn.Conv1d(fan_in, fan_out, kernel, padding=kernel // 2), nn.GroupNorm(groups, fan_out), nn.Mish())


class FiLMResidualBlock(nn.Module):
    """Two :class:`ConvBlock` with a residual connection; the conditioning ``(B, cond)`` scales and shifts the first
    block's output per channel (FiLM, Perez et al. 2018): ``(B, in, T), (B, cond) -> (B, out, T)``."""

    def __init__(self, fan_in: int, fan_out: int, cond: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.first = ConvBlock(fan_in, fan_out, kernel, groups)
        self.second = ConvBlock(fan_out, fan_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond, 2 * fan_out))
        self.residual = nn.Conv1d(fan_in, fan_out, 1) if fan_in != fan_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        return self.second(scale * self.first(x) + shift) + self.residual(x)


class ConditionalUNet1D(nn.Module):
    """Noise prediction ``(B, T, d)`` for noisy trajectories ``(B, T, d)`` at diffusion steps ``(B,)`` given a
    global conditioning ``(B, cond)``.

    :data:`UNET_LEVELS` levels of ``width * 2**level`` channels, two FiLM residual blocks each, the trajectory
    halved by a strided convolution between levels and doubled by a transposed one on the way up, with skip
    connections; two blocks at the bottom; a final ConvBlock and a 1x1 convolution back to ``d``. Every block sees
    the diffusion step's embedding (sinusoidal, then an MLP with Mish) concatenated with the conditioning.
    """

    def __init__(self, dims: int, cond: int, config: DiffusionPolicyConfig) -> None:
        super().__init__()
        kernel, groups, embedding = config.kernel_size, config.norm_groups, config.step_embedding
        widths = [config.unet_width * 2**level for level in range(UNET_LEVELS)]
        self.embedding = embedding
        self.step_mlp = nn.Sequential(nn.Linear(embedding, 4 * embedding), nn.Mish(), nn.Linear(4 * embedding, embedding))
        cond = cond + embedding

        def block(fan_in: int, fan_out: int) -> FiLMResidualBlock:
            return FiLMResidualBlock(fan_in, fan_out, cond, kernel, groups)

        self.down = nn.ModuleList()
        fan_in = dims
        for level, width in enumerate(widths):
            last = level == UNET_LEVELS - 1
            self.down.append(nn.ModuleList([block(fan_in, width), block(width, width), nn.Identity() if last else nn.Conv1d(width, width, 3, 2, 1)]))
            fan_in = width
        self.middle = nn.ModuleList([block(widths[-1], widths[-1]), block(widths[-1], widths[-1])])
        self.up = nn.ModuleList()
        for level in reversed(range(1, UNET_LEVELS)):
            width, narrower = widths[level], widths[level - 1]
            self.up.append(nn.ModuleList([block(2 * width, narrower), block(narrower, narrower), nn.ConvTranspose1d(narrower, narrower, 4, 2, 1)]))
        self.final = nn.Sequential(ConvBlock(widths[0], widths[0], kernel, groups), nn.Conv1d(widths[0], dims, 1))

    def forward(self, noisy: torch.Tensor, steps: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        cond = torch.cat([self.step_mlp(step_embedding(steps, self.embedding)), cond], dim=1)
        x = noisy.transpose(1, 2)
        skips = []
        for first, second, resample in self.down:
            x = second(first(x, cond), cond)
            skips.append(x)
            x = resample(x)
        for module in self.middle:
            x = module(x, cond)
        for first, second, resample in self.up:
            x = resample(second(first(torch.cat([x, skips.pop()], dim=1), cond), cond))
        return self.final(x).transpose(1, 2)


class DiffusionPolicyNetwork(nn.Module):
    """The observation encoder and the denoiser of one diffusion baseline.

    ``encoder`` maps a batch of scene inputs ``(B, ...)`` to ``(B, features)``; the denoiser's conditioning is those
    features and the normalised start configuration ``(B, d)``.
    """

    def __init__(self, encoder: nn.Module, features: int, dims: int, config: DiffusionPolicyConfig) -> None:
        super().__init__()
        self.encoder = encoder
        self.unet = ConditionalUNet1D(dims, features + dims, config)

    def condition(self, scenes: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
        """``(B, ...)`` scene inputs and ``(B, d)`` starts -> the global conditioning ``(B, features + d)``."""
        return torch.cat([self.encoder(scenes), start], dim=1)

    def forward(self, noisy: torch.Tensor, steps: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """The predicted noise ``(B, T, d)`` (:class:`ConditionalUNet1D`)."""
        return self.unet(noisy, steps, cond)
