"""Prediction: load a trained run, and turn new scenes into motions at any time resolution.

:func:`predict` encodes the scenes once (:class:`nfmp.scenes.batch.SceneBatch`), finds their embeddings by
test-time optimisation (:mod:`nfmp.tto`), decodes the motion field there and, for a calibrated run, judges each
scene in or out of distribution (:mod:`nfmp.ood`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nfmp.auto import resolved_config
from nfmp.checkpoint import load_module_state
from nfmp.config import Config, TTOConfig
from nfmp.data import DatasetSummary
from nfmp.device import resolve_device
from nfmp.errors import CheckpointError, ConfigError
from nfmp.kinematics.tool_space import ToolSpace
from nfmp.model import NFMP, ModelSpec
from nfmp.motions import MotionSolutions, best_trajectories
from nfmp.ood import Calibration, Verdict
from nfmp.runs import read_run
from nfmp.scenes import SceneModality
from nfmp.scenes.batch import SceneBatch
from nfmp.scenes.centroid import CentroidReading
from nfmp.tto import TTOResult, scene_reconstruction_error, test_time_optimise


@dataclass
class TrainedRun:
    """A trained model with what it was trained on.

    Attributes:
        model: the network, in eval mode, parameters frozen.
        config: the run's configuration.
        dataset: what the run was trained on (:class:`nfmp.data.DatasetSummary`: task, joint names, units, scene
            signature, ...).
        path: the weights file it came from.
        calibration: the out-of-distribution calibration (:mod:`nfmp.ood`; ``None``: a run from before
            calibration, or trained on a single scene; ``nfmp calibrate`` adds it).
        tool_space: for a run whose motion field learned tool poses, their kinematics (:meth:`ToolSpace.joint_motion`
            turns :func:`predict`'s tool paths into joints); ``None`` for one that learned the dataset's columns.
        reading: the training scenes' centroids, for the ``centroid`` objective of test-time optimisation
            (:class:`nfmp.scenes.centroid.CentroidReading`); ``None`` for a run that has none.
    """

    model: NFMP
    config: Config
    dataset: DatasetSummary
    path: Path
    calibration: Calibration | None = None
    tool_space: ToolSpace | None = None
    reading: CentroidReading | None = None

    @classmethod
    def restore(cls, tensors: dict[str, torch.Tensor], meta: dict, path: Path, device: str = "cpu") -> TrainedRun:
        """Rebuild a run from its checkpoint's tensors and (upgraded, :func:`nfmp.runs.read_run`) metadata."""
        try:
            config = Config.from_dict(meta["config"])
            config = resolved_config(config, config.model.scene.name)  # an old run's tto.objective may still be auto
            spec = ModelSpec(**meta["spec"])
            dataset = DatasetSummary.from_dict(meta["dataset"], str(path))
            tool_space = ToolSpace.from_state(meta["tool_space"], str(path)) if "tool_space" in meta else None
        except (KeyError, TypeError, ConfigError) as err:
            raise CheckpointError(path, f"metadata is incomplete or foreign ({err})") from None
        try:
            config.validate()
            model = NFMP(config.model, spec)
        except ConfigError as err:
            raise CheckpointError(path, f"cannot be rebuilt here: {err}") from None
        prefix = "model.motion_field."
        model.motion_field.size_buffers({k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)})
        load_module_state(model, tensors, "model.", str(path))
        model.eval().requires_grad_(False)
        calibration = Calibration.from_state(tensors, meta, model.scene_modality, str(path))
        reading = CentroidReading.from_state(tensors, meta, str(path))
        return cls(model.to(resolve_device(device)), config, dataset, path, calibration, tool_space, reading)

    @property
    def modality(self) -> SceneModality:
        return self.model.scene_modality

    @property
    def device(self) -> torch.device:
        return self.model.embeddings.device


@dataclass
class Prediction:
    """Motions decoded for M scenes, in the run's motion space (tool poses ``(M, T, 9)`` for a run with a
    :attr:`TrainedRun.tool_space`).

    Attributes:
        trajectories: ``(M, T, n)`` the best (lowest-cost) trajectory of each scene at ``times (T,)``.
        times: ``(T,)`` in [0, 1].
        tto: the test-time optimisation outcome.
        solutions: per scene every trajectory the motion modality gave, with its cost.
        verdict: the out-of-distribution flag of each scene (:class:`nfmp.ood.Verdict`); ``None`` when the run
            has no calibration.
    """

    trajectories: np.ndarray
    times: np.ndarray
    tto: TTOResult
    solutions: list[MotionSolutions]
    verdict: Verdict | None = None

    @property
    def in_distribution(self) -> np.ndarray | None:
        """``(M,)`` bool, the scenes that pass the out-of-distribution checks, or ``None`` without calibration."""
        return None if self.verdict is None else self.verdict.in_distribution


def load_run(path: str | os.PathLike, device: str = "cpu") -> TrainedRun:
    """Load a trained NFMP run from a run folder (or its ``model.safetensors``)."""
    weights, tensors, meta = read_run(path)
    if meta.get("method", "nfmp") != "nfmp":
        raise CheckpointError(weights, f"holds a {meta.get('method')!r} model, not an NFMP one")
    return TrainedRun.restore(tensors, meta, weights, device)


