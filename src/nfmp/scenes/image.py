"""RGB image scenes: pixel coordinates -> colour."""

from __future__ import annotations

import numpy as np
import torch

from nfmp.errors import DatasetError
from nfmp.scenes.base import SceneBank, SceneModality


def pixel_grid(height: int, width: int) -> torch.Tensor:
    """Pixel-centre coordinates ``(H * W, 2)`` as (row, column), each normalised to (-0.5, 0.5), row-major."""
    rows = (torch.arange(height, dtype=torch.float32) + 0.5) / height - 0.5
    cols = (torch.arange(width, dtype=torch.float32) + 0.5) / width - 0.5
    grid = torch.stack(torch.meshgrid(rows, cols, indexing="ij"), dim=-1)
    return grid.reshape(-1, 2)


def image_to_values(images: np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 -> ``(N, H * W, 3)`` float32 colours in [-0.5, 0.5]."""
    values = torch.from_numpy(np.ascontiguousarray(images)).float() / 255.0 - 0.5
    return values.reshape(images.shape[0], -1, 3)


def values_to_image(values: torch.Tensor, height: int, width: int) -> np.ndarray:
    """``(N, H * W, 3)`` colours in [-0.5, 0.5] -> ``(N, H, W, 3)`` uint8 (clipped)."""
    pixels = ((values.detach().float().cpu() + 0.5).clamp(0.0, 1.0) * 255.0).round().to(torch.uint8)
    return pixels.reshape(values.shape[0], height, width, 3).numpy()


class RGBImageModality(SceneModality):
    """Scenes are ``(H, W, 3)`` uint8 images; the field maps a pixel's (row, col) to its RGB colour."""

    name = "rgb"
    coord_dim = 2
    value_dim = 3

    def bank(self, scenes: np.ndarray) -> SceneBank:
        if scenes.ndim != 4 or scenes.shape[-1] != 3 or scenes.dtype != np.uint8:
            raise ValueError(f"expected (N, H, W, 3) uint8 images, got {scenes.shape} {scenes.dtype}")
        return SceneBank(pixel_grid(scenes.shape[1], scenes.shape[2]), image_to_values(scenes))

    def loss(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return ((predicted - target) ** 2).mean(dim=(1, 2))

    def render_coords(self, shape: tuple[int, ...]) -> torch.Tensor:
        return pixel_grid(shape[0], shape[1])

    def values_to_scene(self, values: torch.Tensor, shape: tuple[int, ...]) -> np.ndarray:
        return values_to_image(values, shape[0], shape[1])

    def check_compatible(self, scenes: np.ndarray, reference_shape: tuple[int, ...], where: str) -> None:
        if scenes.ndim != 4 or scenes.shape[-1] != 3:
            raise DatasetError(where, f"expected RGB images, got an array of shape {scenes.shape[1:]}")
        if tuple(scenes.shape[1:]) != tuple(reference_shape):
            raise DatasetError(
                where,
                f"image is {scenes.shape[2]}x{scenes.shape[1]} pixels but the model was trained on "
                f"{reference_shape[1]}x{reference_shape[0]}; render or resize the scene to the training size",
            )

