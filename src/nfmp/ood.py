"""Out-of-distribution flag: is a new scene like the training scenes? Two checks, both calibrated at training.

This module holds the flag's data: the calibrated limits, their storage in a run, and the verdict on new scenes.
The calibration itself (leave-one-out test-time optimisation) is :mod:`nfmp.calibration`.

Test-time optimisation only ever reaches scenes the convex hull of the training embeddings can render; a scene it
explains badly (a blank or noisy image, objects where no training scene had them) gets a motion all the same.

1. **Reconstruction error** (:class:`SceneErrorBound`): every training scene is fitted by TTO on the hull of the
   *other* training embeddings (leave-one-out), which imitates an unseen scene of the training distribution,
   corners of the range included; the bound is ``margin`` x the largest of those errors (by default the scene
   modality's :attr:`~nfmp.scenes.SceneModality.error_margin`). The error judged is the reconstruction's without
   the scene's foreign samples (:meth:`Calibration.foreign`: what no training scene showed anywhere, such as a
   distractor of a colour of its own), which the novelty judges instead.
2. **Novelty** (:class:`nfmp.scenes.SceneSupport`, where the scene modality has one): how much of the new scene
   shows what no training scene showed there, or how much less it changed than any training scene did (for images:
   :mod:`nfmp.scenes.image_support`). It catches what the error cannot when the training scenes are sparse: an
   object just outside the demonstrated range is explained as badly as an unseen in-range one, but it puts colours
   where the training images never had them. For surfaces (:mod:`nfmp.scenes.surface_support`): how far the
   surface's shape moments (where it is, how it extends and turns) lie past the training surfaces' range.

A scene is ``in_distribution`` when it passes both (:class:`Verdict`). The run stores the :class:`Calibration`
(``scene_error_bound`` and ``scene_support`` in its metadata, the support's arrays as ``ood.support.*`` tensors);
``nfmp calibrate RUN`` adds or redoes it. Measured in BENCHMARKS.md, "Out-of-distribution flag".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from nfmp.errors import CheckpointError, ConfigError

if TYPE_CHECKING:
    from nfmp.scenes import SceneModality, SceneSupport
    from nfmp.scenes.batch import SceneBatch

@dataclass(frozen=True)
class SceneErrorBound:
    """The calibrated bound on the TTO scene reconstruction error (the scene modality's loss, e.g. RGB MSE).

    Attributes:
        leave_one_out: ``(N_train,)`` each training scene's error on the hull of the other training embeddings.
        margin: the bound's factor on their maximum.
    """

    leave_one_out: tuple[float, ...]
    margin: float

    def __post_init__(self) -> None:
        if not self.leave_one_out or not all(math.isfinite(e) and e >= 0 for e in self.leave_one_out):
            raise ConfigError(f"leave-one-out errors must be finite and non-negative, got {list(self.leave_one_out)}")
        if not (math.isfinite(self.margin) and self.margin > 0):
            raise ConfigError(f"the out-of-distribution margin must be a positive number, got {self.margin!r}")

    @property
    def bound(self) -> float:
        return self.margin * max(self.leave_one_out)

    def to_dict(self) -> dict:
        return {"leave_one_out": list(self.leave_one_out), "margin": self.margin, "bound": self.bound}

    @staticmethod
    def from_dict(data: Any, where: str) -> SceneErrorBound:
        """The bound stored in a run (``to_dict`` output); :class:`CheckpointError` at ``where`` if malformed."""
        try:
            return SceneErrorBound(tuple(float(e) for e in data["leave_one_out"]), float(data["margin"]))
        except (KeyError, TypeError, ValueError, ConfigError) as err:
            raise CheckpointError(where, f"its scene_error_bound is malformed ({err})") from None


@dataclass(frozen=True)
class Verdict:
    """The out-of-distribution flag of M scenes.

    Attributes:
        error: ``(M,)`` each scene's TTO reconstruction error.
        error_bound: the run's bound on it (:attr:`SceneErrorBound.bound`).
        novelty: ``(M,)`` each scene's novelty (:meth:`nfmp.scenes.SceneSupport.novelty`), or ``None`` when the
            run has no scene support.
        novelty_limit: the largest novelty in distribution, or ``None`` likewise.
    """

    error: np.ndarray
    error_bound: float
    novelty: np.ndarray | None = None
    novelty_limit: float | None = None

    @cached_property
    def error_ok(self) -> np.ndarray:
        return np.nan_to_num(np.asarray(self.error, dtype=np.float64), nan=np.inf) <= self.error_bound

    @cached_property
    def novelty_ok(self) -> np.ndarray:
        return np.ones(len(self.error), bool) if self.novelty is None else self.novelty <= self.novelty_limit

    @cached_property
    def in_distribution(self) -> np.ndarray:
        """``(M,)`` bool: the scenes that pass both checks."""
        return self.error_ok & self.novelty_ok

    def reason(self, index: int) -> str:
        """Why scene ``index`` is out of distribution, in words (empty when it is not)."""
        reasons = []
        if not self.error_ok[index]:
            reasons.append(f"scene reconstruction error {self.error[index]:.3e} above the bound {self.error_bound:.3e}")
        if not self.novelty_ok[index]:
            reasons.append(
                f"novelty {self.novelty[index]:.3g} above the limit {self.novelty_limit:.3g} (it shows what no demonstration "
                "showed, or less or more of what they showed)"
            )
        return "; ".join(reasons)

    @staticmethod
    def concatenate(verdicts: Sequence[Verdict]) -> Verdict:
        """One verdict of the scenes of several (of one run: the bound and limit of the first)."""
        first = verdicts[0]
        novelty = None if first.novelty is None else np.concatenate([v.novelty for v in verdicts])
        return Verdict(np.concatenate([v.error for v in verdicts]), first.error_bound, novelty, first.novelty_limit)

    def describe(self, index: int, full_error: float | None = None) -> str:
        """Scene ``index``'s flag in words after its error, e.g. ``, novelty 0.002 (bound 3.10e-03, novelty limit
        0.01): in distribution`` or ``...: OUT OF DISTRIBUTION, <why>``; with its ``full_error`` (every sample's),
        the judged error too where it differs (foreign samples left out)."""
        judged = "" if full_error is None or self.error[index] == full_error else f", {self.error[index]:.3e} without foreign pixels"
        novelty = judged + ("" if self.novelty is None else f", novelty {self.novelty[index]:.3g}")
        reason = self.reason(index)
        return f"{novelty} ({self.limits()}): " + (f"OUT OF DISTRIBUTION, {reason}" if reason else "in distribution")

    def limits(self) -> str:
        """The run's limits in words, e.g. ``bound 3.10e-03, novelty limit 0.01``."""
        novelty = "" if self.novelty is None else f", novelty limit {self.novelty_limit:.3g}"
        return f"bound {self.error_bound:.2e}{novelty}"

    def bounds(self) -> dict:
        """The run's limits, for reports: ``scene_error_bound`` and, with a support, ``novelty_limit``."""
        return {"scene_error_bound": self.error_bound, **({"novelty_limit": self.novelty_limit} if self.novelty is not None else {})}

    def entry(self, index: int) -> dict:
        """Scene ``index``'s flag for reports: ``in_distribution`` and, with a support, its ``novelty``."""
        novelty = {} if self.novelty is None else {"novelty": float(self.novelty[index])}
        return {**novelty, "in_distribution": bool(self.in_distribution[index])}


SUPPORT_PREFIX = "ood.support."
"""Name prefix of the scene support's tensors in a run's weights file."""


@dataclass(frozen=True)
class Calibration:
    """A run's out-of-distribution calibration: the error bound and, where the modality has one, the scene support."""

    error: SceneErrorBound
    support: SceneSupport | None = None

    def foreign(self, scenes: SceneBatch) -> np.ndarray | None:
        """``(M, P)`` bool: the samples of M ``scenes`` that show what no training scene showed anywhere
        (:meth:`nfmp.scenes.SceneSupport.foreign`), which the judged reconstruction error leaves out; ``None``
        without a support or where the modality tells none apart."""
        return None if self.support is None else self.support.foreign(scenes.observations)

    def judge(self, scenes: SceneBatch, errors: np.ndarray) -> Verdict:
        """The verdict on M ``scenes`` (valid observations of the run's scene modality) with TTO reconstruction
        ``errors (M,)`` (without their :meth:`foreign` samples: :func:`nfmp.predict.judged_errors`)."""
        if self.support is None:
            return Verdict(np.asarray(errors), self.error.bound)
        return Verdict(np.asarray(errors), self.error.bound, self.support.novelty(scenes.observations), self.support.limit)

    def to_state(self) -> tuple[dict, dict]:
        """Tensors and metadata entries (``scene_error_bound``, ``scene_support``) to store in the run."""
        tensors, support = ({}, None) if self.support is None else self.support.to_state(SUPPORT_PREFIX)
        return tensors, {"scene_error_bound": self.error.to_dict(), "scene_support": support}

    @staticmethod
    def from_state(tensors: dict, meta: dict, modality: SceneModality, where: str) -> Calibration | None:
        """The calibration stored in a run, ``None`` when it has none (trained before calibration existed)."""
        stored = meta.get("scene_error_bound")
        if stored is None:
            return None
        support = meta.get("scene_support")
        if support is not None and not isinstance(support, dict):
            raise CheckpointError(where, f"its scene_support is malformed (a {type(support).__name__}, not a mapping)")
        restored = None if support is None else modality.restore_support(tensors, support, SUPPORT_PREFIX, where)
        return Calibration(SceneErrorBound.from_dict(stored, where), restored)


def calibration_state(calibration: Calibration | None) -> tuple[dict, dict]:
    """What a run stores of ``calibration`` (:meth:`Calibration.to_state`), with entries saying "none" for ``None``."""
    return ({}, {"scene_error_bound": None, "scene_support": None}) if calibration is None else calibration.to_state()


def without_calibration(tensors: dict, meta: dict) -> tuple[dict, dict]:
    """A run's tensors and metadata with any calibration removed (what it was before calibration existed)."""
    return {k: v for k, v in tensors.items() if not k.startswith(SUPPORT_PREFIX)}, {
        k: v for k, v in meta.items() if k not in ("scene_error_bound", "scene_support")
    }
