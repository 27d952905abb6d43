"""Images from a camera that moved a little, under another light, brought back to the training camera's view.

A real camera is bumped by a few millimetres and its light changes over a day (``nfmp generate --perturb``): the
image shifts by a pixel or two and every colour is brighter or dimmer, warmer or colder. Test-time optimisation
reads the scene by comparing the image with the training scenes, so both read as a change of the scene, and the
novelty check (:mod:`nfmp.scenes.image_support`) sees every pixel as new. :func:`align_images` undoes both
against the training images' reference (their pixelwise median, :attr:`ImageSupport.reference`), looking only at
the pixels where no demonstration moved anything (outside :attr:`ImageSupport.region`: the table, the robot, the
floor), which are the same in every scene:

1. **light**: a gain per colour channel, the median ratio of the image to the reference there (a light's
   intensity and colour temperature scale every channel of every surface alike);
2. **camera**: the shift (sub-pixel, up to :data:`MAX_SHIFT` of the image side) that best matches the gain-corrected
   image to the reference there (least truncated squares, on the pixels within a shift of an edge of the
   reference: elsewhere a shift changes nothing), undone by bilinear interpolation.

The training images are aligned to their own median before their support is fitted (:func:`self_aligned`, in
:meth:`ImageSupport.fit`), so the reference and the pixels no demonstration changed hold for demonstrations
recorded under varying light and a camera that moved too. ``tto.align=reference`` aligns every scene before
test-time optimisation (:func:`nfmp.predict.predict`), which also sees the static pixels that are off the reference
replaced by it (:func:`cleaned`: clutter); the out-of-distribution verdict judges the aligned scene as it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import ndimage

from nfmp.errors import ConfigError

MAX_SHIFT = 5 / 128
"""The largest shift searched, a share of the image's larger side (5 px at 128: a 0.5 deg turn of the scene camera
moves the image by about 2 px, twice that by 4)."""
TRUNCATION = 40 / 255
"""Colour differences beyond this (of the full scale) count as this much in the shift's least squares: an object
on the table the training scenes did not have (clutter) must not pull the image towards itself."""
EDGE = 8 / 255
"""A colour step (of the full scale) between neighbouring reference pixels that makes an edge the shift is judged on."""
STILL_GAIN = 0.005
STILL_SHIFT = 0.2
"""Gains within this of 1 and shifts (px) below this are measurement noise: left at 1 and 0, so an image from the
training camera under the training light is left exactly as it is."""
REFINEMENTS = 5
"""Gauss-Newton steps that refine the whole-pixel shift to a sub-pixel one (they converge in two or three)."""
DARK = 16
"""Reference pixels darker than this (of 255) in a channel do not vote on that channel's gain (their ratio is noise)."""


