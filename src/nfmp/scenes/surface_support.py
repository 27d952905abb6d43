"""Where the training surfaces lay, and how far outside it a new surface lies: the novelty of surface scenes.

The reconstruction error of a surface scene cannot tell a pose a little past the demonstrated range from an unseen
pose inside it: on a grid of training poses every left-out pose is a whole step from the others, so the bound on
that error is loose exactly where the range ends (BENCHMARKS.md, "Out-of-distribution flag on every task").
:class:`SurfaceSupport` looks at the surface itself. A scene's **shape moments** are the mean of its samples
within :data:`SURFACE_BAND` of the surface (where the object is, 3 values) and their covariance (its extent and
orientation: the 6 distinct entries, divided by the square root of the covariance's trace so that each is a length
and a larger object does not count as turned). The support keeps the least and the largest of every moment over
the training scenes, each widened by :data:`STANDARD_ERRORS` of its standard error (the noise of a finite number
of samples); a new scene's **novelty** adds up how far each of its moments (less as much of its own standard error)
lies past that range, as a share of the range (at least :data:`LEAST_SPREAD`): a turn or tilt moves several
moments at once, the noise of a fused depth image each a little.

A turn or tilt past the demonstrated ones moves the covariance past the training ones', a shift moves the mean;
between two training poses every moment stays between theirs. Measured on tilted-box (3 x 3 grid of turns and
tilts): unseen poses score 0.04 at most, 0.09 with 2 mm depth noise, 0.34 with 3 mm noise and 5 % edge dropout
(``--perturb realistic``); the stand one setting higher or lower than any demonstration (a quarter of its range)
0.54 and more; a box turned a quarter of the range past (0-0.42) is left to the reconstruction error, which
flags it (BENCHMARKS.md, "Out-of-distribution flag on every task").
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from nfmp.codecs import SurfaceSamples
from nfmp.errors import CheckpointError, ConfigError
from nfmp.scenes.base import SceneSupport

SURFACE_BAND = 0.005
"""Samples within this distance (m) of the surface are the surface the moments describe (a band of 3 mm let the
noise of a fused depth image move them as far as the stand one setting past its range: BENCHMARKS.md)."""
LEAST_SPREAD = 0.002
"""A moment's training range counts as at least this (m): one that did not vary is not judged on noise alone."""
STANDARD_ERRORS = 0.5
"""The training range of a moment is widened by this many of each training scene's standard errors, and a new
scene's moment is taken as many of its own nearer: a scene of few surface samples has noisy moments (one standard
error each let the stand one setting past the range fall under the in-range scenes' noise: BENCHMARKS.md)."""
LEAST_SAMPLES = 10
"""A scene with fewer samples within the band shows no surface: its novelty is 1, beyond the default limit."""
DEFAULT_SURFACE_NOVELTY_LIMIT = 0.45
"""A surface scene whose moments lie more than this past the training surfaces' (their shares of their ranges,
added) is out of distribution: between tilted-box's realistic depth noise (0.34) and its stand one setting past
the range (0.54)."""
MOMENTS = 9


def shape_moments(scenes: Sequence[SurfaceSamples]) -> tuple[np.ndarray, np.ndarray]:
    """``(M, 9)`` float64 (m) twice: the mean ``(3)`` and the covariance's upper triangle ``(6)`` over the square
    root of its trace of each scene's samples within :data:`SURFACE_BAND` of the surface, and the standard error of
    each (from the spread of the samples: ``std / sqrt(n)`` of the coordinates and of their centred products); rows
    of NaN for a scene with fewer than :data:`LEAST_SAMPLES` samples there."""
    moments, errors = np.full((len(scenes), MOMENTS), np.nan), np.full((len(scenes), MOMENTS), np.nan)
    rows, cols = np.triu_indices(3)
    for k, scene in enumerate(scenes):
        near = np.abs(np.asarray(scene.distances)) < SURFACE_BAND
        if near.sum() < LEAST_SAMPLES:
            continue
        points = np.asarray(scene.points, dtype=np.float64)[near]
        centred = points - points.mean(axis=0)
        products = centred[:, rows] * centred[:, cols]  # (n, 6): the covariance's entries are their means
        scale = math.sqrt(max(float(products[:, [0, 3, 5]].mean(axis=0).sum()), 1e-12))
        root = math.sqrt(len(points))
        moments[k] = np.concatenate([points.mean(axis=0), products.mean(axis=0) / scale])
        errors[k] = np.concatenate([centred.std(axis=0) / root, products.std(axis=0) / (scale * root)])
    return moments, errors


