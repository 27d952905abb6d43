"""Reading where a scene's objects are from the centroid of its changed pixels: the ``centroid`` objective of
test-time optimisation (:mod:`nfmp.tto`).

A blend of training images cross-fades: no blend of two boxes draws the box between them, and the blend that
comes closest leans towards the nearest demonstration, 5-10 mm on peg-in-hole's 15-20 cm grid, more than its
7.5 mm clearance (BENCHMARKS.md, "Reading the scene by its centroid"). The centroid of the pixels where an image
differs from the training **reference** (the pixelwise median of the training images, so that the parts no
demonstration moved cancel) moves with the object that moved, linearly for one that translates. The weights of a
scene are the convex combination of the training scenes whose centroids average to its centroid and are the
nearest to it (the least weighted squared distance, a linear programme): the corners of the triangle of training
centroids around it, which on a grid of demonstrations is the interpolation the task is linear in. A centroid
outside every such combination is first moved to the nearest point the training centroids' convex hull holds.

A scene that matches the reference everywhere has no centroid, nor one whose changed pixels are not one patch of a
size the training scenes' patches had (within :data:`AREA_SLACK` times: a distractor beside the box, a camera that
moved, light that changed the whole image); :mod:`nfmp.tto` reads those by the blend instead. Specks beside the
patch (together under :data:`SPECKS` of the smallest training patch: what an aligned image of a clutter object or
of sensor noise leaves) are left out of the centroid and do not count as patches.
Nor does the centroid tell the arrangement of several objects that moved (two moving apart, a wall growing while
another moves): ``tto.objective=auto`` takes it only where every training image changed in one patch
(:attr:`CentroidReading.one_object`, :func:`nfmp.auto.with_data_objective`).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import ndimage
from scipy.optimize import linprog, nnls

from nfmp.errors import CheckpointError, ConfigError
from nfmp.scenes.image_support import TOLERANCE, changed_pixels

HULL_SUM_WEIGHT = 100.0
"""Weight of the sum-to-one row when a centroid outside the training centroids' hull is moved to its nearest
point (non-negative least squares on centroids in [0, 1]): the weights then sum to 1 within about 1e-4."""
AREA_SLACK = 2.0
"""A scene's changed patch may be up to this many times smaller or larger than the training scenes' smallest and
largest ones (the peg box's grows by 1.4 times from the far to the near end of its range)."""
SPECKS = 0.25
"""Changed pixels outside a scene's largest patch are specks, left out of its centroid, while together they cover
less than this share of the smallest training patch (peg-in-hole under ``--perturb realistic``, aligned: 0.04-0.23
% of the image beside a 2.5-4.3 % box; BENCHMARKS.md, "Scenes as a real camera sees them")."""
HULL_SLACK = 0.1
"""Pixels by which the weights of a centroid outside the training centroids' hull may miss the hull's nearest point
(per axis). That point exactly is wrong where three training centroids lie on a nearly straight hull
edge (peg-in-hole's rows of training positions image to nearly straight lines): when the middle one lies a hair
inside the chord of the other two, a point on that chord is reached only from the chord's ends, 30 cm apart on the
table, whose average misses the box's depth by up to 12 mm (perspective is not linear along the chord). Allowed
to miss by 0.1 px, the nearest combination takes the middle one (largest error on peg-in-hole's unseen grids
5.9 mm, none past its 7.5 mm clearance; BENCHMARKS.md, "A camera's pixel integrates the light")."""
PREFIX = "reading."
"""Key prefix of the reading's arrays in a run's checkpoint."""


class CentroidReading:
    """The training reference and centroids of a set of training images, and the convex weights that reproduce a
    new image's centroid.

    Attributes:
        reference: ``(H, W, 3)`` uint8, the pixelwise median of the training images.
        centroids: ``(N, 2)`` float64, each training image's centroid of changed pixels as (row, column), each a
            share of the image's height or width in [0, 1].
        patches: ``(N,)`` int64, how many 8-connected patches each training image's changed pixels form.
        areas: ``(N,)`` float64, the share of each training image they cover.
    """

    def __init__(self, reference: np.ndarray, centroids: np.ndarray, patches: np.ndarray, areas: np.ndarray) -> None:
        reference, centroids, patches = np.asarray(reference), np.asarray(centroids, dtype=np.float64), np.asarray(patches, dtype=np.int64)
        areas = np.asarray(areas, dtype=np.float64)
        if reference.ndim != 3 or reference.shape[2] != 3 or reference.dtype != np.uint8:
            raise ConfigError(f"the reference must be an (H, W, 3) uint8 image, got {reference.shape} {reference.dtype}")
        if centroids.ndim != 2 or centroids.shape[1] != 2 or len(centroids) < 1 or not np.isfinite(centroids).all():
            raise ConfigError(f"the training centroids must be (N, 2) finite shares of the image, got {centroids.shape}")
        if patches.shape != (len(centroids),) or (patches < 1).any() or areas.shape != (len(centroids),) or not ((areas > 0) & (areas <= 1)).all():
            raise ConfigError(f"the patch counts and areas must be ({len(centroids)},) positive counts and shares, got {patches.shape} and {areas.shape}")
        self.reference, self.centroids, self.patches, self.areas = reference, centroids, patches, areas

    @property
    def one_object(self) -> bool:
        """Whether every training image changed in one patch: one object moved, which its centroid places."""
        return bool((self.patches == 1).all())

    @classmethod
    def fit(cls, images: np.ndarray) -> CentroidReading | None:
        """The reading of training ``images (N, H, W, 3)`` uint8; ``None`` when one of them matches the reference
        everywhere (it has no centroid, so no scene can be placed by it)."""
        images = np.asarray(images)
        reference = np.round(np.median(images, axis=0)).astype(np.uint8)
        changed = changed_pixels(images, reference)
        centroids = changed_centroids(changed)
        if np.isnan(centroids).any():
            return None
        return cls(reference, centroids, *patch_counts(changed))

    def scene_centroids(self, images: np.ndarray) -> np.ndarray:
        """``(M, 2)`` centroids of ``images (M, H, W, 3)`` uint8 of the training images' size, specks left out
        (:data:`SPECKS`); ``NaN`` rows for images whose changed pixels are not one patch of a size within
        :data:`AREA_SLACK` of the training ones' (none at all included)."""
        images = np.asarray(images)
        if images.shape[1:] != self.reference.shape:
            raise ConfigError(f"the scenes are {images.shape[1:]} images but the reading was fitted on {self.reference.shape}")
        changed = np.stack([self._without_specks(mask) for mask in changed_pixels(images, self.reference)])
        centroids = changed_centroids(changed)
        patches, areas = patch_counts(changed)
        readable = (patches == 1) & (areas >= self.areas.min() / AREA_SLACK) & (areas <= self.areas.max() * AREA_SLACK)
        centroids[~readable] = np.nan
        return centroids

    def _without_specks(self, changed: np.ndarray) -> np.ndarray:
        """``changed (H, W)`` bool with only its largest 8-connected patch where the rest covers less than
        :data:`SPECKS` of the smallest training patch; as it is otherwise."""
        labels, count = ndimage.label(changed, structure=np.ones((3, 3), dtype=bool))
        if count < 2:
            return changed
        sizes = np.bincount(labels.ravel())[1:]
        if (sizes.sum() - sizes.max()) / changed.size >= SPECKS * self.areas.min():
            return changed
        return labels == 1 + int(sizes.argmax())

    def weights(self, centroid: np.ndarray, allowed: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Convex weights ``(N,)`` of the training scenes, only the ``allowed (N,)`` ones taking weight (default
        all), whose centroids average to ``centroid (2,)`` (or, outside their hull, to within :data:`HULL_SLACK` px
        of the hull's nearest point) and lie the nearest to it; and the squared distance (shares of the image)
        between that average and ``centroid``."""
        allowed = np.ones(len(self.centroids), bool) if allowed is None else np.asarray(allowed, bool)
        points = self.centroids[allowed]
        target = nearest_in_hull(points, centroid)
        cost = ((points - target) ** 2).sum(axis=1)
        if np.array_equal(target, centroid):
            equalities = np.vstack([points.T, np.ones(len(points))])
            solution = linprog(cost, A_eq=equalities, b_eq=np.append(target, 1.0), bounds=(0, None), method="highs")
        else:  # outside the hull: within HULL_SLACK of the hull's nearest point
            reach = HULL_SLACK / np.array(self.reference.shape[:2], dtype=np.float64)
            box = np.vstack([points.T, -points.T]), np.concatenate([target + reach, reach - target])
            solution = linprog(cost, A_ub=box[0], b_ub=box[1], A_eq=np.ones((1, len(points))), b_eq=[1.0], bounds=(0, None), method="highs")
        local = solution.x if solution.status == 0 else nnls_weights(points, target)  # the hull's point, within round-off of it
        weights = np.zeros(len(self.centroids))
        weights[allowed] = np.clip(local, 0.0, None) / np.clip(local, 0.0, None).sum()
        return weights, float(((weights @ self.centroids - centroid) ** 2).sum())

    def to_state(self) -> tuple[dict[str, torch.Tensor], dict]:
        """Arrays and metadata entries a run stores (:data:`PREFIX`)."""
        arrays = {"reference": self.reference, "centroids": self.centroids, "patches": self.patches, "areas": self.areas}
        tensors = {f"{PREFIX}{name}": torch.from_numpy(array.copy()) for name, array in arrays.items()}
        return tensors, {"centroid_reading": {"tolerance": TOLERANCE}}

    @classmethod
    def from_state(cls, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> CentroidReading | None:
        """The reading a run stored (:meth:`to_state`), ``None`` for a run without one; :class:`CheckpointError` at
        ``where`` if it is malformed or was measured with another tolerance."""
        entry = meta.get("centroid_reading")
        if entry is None:
            return None
        try:
            if float(entry["tolerance"]) != TOLERANCE:
                raise ValueError(f"it was measured with tolerance {entry['tolerance']}, this version uses {TOLERANCE}")
            reference, centroids, patches, areas = (tensors[f"{PREFIX}{name}"] for name in ("reference", "centroids", "patches", "areas"))
            kinds = (reference.dtype, centroids.dtype, patches.dtype, areas.dtype)
            if kinds != (torch.uint8, torch.float64, torch.int64, torch.float64):
                raise TypeError(f"its reference, centroids, patches and areas must be uint8, float64, int64 and float64, got {kinds}")
            return cls(reference.numpy(), centroids.numpy(), patches.numpy(), areas.numpy())
        except (KeyError, TypeError, ValueError, ConfigError) as err:
            raise CheckpointError(where, f"its centroid reading is malformed ({err})") from None


def reading_state(reading: CentroidReading | None) -> tuple[dict[str, torch.Tensor], dict]:
    """What a run stores of ``reading`` (:meth:`CentroidReading.to_state`); nothing for ``None``."""
    return ({}, {}) if reading is None else reading.to_state()


def changed_centroids(changed: np.ndarray) -> np.ndarray:
    """``(M, 2)`` (row, column) centroids, shares of the image side, of the ``changed (M, H, W)`` bool pixels of M
    images (:func:`nfmp.scenes.image_support.changed_pixels`); ``NaN`` where none changed."""
    changed = np.asarray(changed, dtype=np.float64)
    height, width = changed.shape[1:]
    count = changed.sum(axis=(1, 2))
    rows = (changed.sum(axis=2) @ (np.arange(height) + 0.5)) / height
    columns = (changed.sum(axis=1) @ (np.arange(width) + 0.5)) / width
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.stack([rows / count, columns / count], axis=1)


def patch_counts(changed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(M,)`` int64 numbers of 8-connected patches the ``changed (M, H, W)`` bool pixels of M images form, and
    ``(M,)`` the share of the image they cover."""
    counts = [ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))[1] for mask in changed]
    return np.array(counts, dtype=np.int64), changed.mean(axis=(1, 2))


def nnls_weights(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Convex weights ``(K,)`` of ``points (K, 2)`` whose average is nearest ``target (2,)`` (non-negative least
    squares with a sum-to-one row of weight :data:`HULL_SUM_WEIGHT`)."""
    rows = np.vstack([points.T, np.full((1, len(points)), HULL_SUM_WEIGHT)])
    solution, _ = nnls(rows, np.append(target, HULL_SUM_WEIGHT), maxiter=50 * len(points))
    return solution / solution.sum() if solution.sum() > 0 else np.full(len(points), 1.0 / len(points))


def nearest_in_hull(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``target (2,)`` itself when the convex hull of ``points (K, 2)`` holds it, else the hull's nearest point."""
    feasible = linprog(np.zeros(len(points)), A_eq=np.vstack([points.T, np.ones(len(points))]), b_eq=np.append(target, 1.0), bounds=(0, None), method="highs")
    return np.asarray(target, dtype=np.float64) if feasible.status == 0 else nnls_weights(points, target) @ points
