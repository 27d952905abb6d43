"""The observation encoders of the diffusion baselines: Diffusion Policy's image encoder (a ResNet-18 with group
norm and a spatial soft-argmax, :class:`ResNetKeypointEncoder`) and DP3's point encoder (:class:`PointEncoder`),
and how their inputs are prepared (:func:`prepared_images`, :func:`random_crops`, :func:`surface_points`)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from nfmp.methods.cnmp.encoders import SpatialSoftArgmax


def _norm(channels: int) -> nn.GroupNorm:
    """Group norm of ``channels / 16`` groups: what Diffusion Policy puts in place of every batch norm of its
    ResNet (batch statistics and an exponential moving average of the weights do not mix)."""
    return nn.GroupNorm(channels // 16, channels)


class BasicBlock(nn.Module):
    """ResNet's two-convolution residual block (He et al. 2016), group-normed: ``(B, in, H, W) -> (B, out, H/s, W/s)``."""

    def __init__(self, fan_in: int, fan_out: int, stride: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(fan_in, fan_out, 3, stride, 1, bias=False), _norm(fan_out), nn.ReLU(inplace=True),
            nn.Conv2d(fan_out, fan_out, 3, 1, 1, bias=False), _norm(fan_out),
        )  # fmt: skip
        self.shortcut = (
            nn.Identity() if stride == 1 and fan_in == fan_out else nn.Sequential(nn.Conv2d(fan_in, fan_out, 1, stride, bias=False), _norm(fan_out))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.shortcut(x))


class ResNetKeypointEncoder(nn.Module):
    """Diffusion Policy's image encoder: images ``(B, 3, S, S)`` in [-1, 1] -> features ``(B, features)``.

    A ResNet-18 without its pooling and classifier (stem 7x7 / 2 and max-pool, four stages of two
    :class:`BasicBlock`, ``width``, 2x, 4x, 8x channels, the last three halving), trained from scratch; a 1x1
    convolution of its last map to ``keypoints`` maps, their :class:`SpatialSoftArgmax` (2 coordinates each) and a
    linear layer.
    """

    def __init__(self, width: int, keypoints: int, features: int) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Conv2d(3, width, 7, 2, 3, bias=False), _norm(width), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1)]
        fan_in = width
        for stage in range(4):
            fan_out = width * 2**stage
            layers += [BasicBlock(fan_in, fan_out, 1 if stage == 0 else 2), BasicBlock(fan_out, fan_out, 1)]
            fan_in = fan_out
        self.backbone = nn.Sequential(*layers)
        self.keypoints = nn.Conv2d(fan_in, keypoints, 1)
        self.pool = SpatialSoftArgmax()
        self.out = nn.Linear(2 * keypoints, features)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.out(self.pool(self.keypoints(self.backbone(images))))


class PointEncoder(nn.Module):
    """DP3's point encoder: points ``(B, P, 3)`` in [-1, 1] -> features ``(B, features)``.

    A per-point MLP 3-64-128-256 (linear, layer norm, ReLU), a max over the points and a linear projection with
    layer norm.
    """

    def __init__(self, features: int) -> None:
        super().__init__()
        widths = (3, 64, 128, 256)
        layers: list[nn.Module] = []
        for fan_in, fan_out in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(fan_in, fan_out), nn.LayerNorm(fan_out), nn.ReLU()]
        self.mlp = nn.Sequential(*layers)
        self.out = nn.Sequential(nn.Linear(widths[-1], features), nn.LayerNorm(features))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.out(self.mlp(points).max(dim=1).values)


def prepared_images(scenes: np.ndarray, size: int) -> torch.Tensor:
    """RGB scenes ``(N, H, W, 3)`` uint8 -> ``(N, 3, size, size)`` float32 in [-1, 1] (resized, antialiased)."""
    images = torch.from_numpy(np.ascontiguousarray(scenes)).permute(0, 3, 1, 2).float() / 255.0
    if images.shape[-2:] != (size, size):
        images = nn.functional.interpolate(images, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
    return images.clamp(0.0, 1.0) * 2.0 - 1.0


def random_crops(images: torch.Tensor, crop: int, generator: torch.Generator | None) -> torch.Tensor:
    """``(B, 3, S, S)`` -> ``(B, 3, crop, crop)``: an independent random crop of each image (``generator``), or the
    centre of every one (``None``: prediction)."""
    size = images.shape[-1]
    if generator is None:
        start = (size - crop) // 2
        return images[..., start : start + crop, start : start + crop]
    offsets = torch.randint(0, size - crop + 1, (len(images), 2), generator=generator).tolist()
    return torch.stack([image[:, y : y + crop, x : x + crop] for image, (y, x) in zip(images, offsets)])


def surface_points(points: np.ndarray, distances: np.ndarray, bounds: np.ndarray, count: int) -> torch.Tensor:
    """``count`` points of one surface scene ``(count, 3)`` float32 in [-1, 1] of its ``bounds (2, 3)``: the
    farthest-point sample (DP3's down-sampling) of the ``4 * count`` samples ``points (P, 3)`` nearest the surface
    (smallest ``|distances| (P,)``), from the nearest one; fewer samples are repeated."""
    nearest = np.argsort(np.abs(distances), kind="stable")[: 4 * count]
    candidates = torch.from_numpy(np.asarray(points, dtype=np.float64)[nearest])
    chosen = [0]
    gap = (candidates - candidates[0]).norm(dim=1)
    for _ in range(min(count, len(candidates)) - 1):
        chosen.append(int(gap.argmax()))
        gap = torch.minimum(gap, (candidates - candidates[chosen[-1]]).norm(dim=1))
    picked = candidates[torch.tensor(chosen)].repeat(-(-count // len(chosen)), 1)[:count]
    low, high = torch.from_numpy(bounds[0]), torch.from_numpy(bounds[1])
    return (2.0 * (picked - low) / (high - low) - 1.0).float()