def predict(
    run: TrainedRun,
    scenes: Sequence[Any],
    steps: int | None = None,
    tto: TTOConfig | None = None,
    init: np.ndarray | None = None,
    show_progress: bool = False,
) -> Prediction:
    """TTO on M ``scenes`` (observations of the run's scene modality; aligned to the training reference first
    where ``tto.align`` asks) then the motion at ``steps`` time steps (default: the training resolution);
    ``init (M, steps, n)`` as :func:`decode_motion`'s."""
    steps = run.dataset.trajectory_steps if steps is None else steps
    if steps < 2:
        raise ConfigError(f"need at least 2 time steps, got {steps}")
    run.modality.check_compatible(scenes, run.dataset.scene_signature, "scene")
    tto = run.config.tto if tto is None else resolved_config(run.config.replace(tto=tto), run.modality.name).tto
    judged = None
    if tto.align == "reference":
        if run.calibration is None or run.calibration.support is None:
            raise ConfigError("tto.align=reference aligns scenes to the training reference of a calibrated run; calibrate it first: nfmp calibrate RUN_DIR --data TRAIN_DIR")
        aligned, scenes = run.calibration.support.align(scenes)
        judged = SceneBatch(run.modality, aligned)
    batch = SceneBatch(run.modality, scenes)
    result = test_time_optimise(run.model, batch, tto, show_progress=show_progress, reading=run.reading)
    return decoded_prediction(run, batch, result, steps, init, tto, judged)


def decoded_prediction(
    run: TrainedRun,
    scenes: SceneBatch,
    result: TTOResult,
    steps: int,
    init: np.ndarray | None = None,
    tto: TTOConfig | None = None,
    judged: SceneBatch | None = None,
) -> Prediction:
    """The :class:`Prediction` of M ``scenes`` from their TTO ``result``: the motions at ``steps`` time steps and,
    for a calibrated run, the out-of-distribution verdict (on ``judged``, the same scenes as they were seen, where
    the optimisation saw them changed: ``tto.align``). The motions follow ``tto.motion`` (default: the run's):
    :func:`decode_motion` at the TTO embeddings (from ``init (M, steps, n)`` where given), or
    :func:`blended_motion` of the TTO weights."""
    motion = (run.config.tto if tto is None else tto).motion
    if motion == "vertices":
        if init is not None:
            raise ConfigError("tto.motion 'vertices' blends the training scenes' motions and takes no init trajectory")
        solutions, times = blended_motion(run.model, result.weights, steps)
    else:
        solutions, times = decode_motion(run.model, result.embeddings, steps, init)
    calibration = run.calibration
    verdict = None
    if calibration is not None:
        seen = scenes if judged is None else judged
        verdict = calibration.judge(seen, judged_errors(run.model, seen, result, calibration.foreign(seen), every=judged is not None))
    return Prediction(best_trajectories(solutions), times, result, solutions, verdict)


def judged_errors(model: NFMP, scenes: SceneBatch, result: TTOResult, foreign: np.ndarray | None, every: bool = False) -> np.ndarray:
    """``(M,)`` the reconstruction errors the out-of-distribution flag judges: ``result``'s, recomputed on
    ``scenes`` without the ``foreign (M, P)`` samples (:meth:`nfmp.ood.Calibration.foreign`) of each scene that
    has some but not only those (a scene of nothing but foreign samples keeps its whole error; its novelty flags
    it); ``every``: recomputed for every scene (``result`` optimised other observations of them)."""
    errors = np.array(result.reconstruction_error, dtype=np.float64)
    some = np.zeros(len(errors), bool) if foreign is None else foreign.any(axis=1) & ~foreign.all(axis=1)
    rows = np.flatnonzero(some | every)
    if len(rows):
        device = result.embeddings.device
        keep = None if foreign is None else [~foreign[i] if some[i] else np.ones_like(foreign[i]) for i in rows]
        errors[rows] = scene_reconstruction_error(model, scenes.bank_on(device), result.embeddings[rows], torch.tensor(rows, device=device), keep=keep)
    return errors


def decode_motion(model: NFMP, embeddings: torch.Tensor, steps: int, init: np.ndarray | None = None) -> tuple[list[MotionSolutions], np.ndarray]:
    """Every trajectory the motion field gives for ``embeddings (M, k)`` at ``steps`` evenly spaced times, and the
    times ``(steps,)``; ``init (M, steps, n)`` are starting trajectories for motion modalities that optimise."""
    if steps < 2:
        raise ConfigError(f"need at least 2 time steps, got {steps}")
    return model.motion_field.decode(embeddings, steps, init), np.linspace(0.0, 1.0, steps)


def blended_motion(model: NFMP, weights: np.ndarray, steps: int) -> tuple[list[MotionSolutions], np.ndarray]:
    """``tto.motion`` ``vertices``: the motion decoded at every training embedding, blended with each scene's convex
    ``weights (M, N_train)``, one trajectory per scene (cost 0), and the times ``(steps,)``; a motion field that
    gives several trajectories per scene is refused."""
    vertices, times = decode_motion(model, model.embeddings.detach(), steps)
    if any(len(solution.costs) != 1 for solution in vertices):
        raise ConfigError(f"tto.motion 'vertices' blends one motion per training scene; the {model.motion_field.name} motion field gives several (use tto.motion=embedding)")
    blended = np.tensordot(np.asarray(weights, dtype=np.float64), best_trajectories(vertices), 1)
    return [MotionSolutions(trajectory[None], np.zeros(1)) for trajectory in blended], times


def render_scenes(run: TrainedRun, embeddings: torch.Tensor, signature: list | None = None) -> list[Any]:
    """The scenes the field describes for ``embeddings (M, k)``, exported by the run's scene modality (RGB:
    images of the training size, or of ``signature``)."""
    embeddings = embeddings.to(run.device)

    def field(coords: torch.Tensor) -> torch.Tensor:
        return run.model.scene(coords.to(run.device).expand(len(embeddings), -1, -1), embeddings)[0]

    with torch.no_grad():
        return run.modality.export(field, list(signature or run.dataset.scene_signature))
