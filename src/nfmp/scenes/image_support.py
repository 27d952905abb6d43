"""Which colours the training images showed at each pixel, and how much of a new image is new.

The reconstruction error of test-time optimisation cannot tell an object just outside the training range from an
unseen in-range scene when the training scenes are sparse: both are explained equally badly (BENCHMARKS.md,
"Out-of-distribution flag"). What the image shows where can. :class:`ImageSupport` remembers

- the **colour range** of every pixel: the least and the largest value of each colour channel any training image
  had there (for a fixed camera, the empty workspace where nothing was demonstrated to move, the objects' colours
  where they moved);
- the **reference**, the pixelwise median of the training images, and the **demonstrated region**, the convex hull
  in the image plane of every pixel where some training image differs from the reference (where the
  demonstrations moved things);
- the **least** share of pixels any training image differs from the reference by (every peg-in-hole scene shows a
  box);
- the **palette**, every colour any training image showed anywhere (in bins of :data:`PALETTE_STEP` levels per
  channel, widened by one bin). A pixel of a colour outside it is **foreign** (with its anti-aliased edge: the
  pixels next to it): an object of its own, such as a distractor. The novelty judges foreign objects by their size;
  the reconstruction error of :mod:`nfmp.ood` leaves their pixels out (:meth:`ImageSupport.foreign`), since no
  training scene can explain them and the motion does not depend on them;
- the **moved colours**, the palette of the changed pixels alone: what the demonstrations moved (and what moving
  it uncovered);
- the **ceiling** of every moved chromaticity (the colour without its brightness, in :data:`CHROMA_BINS` bins per
  axis, counted with its neighbours up to :data:`CHROMA_REACH` + 1 bins away): the largest share of the image any
  training image showed of it (both on flat pixels). A light from another direction shades a face brighter or darker but leaves its
  chromaticity, so the count of an object's colour stays where the demonstrations had it; more of it than any
  demonstration showed is more of a task's object (a wall longer than any demonstrated).

A pixel of a new image is **new** when one of its colours lies outside that pixel's range, widened by
:data:`LIGHT_SLACK` of its bounds (a face shaded by a light from another direction), by more than :data:`TOLERANCE`
of the full scale. Inside the demonstrated region only solid patches of new pixels count (those
left by a morphological opening with a square :data:`SOLID` of the image side wide): an object at a position
between two training positions paints thin strips of a colour its edges showed elsewhere (the top face of a wall of
intermediate height), which is interpolation, not novelty. A new image's **novelty**, a share of the image, is the
largest of

- its largest 8-connected patch of new pixels, where pixels of a moved colour count :data:`MOVED_WEIGHT` times: an
  object of the task past where any demonstration had it shows the task's own colours, a distractor (scored by
  its size, about 0.005 for a 3-5 cm cube, 0.007 at most) does not. The peg box a quarter of its range past the
  bounds scores 0.015 or more, wall 2's gap 0.027 or more, an in-range scene 0;
- how much less it differs from the reference than the least-changing training image: an object that left the
  image (or the scene) scores the share it covered;
- the **surplus**: how much more of one moved chromaticity (with its neighbours up to :data:`CHROMA_REACH` bins
  away) it shows than the ceiling, foreign pixels and edges (:func:`flat_pixels`: an edge pixel blends the colours
  of both sides) left out, counting :data:`SURPLUS_WEIGHT` times. One block of
  pick-place-wall's wall is 0.22 % of the image: a wall of 6 blocks (the demonstrations had 1 to 5) scores 0.0117,
  in-range scenes' novelty is 0.0029 at most (with 5 distractors), 0.0071 under the realistic perturbations of
  ``nfmp generate --perturb``, aligned (BENCHMARKS.md, "A camera's pixel integrates the light").

The training images are first aligned to their median (:mod:`nfmp.scenes.alignment`: a per-channel light gain and
a camera shift), so demonstrations under a changing light, from a camera that was bumped, give the support of one
camera under one light; a new image is judged aligned the same way where ``tto.align=reference`` asks. What the
alignment cannot undo (a light from another direction, a camera moved far) widens the colour ranges: the check is as
sharp as the demonstrations are controlled.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import Delaunay, QhullError

from nfmp.errors import CheckpointError, ConfigError
from nfmp.scenes.alignment import align_images, cleaned, self_aligned
from nfmp.scenes.base import SceneSupport

TOLERANCE = 0.1
"""A colour channel off a pixel's training range (or the reference) by more than this fraction of 255 is new."""
LIGHT_SLACK = 0.15
"""A pixel's training range is first widened by this share of its bounds (the least value times 0.85, the largest
times 1.15) before :data:`TOLERANCE` is added: a light from another direction (``--perturb light=0.3`` turns it by
up to 20 deg) shades each face by its own factor, which no global gain undoes, and a face turned towards it is up
to about 15 % brighter. Wall-avoidance under ``--perturb realistic``, aligned: 15 % of in-range scenes flagged
without it (wall 1's front face), 0 with it; BENCHMARKS.md, "A camera's pixel integrates the light"."""
SOLID = 7 / 128
"""Inside the demonstrated region, new pixels count only where a square of this fraction of the image's shorter side
(7 px at 128 px) fits in their patch; measured in BENCHMARKS.md, "Out-of-distribution flag"."""
MOVED_WEIGHT = 2.0
"""A new pixel of a colour the demonstrations moved counts this many times in its patch (BENCHMARKS.md,
"Out-of-distribution flag": it flags the peg box 7.5 cm nearer the robot than any demonstration, 0.0074-0.0078 of
the image alone, and leaves distractor cubes below 0.007)."""
PALETTE_STEP = 16
"""The palette's bins: colours are compared in steps of this many levels (of 255) per channel."""
IMAGE_ERROR_MARGIN = 4.0
"""The image modality's out-of-distribution bound: this x the largest leave-one-out reconstruction error (judged
without foreign pixels). Leaving one training image out keeps its siblings along the other parameters, so no
leave-one-out fit imitates the unseen walls of 2 and 4 blocks of pick-place-wall: they reach up to 2.8 times the
largest leave-one-out error (3.4 with 5 distractors), while its container a quarter of its range past the bounds
reaches 4.9 times it and more (BENCHMARKS.md, "Out-of-distribution flag"). On peg-in-hole and wall-avoidance
unseen scenes stay below 1.3 times it and objects past the range are flagged by their novelty."""
CHROMA_BINS = 32
"""Chromaticity bins per axis (red and green shares of the colour's sum) of the surplus."""
CHROMA_REACH = 1
"""A new image's chromaticity is counted with its neighbours this many bins away (a 3 x 3 window), the ceiling
with those one bin further (5 x 5): a face turned to another light, a texture re-sampled by a camera shift, moves
its chromaticity by a bin, which is not more of it (BENCHMARKS.md, "Out-of-distribution flag on every task")."""
CHROMA_DARK = 0.1
"""A pixel darker than this share of white (the sum of its channels) has no chromaticity the surplus counts."""
FLAT = 24 / 255
"""The surplus counts a pixel only where no colour channel of its 3 x 3 neighbourhood spans more than this (of the
full scale): an edge pixel averages the colours of both sides (a camera's pixel integrates the light that falls on
it, :data:`nfmp.sim.camera.DEFAULT_SUPERSAMPLING`), and JPEG and noise widen that seam, so a blend of a red box and
a brown table would otherwise count as more of a colour the box's edges showed. Image noise of 3 grey levels spans
about 15 in a neighbourhood."""
SURPLUS_WEIGHT = 6.0
"""The surplus counts this many times in the novelty: one wall block of pick-place-wall more than any demonstration
showed (0.22 % of the image, its flat pixels less) scores 0.0117, above the limit; in-range scenes score 0.0029 at
most (BENCHMARKS.md, "A camera's pixel integrates the light")."""
DEFAULT_NOVELTY_LIMIT = 0.01
"""A scene whose novelty exceeds this share of the image is out of distribution; measured in BENCHMARKS.md,
"Out-of-distribution flag" (two 3-5 cm distractor cubes stay below 0.007, an object outside its range is above 0.013)."""

