"""Where the training images differ from each other, and how much a new image changed anywhere else.

The reconstruction error of test-time optimisation cannot tell an object just outside the training range from an
unseen in-range scene when the training scenes are sparse: both are explained equally badly (BENCHMARKS.md,
"Out-of-distribution flag"). Where the change lies can. :class:`ImageSupport` remembers

- the **reference**: the pixelwise median of the training images (for a fixed camera, the empty workspace);
- the **demonstrated region**: the convex hull, in the image plane, of every pixel where some training image
  differs from the reference (where the demonstrations moved things);
- the **unit**: how much one demonstration changes, the median share of pixels a training image differs from the
  reference by (over the training images that differ at all);
- the **least** share any training image differs from the reference by (every peg-in-hole scene shows a box).

A new image's **novelty**, in units, is the larger of

- its largest connected patch of changed pixels outside the demonstrated region: an object about as large as the
  demonstrations' placed outside their region scores near 1, a small distractor a fraction, an in-range scene 0;
- how much less it changed than the least-changing training image: an object that left the image (or the scene)
  scores near 1, a scene with everything the demonstrations had 0.

A pixel has changed when one of its colours differs from the reference by more than :data:`TOLERANCE` of the full
scale. Where the training images vary everywhere (a moving camera, changing light) the region is the whole image
and novelty is always 0: the check is as sharp as the demonstrations are controlled.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import Delaunay, QhullError

from nfmp.errors import CheckpointError, ConfigError
from nfmp.scenes.base import SceneSupport

TOLERANCE = 0.1
"""A colour channel differing from the reference by more than this fraction of 255 counts as a change."""
DEFAULT_NOVELTY_LIMIT = 0.25
"""A scene whose novelty exceeds this (a quarter of a demonstration's change) is out of distribution; measured in
BENCHMARKS.md, "Out-of-distribution flag" (two 3-5 cm distractor cubes stay below, a peg box outside its range above)."""

_EIGHT_NEIGHBOURS = np.ones((3, 3), dtype=bool)


class ImageSupport(SceneSupport):
    """The demonstrated region of a set of training images ``(N, H, W, 3)`` uint8 and the novelty of new ones.

    Attributes:
        reference: ``(H, W, 3)`` uint8, the pixelwise median of the training images.
        region: ``(H, W)`` bool, the demonstrated region.
        unit: the median share of pixels (0-1] a training image that differs from the reference differs by.
        least: the smallest share [0, unit] of pixels any training image differs from the reference by.
        limit: the largest novelty still in distribution.
    """

    def __init__(self, reference: np.ndarray, region: np.ndarray, unit: float, least: float, limit: float = DEFAULT_NOVELTY_LIMIT) -> None:
        if not (math.isfinite(unit) and 0 < unit <= 1):
            raise ConfigError(f"a demonstration's change must be a share in (0, 1], got {unit!r}")
        if not (math.isfinite(least) and 0 <= least <= unit):
            raise ConfigError(f"the least change of a demonstration must be a share in [0, {unit}], got {least!r}")
        if not (math.isfinite(limit) and limit > 0):
            raise ConfigError(f"the novelty limit must be a positive number, got {limit!r}")
        if reference.ndim != 3 or reference.shape[2] != 3 or region.shape != reference.shape[:2]:
            raise ConfigError(f"reference {reference.shape} and region {region.shape} must be (H, W, 3) and (H, W)")
        self.reference, self.region = reference.astype(np.uint8), region.astype(bool)
        self.unit, self.least, self.limit = float(unit), float(least), float(limit)

    @classmethod
    def fit(cls, images: np.ndarray, limit: float = DEFAULT_NOVELTY_LIMIT) -> ImageSupport | None:
        """The support of training ``images (N, H, W, 3)``; ``None`` when they never differ (nothing was demonstrated
        to move, so there is no region to be outside of)."""
        reference = np.round(np.median(images, axis=0)).astype(np.uint8)
        changed = _changed(images, reference)
        shares = changed.mean(axis=(1, 2))
        if not shares.any():
            return None
        return cls(reference, _filled_hull(changed.any(axis=0)), float(np.median(shares[shares > 0])), float(shares.min()), limit)

    def novelty(self, observations: Any) -> np.ndarray:
        """``(M,)`` for M images ``(M, H, W, 3)`` uint8, as multiples of :attr:`unit`: the larger of the largest
        8-connected patch of changed pixels outside the region and the shortfall of changed pixels below
        :attr:`least`."""
        changed = _changed(np.asarray(observations), self.reference)
        shortfall = np.maximum(self.least - changed.mean(axis=(1, 2)), 0.0)
        outside = []
        for mask in changed & ~self.region:
            labels, count = ndimage.label(mask, structure=_EIGHT_NEIGHBOURS)
            outside.append(np.bincount(labels.ravel())[1:].max() / mask.size if count else 0.0)
        return np.maximum(np.array(outside), shortfall) / self.unit

    def to_state(self, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
        tensors = {f"{prefix}reference": torch.from_numpy(self.reference.copy()), f"{prefix}region": torch.from_numpy(self.region.astype(np.uint8))}
        return tensors, {"unit": self.unit, "least": self.least, "limit": self.limit, "tolerance": TOLERANCE}

    @classmethod
    def from_state(cls, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, where: str) -> ImageSupport:
        try:
            reference, region = tensors[f"{prefix}reference"], tensors[f"{prefix}region"]
            if reference.dtype != torch.uint8 or region.dtype != torch.uint8:
                raise TypeError(f"reference and region must be uint8, got {reference.dtype} and {region.dtype}")
            if float(meta["tolerance"]) != TOLERANCE:
                raise ValueError(f"it was measured with a colour tolerance of {meta['tolerance']}, this version uses {TOLERANCE}")
            return cls(reference.numpy(), region.numpy().astype(bool), float(meta["unit"]), float(meta["least"]), float(meta["limit"]))
        except (KeyError, TypeError, ValueError, ConfigError) as err:
            raise CheckpointError(where, f"its scene support is malformed ({err})") from None


def _changed(images: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``(N, H, W)`` bool: pixels of ``images (N, H, W, 3)`` with a colour off ``reference`` by more than the tolerance."""
    difference = np.abs(images.astype(np.int16) - reference.astype(np.int16)).max(axis=-1)
    return difference > TOLERANCE * 255


def _filled_hull(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: every pixel inside the convex hull of the ``True`` pixels of ``mask``."""
    points = np.argwhere(mask)
    height, width = mask.shape
    pixels = np.stack(np.meshgrid(np.arange(height), np.arange(width), indexing="ij"), axis=-1).reshape(-1, 2)
    try:
        inside = Delaunay(points).find_simplex(pixels) >= 0
    except QhullError:  # fewer than three points, or all on one line: their bounding box is their hull
        low, high = points.min(axis=0), points.max(axis=0)
        inside = ((pixels >= low) & (pixels <= high)).all(axis=1)
    return inside.reshape(height, width) | mask