def align_images(images: np.ndarray, reference: np.ndarray, static: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Align M ``images (M, H, W, 3)`` uint8 to ``reference (H, W, 3)`` uint8 on the ``static (H, W)`` bool pixels.

    Returns the aligned images ``(M, H, W, 3)`` uint8, the per-channel gains ``(M, 3)`` that were divided out and the
    shifts ``(M, 2)`` (rows, columns; pixels) that were undone."""
    images, reference, static = np.asarray(images), np.asarray(reference), np.asarray(static, dtype=bool)
    if images.ndim != 4 or images.shape[1:] != reference.shape or reference.shape[:2] != static.shape or reference.shape[2] != 3:
        raise ConfigError(f"images {images.shape}, reference {reference.shape} and static pixels {static.shape} must be (M, H, W, 3), (H, W, 3) and (H, W)")
    if static.sum() < 16:
        raise ConfigError("fewer than 16 pixels stayed the same in every training scene: there is nothing to align the scenes to")
    target = reference.astype(np.float64) / 255.0
    radius = max(1, round(MAX_SHIFT * max(static.shape)))
    near_edges = static & ndimage.binary_dilation(_edges(target), iterations=radius)
    compared = near_edges if near_edges.sum() >= 16 else static
    aligned, gains, shifts = [], [], []
    for original, image in zip(images, images.astype(np.float64) / 255.0):
        gain = _gains(image, target, static)
        gain[np.abs(gain - 1) < STILL_GAIN] = 1.0
        corrected = image / gain
        shift = _shift(corrected, target, compared, radius)
        shift[np.abs(shift) < STILL_SHIFT] = 0.0
        if (gain == 1).all() and (shift == 0).all():
            aligned.append(original)  # the training camera's view already: left exactly as it is
        else:
            moved = ndimage.shift(corrected, (-shift[0], -shift[1], 0.0), order=1, mode="nearest") if shift.any() else corrected
            aligned.append(np.clip(np.rint(moved * 255.0), 0, 255).astype(np.uint8))
        gains.append(gain)
        shifts.append(shift)
    return np.stack(aligned), np.stack(gains), np.stack(shifts)


def as_trained(scenes: Sequence[Any], modality: str, align: str) -> list[Any]:
    """The training ``scenes`` as a run with ``tto.align`` = ``align`` learns and calibrates them: ``reference``
    :func:`self_aligned` (RGB images only), ``none`` as they are."""
    if align == "none":
        return list(scenes)
    if modality != "rgb":
        raise ConfigError(f"tto.align={align} aligns RGB images to their training reference; this run has {modality} scenes")
    return list(self_aligned(np.stack(scenes)))


def self_aligned(images: np.ndarray) -> np.ndarray:
    """N training ``images (N, H, W, 3)`` uint8 aligned to their own pixelwise median on every pixel (the objects
    the demonstrations moved cover a minority of them, and the truncated least squares leave them out), so that a
    demonstration recorded under another light or from a camera that moved looks like the others."""
    if len(images) < 2:
        return np.asarray(images)
    reference = np.round(np.median(images, axis=0)).astype(np.uint8)
    return align_images(images, reference, np.ones(reference.shape[:2], bool))[0]


def cleaned(images: np.ndarray, reference: np.ndarray, alien: np.ndarray, tolerance: float) -> np.ndarray:
    """``images (M, H, W, 3)`` uint8 (aligned) with every ``alien`` pixel (``(H, W)`` or ``(M, H, W)`` bool: where
    what differs from the reference is no part of the task, e.g. where no demonstration changed anything) whose
    colour is off ``reference`` by more than ``tolerance`` (of 255), and its alien neighbours, replaced by the
    reference's, so that clutter on the table does not steer the scene's reading."""
    alien = np.broadcast_to(alien, np.shape(images)[:3])
    off = (np.abs(np.asarray(images, dtype=np.int16) - reference.astype(np.int16)).max(axis=-1) > tolerance * 255) & alien
    off = ndimage.binary_dilation(off, structure=np.ones((1, 3, 3), bool)) & alien
    return np.where(off[..., None], reference[None], images).astype(np.uint8)


def _edges(image: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: pixels of ``image (H, W, 3)`` (colours in [0, 1]) where some channel changes by more than
    :data:`EDGE` to a neighbour; only there (and a shift's reach around them) does a shift change what is seen."""
    rows = np.abs(np.diff(image, axis=0, append=image[-1:])).max(axis=-1)
    columns = np.abs(np.diff(image, axis=1, append=image[:, -1:])).max(axis=-1)
    return np.maximum(rows, columns) > EDGE


def _gains(image: np.ndarray, target: np.ndarray, static: np.ndarray) -> np.ndarray:
    """``(3,)`` the median ratio of ``image`` to ``target`` per channel over the static, not dark pixels."""
    gains = np.ones(3)
    for channel in range(3):
        votes = static & (target[:, :, channel] > DARK / 255.0)
        if votes.sum() >= 16:
            gains[channel] = float(np.median(image[votes, channel] / target[votes, channel]))
    return np.clip(gains, 0.2, 5.0)


def _shift(image: np.ndarray, target: np.ndarray, compared: np.ndarray, radius: int) -> np.ndarray:
    """``(2,)`` the shift (rows, columns) of ``image`` against ``target`` within ``radius`` pixels on the ``compared``
    pixels: the best whole shift (truncated squares), refined by Gauss-Newton steps on the image gradient
    (Lucas-Kanade) over the pixels that differ by less than :data:`TRUNCATION`."""
    padded = np.pad(image, ((radius, radius), (radius, radius), (0, 0)), mode="edge")
    height, width = compared.shape
    costs = np.empty((2 * radius + 1, 2 * radius + 1))
    for i, dy in enumerate(range(-radius, radius + 1)):
        for j, dx in enumerate(range(-radius, radius + 1)):
            # the image content at (y + dy, x + dx) compared with the target's at (y, x)
            window = padded[radius + dy : radius + dy + height, radius + dx : radius + dx + width]
            costs[i, j] = np.minimum((window[compared] - target[compared]) ** 2, TRUNCATION**2).sum()
    offsets = np.arange(-radius, radius + 1)
    # ties (a direction along which nothing in view changes, e.g. a uniform table) go to the smallest shift
    distance = offsets[:, None] ** 2 + offsets[None, :] ** 2
    best = np.flatnonzero(costs.ravel() <= costs.min() * (1 + 1e-9) + 1e-12)
    i, j = np.unravel_index(best[np.argmin(distance.ravel()[best])], costs.shape)
    shift = np.array([i - radius, j - radius], dtype=np.float64)
    for _ in range(REFINEMENTS):
        warped = ndimage.shift(image, (-shift[0], -shift[1], 0.0), order=1, mode="nearest")
        residual = (warped - target)[compared]  # (P, 3)
        gradient = np.stack([np.gradient(warped, axis=0)[compared], np.gradient(warped, axis=1)[compared]], axis=-1)  # (P, 3, 2)
        kept = np.abs(residual) < TRUNCATION
        jacobian, residual = gradient[kept], residual[kept]
        normal = jacobian.T @ jacobian
        if len(residual) < 16 or np.linalg.cond(normal) > 1e8:
            break
        step = -np.linalg.solve(normal, jacobian.T @ residual)
        shift = np.clip(shift + step, -radius, radius)
        if np.abs(step).max() < 0.01:
            break
    return shift
