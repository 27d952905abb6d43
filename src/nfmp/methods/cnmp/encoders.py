"""C-CNMP's scene-image encoders: the backbones of :data:`IMAGE_BACKBONES` behind :class:`ImageEncoder`, and the
normalisation of its input."""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn


class SpatialSoftArgmax(nn.Module):
    """Feature maps ``(B, K, H, W)`` -> ``(B, 2K)``: the expected x and then y position, in [-1, 1], of each map's
    softmax over its pixels (the keypoint layer of deep spatial autoencoders, Finn et al. 2016)."""

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = maps.shape
        weights = maps.flatten(2).softmax(-1).view(batch, channels, height, width)
        xs = torch.linspace(-1.0, 1.0, width, device=maps.device, dtype=maps.dtype)
        ys = torch.linspace(-1.0, 1.0, height, device=maps.device, dtype=maps.dtype)
        return torch.cat([(weights.sum(2) * xs).sum(-1), (weights.sum(3) * ys).sum(-1)], dim=-1)


def _dcgan_backbone() -> tuple[nn.Module, int]:
    """The NFMP paper's C-CNMP CNN: five 4x4 stride-2 convolutions (3-8-16-32-64-128 channels, no bias,
    LeakyReLU 0.2), adaptive average pooling to 4x4 and a 4x4 convolution to 128 features."""
    channels = (3, 8, 16, 32, 64, 128)
    layers: list[nn.Module] = []
    for fan_in, fan_out in zip(channels[:-1], channels[1:]):
        layers += [nn.Conv2d(fan_in, fan_out, 4, 2, 1, bias=False), nn.LeakyReLU(0.2)]
    layers += [nn.AdaptiveAvgPool2d(4), nn.Conv2d(channels[-1], 128, 4, 1, 0, bias=False), nn.Flatten()]
    return nn.Sequential(*layers), 128


def _spatial_softmax_backbone(keypoints: int = 16) -> tuple[nn.Module, int]:
    """Two stride-2 and two stride-1 convolutions (3-32-32-32-``keypoints`` channels, ReLU between) and a
    :class:`SpatialSoftArgmax`: ``2 * keypoints`` image coordinates, features that move smoothly with the objects."""
    layers = [
        nn.Conv2d(3, 32, 5, 2, 2), nn.ReLU(),
        nn.Conv2d(32, 32, 3, 2, 1), nn.ReLU(),
        nn.Conv2d(32, 32, 3, 1, 1), nn.ReLU(),
        nn.Conv2d(32, keypoints, 3, 1, 1),
        SpatialSoftArgmax(),
    ]  # fmt: skip
    return nn.Sequential(*layers), 2 * keypoints


IMAGE_BACKBONES: dict[str, Callable[[], tuple[nn.Module, int]]] = {
    "dcgan": _dcgan_backbone,
    "spatial-softmax": _spatial_softmax_backbone,
}


class ImageEncoder(nn.Module):
    """C-CNMP's scene CNN: ``(B, 3, H, W)`` in [0, 1] -> ``(B, out_dim)``.

    The input is first normalised with the buffers ``pixel_mean (3, H, W)`` and ``pixel_scale ()`` (kept in the
    checkpoint): ``(image - pixel_mean) / pixel_scale``; then the ``backbone`` of :data:`IMAGE_BACKBONES`. With
    ``dcgan`` at 128x128 pixels the pooling is the identity and this is the NFMP paper's network; any image of at
    least 32x32 pixels works.
    """

    min_size = 32

    def __init__(self, pixel_mean: torch.Tensor, pixel_scale: torch.Tensor, backbone: str = "dcgan") -> None:
        super().__init__()
        self.register_buffer("pixel_mean", pixel_mean.float().clone())
        self.register_buffer("pixel_scale", pixel_scale.float().clone().reshape(()))
        self.net, self.out_dim = IMAGE_BACKBONES[backbone]()

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net((images - self.pixel_mean) / self.pixel_scale)


def image_normalisation(images: torch.Tensor, mode: str) -> tuple[torch.Tensor, torch.Tensor]:
    """``pixel_mean (3, H, W)`` and ``pixel_scale ()`` for training images ``(N, 3, H, W)`` in [0, 1].

    ``mean-image``: the mean training image and the std of what is left, so the encoder sees only what differs
    between scenes (in the simulated tasks a box or walls a few percent of the pixels) at unit scale; ``none``:
    zero and one (the paper's raw [0, 1] input).
    """
    if mode == "none":
        return torch.zeros(images.shape[1:]), torch.ones(())
    mean = images.mean(0)
    return mean, (images - mean).std().clamp_min(1e-3)

