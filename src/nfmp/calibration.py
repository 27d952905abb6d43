"""Calibrating the out-of-distribution flag (:mod:`nfmp.ood`) of a trained model.

Every training scene is fitted by test-time optimisation (:mod:`nfmp.tto`) on the hull of the *other* training
embeddings (leave-one-out), which imitates an unseen scene of the training distribution; the bound on the
reconstruction error is a margin over the largest of those errors. The scene modality's support (where it has one)
is fitted on the same scenes. Training calls :func:`calibrate` before it writes the model (:func:`nfmp.train.train`);
``nfmp calibrate RUN`` (:func:`calibrate_run`) adds or redoes it on a run folder.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from typing import Any

from nfmp.config import TTOConfig
from nfmp.data import DemonstrationSet
from nfmp.errors import CheckpointError, ConfigError
from nfmp.model import NFMP
from nfmp.ood import Calibration, SceneErrorBound, without_calibration
from nfmp.predict import TrainedRun
from nfmp.runs import read_run, write_run
from nfmp.scenes.alignment import as_trained
from nfmp.scenes.batch import SceneBatch
from nfmp.scenes.centroid import CentroidReading
from nfmp.tto import test_time_optimise


def calibrate(
    model: NFMP,
    scenes: Sequence[Any],
    tto: TTOConfig,
    margin: float | None = None,
    novelty_limit: float | None = None,
    reading: CentroidReading | None = None,
) -> Calibration | None:
    """Leave-one-out TTO of the N training ``scenes`` (observations of the model's scene modality, in training
    order) on ``model`` with the bound's ``margin`` (``None``: the modality's
    :attr:`~nfmp.scenes.SceneModality.error_margin`), and the modality's scene support (``novelty_limit``: its limit,
    ``None`` for the modality's default); ``None`` with fewer than two distinct training scenes (nothing to leave one out from).

    A scene is left out together with every training scene identical to it (the same scene recorded with several
    right motions, one demo each): otherwise its twin would explain it exactly and tighten the bound. ``reading``:
    the training scenes' centroids, for the ``centroid`` objective (fitted from ``scenes`` when ``None``)."""
    if len(scenes) < 2:
        return None
    modality = model.scene_modality
    support = modality.fit_support(scenes, novelty_limit)  # first: a bad limit is refused before the long part
    batch = SceneBatch(modality, scenes)
    twins = [[j for j, other in enumerate(batch.digests) if other == digest] for digest in batch.digests]
    if all(len(group) == len(scenes) for group in twins):
        return None
    tto = dataclasses.replace(tto, starts=min(tto.starts, len(scenes) - max(len(group) for group in twins)))
    if reading is None and tto.objective == "centroid":
        reading = modality.fit_centroid_reading(scenes)
    result = test_time_optimise(model, batch, tto, leave_out=twins, reading=reading)
    margin = modality.error_margin if margin is None else float(margin)
    return Calibration(SceneErrorBound(tuple(float(e) for e in result.reconstruction_error), margin), support)


def calibrate_run(
    run_dir: str | os.PathLike, dataset: DemonstrationSet, margin: float | None = None, novelty_limit: float | None = None
) -> Calibration:
    """Add (or redo) the calibration of the NFMP run in ``run_dir`` from its training ``dataset`` (the same demos,
    in the same order); the model's weights are rewritten unchanged, with the calibration beside them."""
    weights, tensors, meta = read_run(run_dir)
    if meta.get("method", "nfmp") != "nfmp":
        raise CheckpointError(weights, f"holds a {meta.get('method')!r} model; only nfmp runs have a scene reconstruction to calibrate")
    tensors, meta = without_calibration(tensors, meta)
    run = TrainedRun.restore(tensors, meta, weights)
    if [d.name for d in dataset.demos] != run.dataset.demo_names:
        raise ConfigError(f"the dataset's demos are not the ones {weights} was trained on (names or order differ)")
    run.modality.check_compatible(dataset.scene_list(), run.dataset.scene_signature, "training scene")
    scenes = as_trained(dataset.scene_list(), dataset.scene_modality, run.config.tto.align)
    calibration = calibrate(run.model, scenes, run.config.tto, margin, novelty_limit, run.reading)
    if calibration is None:
        raise ConfigError(f"{weights} was trained on a single scene: there is nothing to leave one out from")
    extra, entries = calibration.to_state()
    write_run(weights.parent, tensors | extra, meta | entries)
    return calibration
