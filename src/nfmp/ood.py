"""Out-of-distribution flag: is a new scene like the training scenes, judged by how well the hull explains it.

Test-time optimisation only ever reaches scenes the convex hull of the training embeddings can render; a scene it
explains badly (a blank or noisy image, objects where no training scene had them) gets a motion all the same. The
flag compares a scene's TTO reconstruction error with a bound calibrated at training time:

- **calibration**: every training scene is fitted by TTO on the hull of the *other* training embeddings
  (leave-one-out), which imitates an unseen scene of the training distribution, corners of the range included;
- **bound** = ``margin`` x the largest of those leave-one-out errors (:data:`DEFAULT_MARGIN`, measured in
  BENCHMARKS.md, "Out-of-distribution flag");
- a scene is ``in_distribution`` when its reconstruction error is at most the bound.

The run stores the calibration (``scene_error_bound`` in its metadata); ``nfmp calibrate RUN`` adds or redoes it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nfmp.config import TTOConfig
from nfmp.errors import CheckpointError, ConfigError

DEFAULT_MARGIN = 1.25
"""Bound = this x the largest leave-one-out error: above the worst unseen in-range scene on both tasks."""


@dataclass(frozen=True)
class SceneErrorBound:
    """The calibrated bound on the TTO scene reconstruction error (the scene modality's loss, e.g. RGB MSE).

    Attributes:
        leave_one_out: ``(N_train,)`` each training scene's error on the hull of the other training embeddings.
        margin: the bound's factor on their maximum.
    """

    leave_one_out: tuple[float, ...]
    margin: float = DEFAULT_MARGIN

    def __post_init__(self) -> None:
        if not self.leave_one_out or not all(math.isfinite(e) and e >= 0 for e in self.leave_one_out):
            raise ConfigError(f"leave-one-out errors must be finite and non-negative, got {list(self.leave_one_out)}")
        if not (math.isfinite(self.margin) and self.margin > 0):
            raise ConfigError(f"the out-of-distribution margin must be a positive number, got {self.margin!r}")

    @property
    def bound(self) -> float:
        return self.margin * max(self.leave_one_out)

    def in_distribution(self, errors: np.ndarray) -> np.ndarray:
        """``(M,)`` bool: which reconstruction errors ``(M,)`` lie at or below the bound (NaN is outside)."""
        errors = np.asarray(errors, dtype=np.float64)
        return np.nan_to_num(errors, nan=np.inf) <= self.bound

    def to_dict(self) -> dict:
        return {"leave_one_out": list(self.leave_one_out), "margin": self.margin, "bound": self.bound}

    @staticmethod
    def from_dict(data: Any, where: str) -> SceneErrorBound:
        """The bound stored in a run (``to_dict`` output); :class:`CheckpointError` at ``where`` if malformed."""
        try:
            return SceneErrorBound(tuple(float(e) for e in data["leave_one_out"]), float(data["margin"]))
        except (KeyError, TypeError, ValueError, ConfigError) as err:
            raise CheckpointError(where, f"its scene_error_bound is malformed ({err})") from None


def calibrate(model, modality, scenes: Sequence[Any], tto: TTOConfig, margin: float = DEFAULT_MARGIN) -> SceneErrorBound | None:
    """Leave-one-out TTO of the training ``scenes`` (in training order) on ``model``; ``None`` with fewer than
    two training scenes (nothing to leave one out from)."""
    from nfmp.infer import test_time_optimise

    if len(scenes) < 2:
        return None
    tto = dataclasses.replace(tto, starts=min(tto.starts, len(scenes) - 1))
    result = test_time_optimise(model, modality, scenes, tto, leave_out=list(range(len(scenes))))
    return SceneErrorBound(tuple(float(e) for e in result.reconstruction_error), float(margin))


def calibrate_run(run_dir, dataset, margin: float = DEFAULT_MARGIN) -> SceneErrorBound:
    """Add (or redo) the calibration of the NFMP run in ``run_dir`` from its training ``dataset`` (the same demos,
    in the same order); the weights are rewritten unchanged, with the bound in their metadata and ``run.json``."""
    from nfmp.infer import TrainedRun
    from nfmp.runs import read_run, write_run

    weights, tensors, meta = read_run(run_dir)
    if meta.get("method", "nfmp") != "nfmp":
        raise CheckpointError(weights, f"holds a {meta.get('method')!r} model; only nfmp runs have a scene reconstruction to calibrate")
    run = TrainedRun.restore(tensors, meta, weights)
    if [d.name for d in dataset.demos] != run.dataset["demo_names"]:
        raise ConfigError(f"the dataset's demos are not the ones {weights} was trained on (names or order differ)")
    run.modality.check_compatible(dataset.scene_list(), run.dataset["scene_signature"], "training scene")
    bound = calibrate(run.model, run.modality, dataset.scene_list(), run.config.tto, margin)
    if bound is None:
        raise ConfigError(f"{weights} was trained on a single scene: there is nothing to leave one out from")
    write_run(weights.parent, tensors, meta | {"scene_error_bound": bound.to_dict()})
    return bound
