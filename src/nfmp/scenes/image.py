"""RGB image scenes (modality ``rgb``): a pixel's (row, column) -> its colour."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.nn import functional

from nfmp.codecs import ImageCodec
from nfmp.scenes.base import FieldEvaluator, GridBank, SceneModality
from nfmp.scenes.centroid import CentroidReading
from nfmp.scenes.image_support import DEFAULT_NOVELTY_LIMIT, IMAGE_ERROR_MARGIN, ImageSupport

_RENDER_CHUNK = 16384


def pixel_grid(height: int, width: int) -> torch.Tensor:
    """Pixel-centre coordinates ``(H * W, 2)`` as (row, column), each normalised to (-0.5, 0.5), row-major."""
    rows = (torch.arange(height, dtype=torch.float32) + 0.5) / height - 0.5
    cols = (torch.arange(width, dtype=torch.float32) + 0.5) / width - 0.5
    grid = torch.stack(torch.meshgrid(rows, cols, indexing="ij"), dim=-1)
    return grid.reshape(-1, 2)


def gaussian_blur(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """``(M, C, H, W)`` images blurred by a separable Gaussian of standard deviation ``sigma`` pixels (edges
    replicated, kernel cut at 3 sigma): same shape."""
    radius = max(1, int(np.ceil(3.0 * sigma)))
    offsets = torch.arange(-radius, radius + 1, dtype=images.dtype, device=images.device)
    kernel = torch.exp(-0.5 * (offsets / sigma) ** 2)
    kernel = kernel / kernel.sum()
    channels = images.shape[1]
    rows = functional.pad(images, (radius, radius, 0, 0), mode="replicate")
    rows = functional.conv2d(rows, kernel.view(1, 1, 1, -1).expand(channels, 1, 1, -1), groups=channels)
    columns = functional.pad(rows, (0, 0, radius, radius), mode="replicate")
    return functional.conv2d(columns, kernel.view(1, 1, -1, 1).expand(channels, 1, -1, 1), groups=channels)


def image_to_values(images: np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 -> ``(N, H * W, 3)`` float32 colours in [-0.5, 0.5]."""
    values = torch.from_numpy(np.ascontiguousarray(images)).float() / 255.0 - 0.5
    return values.reshape(images.shape[0], -1, 3)


def values_to_image(values: torch.Tensor, height: int, width: int) -> np.ndarray:
    """``(N, H * W, 3)`` colours in [-0.5, 0.5] -> ``(N, H, W, 3)`` uint8 (clipped)."""
    pixels = ((values.detach().float().cpu() + 0.5).clamp(0.0, 1.0) * 255.0).round().to(torch.uint8)
    return pixels.reshape(values.shape[0], height, width, 3).numpy()


class RGBImageModality(ImageCodec, SceneModality):
    """Images (:class:`nfmp.codecs.ImageCodec`) as a field: a pixel's (row, column) -> its colour."""

    coord_dim = 2
    value_dim = 3
    blendable = True
    error_margin = IMAGE_ERROR_MARGIN

    def fit_support(self, observations: Sequence[np.ndarray], limit: float | None = None) -> ImageSupport | None:
        """The colour range and demonstrated region of the training images (:class:`nfmp.scenes.image_support.ImageSupport`)."""
        return ImageSupport.fit(self.stack(observations), DEFAULT_NOVELTY_LIMIT if limit is None else limit)

    def fit_centroid_reading(self, observations: Sequence[np.ndarray]) -> CentroidReading | None:
        """The reference and centroids of the training images (:class:`nfmp.scenes.centroid.CentroidReading`)."""
        return CentroidReading.fit(self.stack(observations))

    def restore_support(self, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, where: str) -> ImageSupport:
        return ImageSupport.from_state(tensors, meta, prefix, where)

    def bank(self, observations: Sequence[np.ndarray]) -> GridBank:
        images = self.stack(observations)
        return GridBank(pixel_grid(images.shape[1], images.shape[2]), image_to_values(images))

    def loss(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Mean squared colour error per scene (colours in [-0.5, 0.5])."""
        return ((predicted - target) ** 2).mean(dim=(1, 2))

    def blend_features(self, values: torch.Tensor, signature: list, blur: float) -> torch.Tensor:
        """Colours ``(M, H * W, 3)`` blurred by ``blur`` times the image's larger side, then kept every
        ``max(1, sigma // 2)`` pixels (the blurred image varies slowly; this keeps the least squares small):
        ``(M, F)``."""
        height, width = int(signature[0]), int(signature[1])
        sigma = blur * max(height, width)
        stride = max(1, int(sigma // 2))
        images = values.reshape(len(values), height, width, 3).permute(0, 3, 1, 2)
        return gaussian_blur(images, sigma)[:, :, ::stride, ::stride].reshape(len(values), -1)

    def export(self, field: FieldEvaluator, signature: list) -> list[np.ndarray]:
        """Images of ``signature``'s size ``[H, W, 3]`` rendered from the field, one per embedding."""
        height, width = int(signature[0]), int(signature[1])
        coords = pixel_grid(height, width)
        values = torch.cat([field(coords[start : start + _RENDER_CHUNK]) for start in range(0, len(coords), _RENDER_CHUNK)], dim=1)
        return list(values_to_image(values, height, width))