_EIGHT_NEIGHBOURS = np.ones((3, 3), dtype=bool)
_BINS = 256 // PALETTE_STEP


class ImageSupport(SceneSupport):
    """The colours and the demonstrated region of a set of training images ``(N, H, W, 3)`` uint8 and the novelty
    of new ones, as a share of the image.

    Attributes:
        low, high: ``(H, W, 3)`` uint8, the least and the largest value of each channel in the training images.
        reference: ``(H, W, 3)`` uint8, the pixelwise median of the training images.
        region: ``(H, W)`` bool, the demonstrated region.
        least: the smallest share [0, 1] of pixels any training image differs from the reference by.
        palette: ``(B, B, B)`` bool, B = 256 / :data:`PALETTE_STEP`: the colour bins the training images showed
            (widened by one bin); ``None`` for a support calibrated before nfmp had one (no pixel is then foreign).
        moved: the same bins for the colours of the changed pixels alone; ``None`` likewise (every new pixel then
            counts once).
        ceiling: ``(C, C)`` float32, C = :data:`CHROMA_BINS`: the largest share of the image any training image
            showed of each chromaticity (with its neighbours up to :data:`CHROMA_REACH` + 1 bins away) where the
            changed pixels had it, 1 elsewhere; ``None`` for a support calibrated before nfmp had one (no surplus).
        limit: the largest novelty still in distribution.
    """

    def __init__(
        self,
        low: np.ndarray,
        high: np.ndarray,
        reference: np.ndarray,
        region: np.ndarray,
        least: float,
        palette: np.ndarray | None,
        moved: np.ndarray | None,
        ceiling: np.ndarray | None,
        limit: float = DEFAULT_NOVELTY_LIMIT,
    ) -> None:
        if not (math.isfinite(least) and 0 <= least <= 1):
            raise ConfigError(f"the least change of a demonstration must be a share in [0, 1], got {least!r}")
        if not (math.isfinite(limit) and 0 < limit <= 1):
            raise ConfigError(f"the novelty limit must be a share of the image in (0, 1], got {limit!r}")
        if reference.ndim != 3 or reference.shape[2] != 3 or region.shape != reference.shape[:2] or not low.shape == high.shape == reference.shape:
            raise ConfigError(f"low {low.shape}, high {high.shape}, reference {reference.shape} must be (H, W, 3) and region {region.shape} (H, W)")
        if (low > high).any():
            raise ConfigError("the colour range of a pixel has its least value above its largest")
        for name, bins in (("palette", palette), ("moved colours", moved)):
            if bins is not None and bins.shape != (_BINS,) * 3:
                raise ConfigError(f"the {name} must be ({_BINS}, {_BINS}, {_BINS}) colour bins, got {bins.shape}")
        if ceiling is not None and (ceiling.shape != (CHROMA_BINS, CHROMA_BINS) or not np.isfinite(ceiling).all() or (ceiling < 0).any() or (ceiling > 1).any()):
            raise ConfigError(f"the chromaticity ceiling must be ({CHROMA_BINS}, {CHROMA_BINS}) shares of the image in [0, 1], got shape {ceiling.shape}")
        self.ceiling = None if ceiling is None else ceiling.astype(np.float32)
        self.palette = None if palette is None else palette.astype(bool)
        self.moved = None if moved is None else moved.astype(bool)
        self.low, self.high, self.reference = low.astype(np.uint8), high.astype(np.uint8), reference.astype(np.uint8)
        self.region = region.astype(bool)
        self.least, self.limit = float(least), float(limit)

    @classmethod
    def fit(cls, images: np.ndarray, limit: float = DEFAULT_NOVELTY_LIMIT) -> ImageSupport | None:
        """The support of training ``images (N, H, W, 3)``, each first aligned to their median (light and camera
        shift, :func:`nfmp.scenes.alignment.self_aligned`; images of one camera under one light are left as they
        are); ``None`` when they never differ (nothing was demonstrated to move, so there is nothing to be new
        against)."""
        images = self_aligned(np.asarray(images))
        reference = np.round(np.median(images, axis=0)).astype(np.uint8)
        changed = changed_pixels(images, reference)
        if not changed.any():
            return None
        region = _filled_hull(changed.any(axis=0))
        palette, moved = _palette(images.reshape(-1, 3)), _palette(images[changed])
        least = float(changed.mean(axis=(1, 2)).min())
        return cls(images.min(axis=0), images.max(axis=0), reference, region, least, palette, moved, _ceiling(images, changed), limit)

    def foreign(self, observations: Any) -> np.ndarray | None:
        """``(M, H * W)`` bool for M images ``(M, H, W, 3)`` uint8: pixels of a colour outside the palette and their
        8 neighbours, row-major (the order of the image's samples); ``None`` without a palette."""
        if self.palette is None:
            return None
        images = np.asarray(observations)
        outside = ~_in(self.palette, images)
        grown = ndimage.binary_dilation(outside, structure=np.ones((1, 3, 3), dtype=bool))
        return grown.reshape(len(images), -1)

    def novelty(self, observations: Any) -> np.ndarray:
        """``(M,)`` for M images ``(M, H, W, 3)`` uint8, shares of the image: the largest of the largest 8-connected
        patch of new pixels (solid ones only inside the region; a pixel of a moved colour counting
        :data:`MOVED_WEIGHT` times), the shortfall of changed pixels below :attr:`least` and the surplus of a moved
        chromaticity over :attr:`ceiling` (:data:`SURPLUS_WEIGHT` times)."""
        colours = np.asarray(observations)
        weights = np.ones(colours.shape[:3]) if self.moved is None else np.where(_in(self.moved, colours), MOVED_WEIGHT, 1.0)
        images = colours.astype(np.int16)
        margin = TOLERANCE * 255
        low = self.low.astype(np.float64) * (1 - LIGHT_SLACK) - margin
        high = self.high.astype(np.float64) * (1 + LIGHT_SLACK) + margin
        new = ((images < low) | (images > high)).any(axis=-1)
        side = max(1, round(SOLID * min(self.region.shape)))
        solid = ndimage.binary_opening(new & self.region, structure=np.ones((1, side, side), dtype=bool))
        new = solid | (new & ~self.region)
        shortfall = np.maximum(self.least - changed_pixels(images, self.reference).mean(axis=(1, 2)), 0.0)
        patches = []
        for mask, weight in zip(new, weights):
            labels, count = ndimage.label(mask, structure=_EIGHT_NEIGHBOURS)
            patches.append(np.bincount(labels.ravel(), weights=weight.ravel())[1:].max() / mask.size if count else 0.0)
        return np.maximum.reduce([np.array(patches), shortfall, SURPLUS_WEIGHT * self.surplus(colours)])

    def surplus(self, observations: Any) -> np.ndarray:
        """``(M,)`` for M images ``(M, H, W, 3)`` uint8: the most by which the share of the image of one moved
        chromaticity (with its neighbours) exceeds :attr:`ceiling`, counted on the flat pixels (:data:`FLAT`),
        foreign ones (:meth:`foreign`) left out; 0 without a ceiling."""
        images = np.asarray(observations)
        if self.ceiling is None:
            return np.zeros(len(images))
        keep, foreign = flat_pixels(images), self.foreign(images)
        if foreign is not None:
            keep &= ~foreign.reshape(images.shape[:3])
        return np.maximum(_chromaticity_shares(images, CHROMA_REACH, keep) - self.ceiling, 0.0).max(axis=(1, 2))

    def align(self, observations: Any) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """M images ``(H, W, 3)`` uint8 aligned to :attr:`reference` on the pixels outside :attr:`region`
        (:func:`nfmp.scenes.alignment.align_images`), with the pixels that are off the reference by more than
        :data:`TOLERANCE` and no part of the task put back as the reference shows them
        (:func:`~nfmp.scenes.alignment.cleaned`): for the verdict, those of a colour no demonstration moved
        (:attr:`moved`: clutter; an object of the task past its range keeps its colours and is judged); for the
        optimisation, also every one outside the region."""
        static = ~self.region
        aligned = align_images(np.stack(observations), self.reference, static)[0]
        if self.moved is None:
            return list(aligned), list(cleaned(aligned, self.reference, static, TOLERANCE))
        foreign = ~_in(self.moved, aligned)
        return list(cleaned(aligned, self.reference, foreign, TOLERANCE)), list(cleaned(aligned, self.reference, static[None] | foreign, TOLERANCE))

    def to_state(self, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
        arrays = {"low": self.low, "high": self.high, "reference": self.reference, "region": self.region.astype(np.uint8)}
        if self.palette is not None:
            arrays["palette"] = self.palette.astype(np.uint8)
        if self.moved is not None:
            arrays["moved"] = self.moved.astype(np.uint8)
        if self.ceiling is not None:
            arrays["ceiling"] = self.ceiling
        tensors = {f"{prefix}{name}": torch.from_numpy(array.copy()) for name, array in arrays.items()}
        meta = {"least": self.least, "limit": self.limit, "tolerance": TOLERANCE, "solid": SOLID, "palette_step": PALETTE_STEP}
        meta |= {"moved_weight": MOVED_WEIGHT, "chroma_bins": CHROMA_BINS, "chroma_reach": CHROMA_REACH, "chroma_dark": CHROMA_DARK, "surplus_weight": SURPLUS_WEIGHT, "flat": FLAT}
        return tensors, meta

    @classmethod
    def from_state(cls, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, where: str) -> ImageSupport:
        if "unit" in meta:
            raise CheckpointError(where, "its scene support is from an earlier version of nfmp; refit it with: nfmp calibrate RUN_DIR --data TRAIN_DIR")
        if f"{prefix}ceiling" in tensors and meta.get("flat") != FLAT:  # a ceiling counted on every pixel, edges included
            raise CheckpointError(where, "its scene support's ceiling is from an earlier version of nfmp; refit it with: nfmp calibrate RUN_DIR --data TRAIN_DIR")
        try:
            optional = [name for name in ("palette", "moved", "ceiling") if f"{prefix}{name}" in tensors]  # none before nfmp had them
            arrays = {name: tensors[f"{prefix}{name}"] for name in ("low", "high", "reference", "region", *optional)}
            wrong = {name: str(t.dtype) for name, t in arrays.items() if t.dtype != (torch.float32 if name == "ceiling" else torch.uint8)}
            if wrong:
                raise TypeError(f"its arrays must be uint8 (the ceiling float32), got {wrong}")
            checked = [("tolerance", TOLERANCE), ("solid", SOLID)]
            checked += [("palette_step", PALETTE_STEP)] if "palette" in arrays else []
            checked += [("moved_weight", MOVED_WEIGHT)] if "moved" in arrays else []
            checked += [("chroma_bins", CHROMA_BINS), ("chroma_reach", CHROMA_REACH), ("chroma_dark", CHROMA_DARK), ("surplus_weight", SURPLUS_WEIGHT)] if "ceiling" in arrays else []
            for name, value in checked:
                if float(meta[name]) != value:
                    raise ValueError(f"it was measured with {name} {meta[name]}, this version uses {value}")
            low, high, reference, region = (arrays[name].numpy() for name in ("low", "high", "reference", "region"))
            palette, moved = (arrays[name].numpy().astype(bool) if name in arrays else None for name in ("palette", "moved"))
            ceiling = arrays["ceiling"].numpy() if "ceiling" in arrays else None
            return cls(low, high, reference, region.astype(bool), float(meta["least"]), palette, moved, ceiling, float(meta["limit"]))
        except (KeyError, TypeError, ValueError, ConfigError) as err:
            raise CheckpointError(where, f"its scene support is malformed ({err})") from None


def _palette(colours: np.ndarray) -> np.ndarray:
    """``(B, B, B)`` bool: the bins of ``colours (P, 3)`` uint8, widened by one bin."""
    bins = np.zeros((_BINS,) * 3, dtype=bool)
    bins[tuple((np.asarray(colours).astype(np.intp) // PALETTE_STEP).T)] = True
    return ndimage.binary_dilation(bins, structure=np.ones((3, 3, 3), dtype=bool))


def _in(bins: np.ndarray, images: np.ndarray) -> np.ndarray:
    """``(...)`` bool: whether each colour of ``images (..., 3)`` uint8 falls in a bin of ``bins``."""
    return bins[tuple(np.moveaxis(np.asarray(images).astype(np.intp) // PALETTE_STEP, -1, 0))]


def _chromaticity_bins(images: np.ndarray) -> np.ndarray:
    """``(...)`` int: the chromaticity bin (red share x :data:`CHROMA_BINS` + green share) of each colour of ``images
    (..., 3)`` uint8, -1 for a colour darker than :data:`CHROMA_DARK`."""
    colours = np.asarray(images, dtype=np.float64)
    total = colours.sum(axis=-1)
    shares = colours[..., :2] / np.maximum(total, 1.0)[..., None]
    bins = np.minimum((shares * CHROMA_BINS).astype(np.intp), CHROMA_BINS - 1)
    return np.where(total < CHROMA_DARK * 3 * 255, -1, bins[..., 0] * CHROMA_BINS + bins[..., 1])


def _chromaticity_shares(images: np.ndarray, reach: int, keep: np.ndarray | None = None) -> np.ndarray:
    """``(M, C, C)``: for M images ``(M, H, W, 3)`` uint8, the share of each image's pixels (those of ``keep (M, H,
    W)`` where given) in each chromaticity bin or up to ``reach`` bins from it."""
    bins = _chromaticity_bins(images).reshape(len(images), -1)
    weights = np.ones(bins.shape) if keep is None else keep.reshape(len(images), -1).astype(np.float64)
    weights = np.where(bins >= 0, weights, 0.0)
    counts = np.stack([np.bincount(np.maximum(b, 0), weights=w, minlength=CHROMA_BINS**2) for b, w in zip(bins, weights)])
    window = 2 * reach + 1
    # a sum of whole counts (exact), not a mean times the window's size (which leaves round-off above a ceiling)
    summed = ndimage.correlate(counts.reshape(-1, CHROMA_BINS, CHROMA_BINS), np.ones((1, window, window)), mode="constant")
    return summed / bins.shape[1]


def _ceiling(images: np.ndarray, changed: np.ndarray) -> np.ndarray:
    """``(C, C)`` float32: the largest share of the image any of the training ``images (N, H, W, 3)`` showed of each
    chromaticity (:func:`_chromaticity_shares`, flat pixels alone) in the bins the flat ones of their ``changed (N,
    H, W)`` pixels showed (widened by one), 1 in every other bin."""
    flat = flat_pixels(images)
    moved = np.zeros(CHROMA_BINS**2, dtype=bool)
    bins = _chromaticity_bins(images[changed & flat])
    moved[bins[bins >= 0]] = True
    moved = ndimage.binary_dilation(moved.reshape(CHROMA_BINS, CHROMA_BINS), structure=np.ones((3, 3), dtype=bool))
    return np.where(moved, _chromaticity_shares(images, CHROMA_REACH + 1, flat).max(axis=0), 1.0).astype(np.float32)


def flat_pixels(images: np.ndarray) -> np.ndarray:
    """``(M, H, W)`` bool: the pixels of ``images (M, H, W, 3)`` uint8 whose 3 x 3 neighbourhood spans at most
    :data:`FLAT` in every colour channel (no edge runs through them)."""
    colours = np.asarray(images, dtype=np.int16)
    size = (1, 3, 3, 1)
    span = ndimage.maximum_filter(colours, size=size, mode="nearest") - ndimage.minimum_filter(colours, size=size, mode="nearest")
    return span.max(axis=-1) <= FLAT * 255


def changed_pixels(images: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``(N, H, W)`` bool: pixels of ``images (N, H, W, 3)`` with a colour off ``reference`` by more than the tolerance."""
    difference = np.abs(np.asarray(images, dtype=np.int16) - reference.astype(np.int16)).max(axis=-1)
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