class SurfaceSupport(SceneSupport):
    """The range of the shape moments (:func:`shape_moments`) of a set of training surfaces and the novelty of new
    ones, as a share of that range.

    Attributes:
        low, high: ``(9,)`` float64, the least and the largest of each moment over the training scenes (m).
        limit: the largest novelty still in distribution.
    """

    def __init__(self, low: np.ndarray, high: np.ndarray, limit: float = DEFAULT_SURFACE_NOVELTY_LIMIT) -> None:
        low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        if low.shape != (MOMENTS,) or high.shape != (MOMENTS,) or not (np.isfinite(low).all() and np.isfinite(high).all()):
            raise ConfigError(f"the shape moments' range must be two finite ({MOMENTS},) arrays, got {low.shape} and {high.shape}")
        if (low > high).any():
            raise ConfigError("the range of a shape moment has its least value above its largest")
        if not (math.isfinite(limit) and limit > 0):
            raise ConfigError(f"the novelty limit must be a positive share of the moments' range, got {limit!r}")
        self.low, self.high, self.limit = low, high, float(limit)

    @classmethod
    def fit(cls, scenes: Sequence[SurfaceSamples], limit: float = DEFAULT_SURFACE_NOVELTY_LIMIT) -> SurfaceSupport:
        """The support of the training ``scenes``; a :class:`ConfigError` naming a scene with no surface samples."""
        moments, errors = shape_moments(scenes)
        empty = np.flatnonzero(np.isnan(moments).any(axis=1))
        if len(empty):
            raise ConfigError(
                f"training scene {int(empty[0])} has fewer than {LEAST_SAMPLES} samples within {SURFACE_BAND * 1000:g} mm of its surface: "
                "it shows no surface to calibrate the out-of-distribution flag on"
            )
        return cls((moments - STANDARD_ERRORS * errors).min(axis=0), (moments + STANDARD_ERRORS * errors).max(axis=0), limit)

    def novelty(self, observations: Sequence[SurfaceSamples]) -> np.ndarray:
        """``(M,)``: for each of M scenes, how far its shape moments lie past their training ranges (beyond
        :data:`STANDARD_ERRORS` of their standard errors), as shares of the ranges (at least :data:`LEAST_SPREAD`),
        added; 1 for a scene with no surface samples."""
        moments, errors = shape_moments(observations)
        spread = np.maximum(self.high - self.low, LEAST_SPREAD)
        past = np.maximum(np.maximum(self.low - moments, 0.0) + np.maximum(moments - self.high, 0.0) - STANDARD_ERRORS * errors, 0.0)
        return np.where(np.isnan(moments).any(axis=1), 1.0, np.nan_to_num(past / spread).sum(axis=1))

    def to_state(self, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
        tensors = {f"{prefix}low": torch.from_numpy(self.low.copy()), f"{prefix}high": torch.from_numpy(self.high.copy())}
        return tensors, {"limit": self.limit, "surface_band": SURFACE_BAND, "least_spread": LEAST_SPREAD, "standard_errors": STANDARD_ERRORS}

    @classmethod
    def from_state(cls, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, where: str) -> SurfaceSupport:
        try:
            arrays = {name: tensors[f"{prefix}{name}"] for name in ("low", "high")}
            wrong = {name: str(t.dtype) for name, t in arrays.items() if t.dtype != torch.float64}
            if wrong:
                raise TypeError(f"its arrays must be float64, got {wrong}")
            for name, value in (("surface_band", SURFACE_BAND), ("least_spread", LEAST_SPREAD), ("standard_errors", STANDARD_ERRORS)):
                if float(meta[name]) != value:
                    raise ValueError(f"it was measured with {name} {meta[name]}, this version uses {value}")
            return cls(arrays["low"].numpy(), arrays["high"].numpy(), float(meta["limit"]))
        except (KeyError, TypeError, ValueError, ConfigError) as err:
            raise CheckpointError(where, f"its scene support is malformed ({err})") from None
