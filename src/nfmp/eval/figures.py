"""Figures a person would rather look at than read: image grids of scenes, trajectory plots."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

_BORDER = {"seen": (40, 170, 60), "unseen": (200, 40, 40)}


def image_grid(rows: list[list[np.ndarray]], pad: int = 2, background: int = 255) -> np.ndarray:
    """Tile ``(H, W, 3)`` uint8 images (all one size) into rows: returns one ``(H', W', 3)`` image."""
    height, width = rows[0][0].shape[:2]
    columns = max(len(r) for r in rows)
    canvas = np.full((len(rows) * (height + pad) + pad, columns * (width + pad) + pad, 3), background, np.uint8)
    for r, row in enumerate(rows):
        for c, image in enumerate(row):
            top, left = pad + r * (height + pad), pad + c * (width + pad)
            canvas[top : top + height, left : left + width] = image
    return canvas


def bordered(image: np.ndarray, kind: str, width: int = 2) -> np.ndarray:
    """``image`` with a coloured frame: green for scenes seen in training, red for unseen ones."""
    framed = image.copy()
    colour = _BORDER[kind]
    framed[:width], framed[-width:], framed[:, :width], framed[:, -width:] = colour, colour, colour, colour
    return framed


def save_png(image: np.ndarray, path: str | os.PathLike, scale: int = 1) -> Path:
    """Write a uint8 image as PNG, optionally enlarged ``scale`` times (nearest neighbour)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    picture = Image.fromarray(image)
    if scale > 1:
        picture = picture.resize((image.shape[1] * scale, image.shape[0] * scale), Image.NEAREST)
    picture.save(path)
    return path


def plot_trajectories(
    path: str | os.PathLike,
    times: np.ndarray,
    predicted: np.ndarray,
    expected: np.ndarray,
    joint_names: list[str],
    scene_names: list[str],
    unit: str,
) -> Path:
    """Predicted (dashed) against expert (solid) trajectories, one panel per joint: ``(S, T, n)`` arrays."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(joint_names)
    columns = min(n, 3)
    rows = int(np.ceil(n / columns))
    figure, axes = plt.subplots(rows, columns, figsize=(4 * columns, 2.8 * rows), squeeze=False)
    colours = plt.cm.tab10(np.arange(len(scene_names)) % 10)
    for j, name in enumerate(joint_names):
        axis = axes[j // columns][j % columns]
        for s, scene in enumerate(scene_names):
            axis.plot(times, expected[s, :, j], color=colours[s], lw=1.5, label=f"{scene} expert" if j == 0 else None)
            axis.plot(times, predicted[s, :, j], color=colours[s], lw=1.5, ls="--", label=f"{scene} predicted" if j == 0 else None)
        axis.set_title(name)
        axis.set_xlabel("normalised time")
        axis.set_ylabel(unit)
    for k in range(n, rows * columns):
        axes[k // columns][k % columns].axis("off")
    figure.legend(loc="lower center", ncol=min(4, 2 * len(scene_names)), fontsize=7)
    figure.tight_layout(rect=(0, 0.08, 1, 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
