"""Inference: load a trained run, test-time optimisation (TTO) on the convex hull of the training embeddings,
and motion decoding at any time resolution.

TTO freezes the networks and, for each new scene, optimises logits ``a (N_train,)`` so that
``z = softmax(a) @ Z_train`` reconstructs the scene; the motion is then decoded from ``z``. Many scenes are
optimised together in one batch: each scene's loss is summed (not averaged) so that every scene's gradient, and
with Adam its whole trajectory, is independent of the others in the batch, and each scene draws its samples from
its own generator seeded from its content, so that its result does not depend on its place in the input.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from nfmp.checkpoint import load_module_state
from nfmp.config import Config, TTOConfig
from nfmp.device import resolve_device
from nfmp.errors import CheckpointError, ConfigError
from nfmp.fields import ALL_BANDS, BandMask
from nfmp.model import NFMP, ModelSpec
from nfmp.motions import MotionSolutions, best_trajectories
from nfmp.ood import Calibration, Verdict
from nfmp.runs import read_run
from nfmp.scenes import SceneBank, SceneModality


@dataclass
class TrainedRun:
    """A trained model with what it was trained on.

    Attributes:
        model: the network, in eval mode, parameters frozen.
        config: the run's configuration.
        dataset: dataset summary (:func:`nfmp.runs.dataset_summary`: task, joint names, units, scene signature, ...).
        path: the weights file it came from.
        calibration: the out-of-distribution calibration (:mod:`nfmp.ood`; ``None``: a run from before
            calibration, or trained on a single scene; ``nfmp calibrate`` adds it).
    """

    model: NFMP
    config: Config
    dataset: dict
    path: Path
    calibration: Calibration | None = None

    @classmethod
    def restore(cls, tensors: dict[str, torch.Tensor], meta: dict, path: Path, device: str = "cpu") -> TrainedRun:
        """Rebuild a run from its checkpoint's tensors and (upgraded, :func:`nfmp.runs.read_run`) metadata."""
        try:
            config = Config.from_dict(meta["config"])
            spec = ModelSpec(**meta["spec"])
            dataset = dict(meta["dataset"])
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
        return cls(model.to(resolve_device(device)), config, dataset, path, calibration)

    @property
    def modality(self) -> SceneModality:
        return self.model.scene_modality

    @property
    def device(self) -> torch.device:
        return self.model.embeddings.device


@dataclass
class TTOResult:
    """Outcome of test-time optimisation for M scenes.

    Attributes:
        weights: ``(M, N_train)`` convex weights on the training embeddings (rows sum to 1).
        embeddings: ``(M, k)`` the embeddings they give.
        reconstruction_error: ``(M,)`` final scene MSE over every sample of each scene, all bands open.
        loss_history: ``(steps, M)`` per-scene loss at each step.
    """

    weights: np.ndarray
    embeddings: torch.Tensor
    reconstruction_error: np.ndarray
    loss_history: np.ndarray


@dataclass
class Prediction:
    """Motions decoded for M scenes.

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


def test_time_optimise(
    model: NFMP,
    modality: SceneModality,
    scenes: Sequence[Any],
    config: TTOConfig,
    batch_size: int = 32,
    show_progress: bool = False,
    leave_out: Sequence[int] | None = None,
) -> TTOResult:
    """Find convex-hull embeddings for M ``scenes`` (observations of ``modality``) by minimising the scene loss alone.

    Scenes are optimised ``batch_size`` at a time. Each scene's pixel samples come from its own generator, seeded
    from ``config.seed`` and the scene's content, so its result does not depend on the other scenes of the call.
    ``leave_out (M,)`` removes one training embedding from each scene's hull (leave-one-out fits of the training
    scenes, :func:`nfmp.ood.calibrate`); its weight is then exactly 0.
    """
    if config.starts > len(model.embeddings) - (leave_out is not None):
        raise ConfigError(f"tto.starts is {config.starts} but the model has only {len(model.embeddings)} training scenes to start from")
    if leave_out is not None and len(leave_out) != len(scenes):
        raise ValueError(f"leave_out needs one training index per scene, got {len(leave_out)} for {len(scenes)} scenes")
    results = [
        _optimise_batch(
            model, modality, scenes[start : start + batch_size], config, show_progress,
            None if leave_out is None else leave_out[start : start + batch_size],
        )
        for start in range(0, len(scenes), batch_size)
    ]
    return TTOResult(
        weights=np.concatenate([r.weights for r in results]),
        embeddings=torch.cat([r.embeddings for r in results]),
        reconstruction_error=np.concatenate([r.reconstruction_error for r in results]),
        loss_history=np.concatenate([r.loss_history for r in results], axis=1),
    )


def _optimise_batch(
    model: NFMP, modality: SceneModality, scenes: Sequence[Any], config: TTOConfig, show_progress: bool, leave_out: Sequence[int] | None
) -> TTOResult:
    device = model.embeddings.device
    bank = modality.bank(scenes).to(device)
    digests = [modality.content_digest(scene) for scene in scenes]
    train_codes = model.embeddings.detach()
    hull = torch.zeros(len(scenes), len(train_codes), device=device)  # (M, N_train): 0 inside a scene's hull, -inf outside
    if leave_out is not None:
        hull[torch.arange(len(scenes)), torch.as_tensor(list(leave_out), dtype=torch.long)] = -torch.inf
    frozen = [p.requires_grad for p in model.parameters()]
    model.requires_grad_(False)
    try:
        scene_index, logits = _initial_logits(model, modality, bank, config, [_generator(config.seed, "rank", d) for d in digests], hull)
        generators = [_generator(config.seed, f"start {s}", d) for s in range(config.starts) for d in digests]
        rows = [row.clone().requires_grad_(True) for row in logits.split(1)]  # one optimised tensor per start
        hull_rows = hull.repeat(config.starts, 1).split(1)
        optimizer = torch.optim.Adam(rows, lr=config.lr)
        history = np.zeros((config.steps, len(scene_index)))
        for step in tqdm(range(config.steps), desc="test-time optimisation", disable=not show_progress, unit="step"):
            mask = _tto_mask(step, config, model)
            coords, targets = bank.sample_each(scene_index, config.pixels_per_scene, generators)
            per_scene = _scene_losses(model, modality, coords, targets, _hull_embeddings(rows, hull_rows, train_codes)[1], mask)
            optimizer.zero_grad(set_to_none=True)
            per_scene.sum().backward()
            optimizer.step()
            history[step] = per_scene.detach().cpu().numpy()
    finally:
        for param, flag in zip(model.parameters(), frozen):
            param.requires_grad_(flag)
    with torch.no_grad():
        weights, embeddings = _hull_embeddings(rows, hull_rows, train_codes)
        errors = scene_reconstruction_error(model, modality, bank, embeddings, scene_index)
    best = errors.reshape(config.starts, len(scenes)).argmin(axis=0) * len(scenes) + np.arange(len(scenes))
    return TTOResult(weights[best].cpu().numpy(), embeddings[best], errors[best], history[:, best])


def _hull_embeddings(rows: list[torch.Tensor], hull: Sequence[torch.Tensor], codes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Convex weights ``(B, N_train)`` from logit ``rows`` (B of ``(1, N_train)``) inside ``hull`` (B of ``(1,
    N_train)``, 0 or -inf), and the embeddings ``(B, k)`` they give over ``codes (N_train, k)``; one row at a time,
    like :func:`_scene_losses`."""
    weights = [torch.softmax(row + inside, dim=1) for row, inside in zip(rows, hull)]
    return torch.cat(weights), torch.cat([w @ codes for w in weights])


def _scene_losses(
    model: NFMP, modality: SceneModality, coords: torch.Tensor, targets: torch.Tensor, embeddings: torch.Tensor, mask: BandMask
) -> torch.Tensor:
    """The scene loss ``(B,)`` of ``embeddings (B, k)`` at samples ``coords (B, P, d)``, ``targets (B, P, c)``, one
    row at a time: batched products round differently with the batch size and Adam amplifies that rounding over a
    TTO, so a batched row would depend on its neighbours."""
    return torch.cat([modality.loss(model.scene(coords[i : i + 1], embeddings[i : i + 1], mask)[0], targets[i : i + 1]) for i in range(len(embeddings))])


def _generator(seed: int, purpose: str, digest: bytes) -> torch.Generator:
    """A generator for one scene's samples, seeded from the TTO seed, what it is for and the scene's content."""
    key = hashlib.sha256(f"{seed} {purpose} ".encode() + digest).digest()
    return torch.Generator().manual_seed(int.from_bytes(key[:8], "little") >> 1)


def _initial_logits(
    model: NFMP, modality: SceneModality, bank: SceneBank, config: TTOConfig, generators: list[torch.Generator], hull: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Starting points: the ``starts`` training embeddings of its ``hull (M, N_train)`` that best explain each
    scene (scored on samples drawn with that scene's generator), as boosted logits.

    Returns the scene index of each start ``(starts * M,)`` (start-major) and the logits ``(starts * M, N_train)``.
    """
    count, codes = len(bank), model.embeddings.detach()
    logits = torch.zeros(config.starts * count, codes.shape[0], device=codes.device)
    scene_index = torch.arange(count, device=codes.device).repeat(config.starts)
    if config.init == "uniform":
        if config.starts != 1:
            raise ConfigError("tto.init 'uniform' has a single starting point; set tto.starts to 1")
        return scene_index, logits
    coords, targets = bank.sample_each(torch.arange(count, device=codes.device), config.pixels_per_scene, generators)
    with torch.no_grad():
        losses = torch.stack(
            [_scene_losses(model, modality, coords, targets, code.expand(count, -1), ALL_BANDS) for code in codes], dim=1
        )  # (M, N_train)
    ranked = (losses - hull).argsort(dim=1)[:, : config.starts]  # (M, starts); a left-out embedding ranks last
    logits[torch.arange(len(logits)), ranked.T.reshape(-1)] = config.init_logit
    return scene_index, logits


def _tto_mask(step: int, config: TTOConfig, model: NFMP) -> BandMask:
    """The band mask at a TTO step: training's schedule replayed over the first ``anneal_until`` of the steps."""
    if config.anneal_until <= 0.0:
        return ALL_BANDS
    return model.schedule.at(min(step / (config.anneal_until * config.steps), 1.0) * model.config.open_bands_at)


def scene_reconstruction_error(
    model: NFMP, modality: SceneModality, bank: SceneBank, embeddings: torch.Tensor, scene_index: torch.Tensor | None = None, chunk: int = 16384
) -> np.ndarray:
    """The scene loss of the field with ``embeddings (M, k)`` over every sample of scenes ``scene_index (M,)``: ``(M,)``."""
    if scene_index is None:
        scene_index = torch.arange(len(embeddings))
    errors = []
    with torch.no_grad():
        for i, scene in enumerate(scene_index.tolist()):
            coords, targets = bank.everything(scene)
            total = 0.0
            for start in range(0, coords.shape[1], chunk):
                values, _ = model.scene(coords[:, start : start + chunk], embeddings[i : i + 1])
                part = targets[:, start : start + chunk]
                total += float(modality.loss(values, part)[0]) * part.shape[1]
            errors.append(total / targets.shape[1])
    return np.array(errors)


def render_scenes(run: TrainedRun, embeddings: torch.Tensor, signature: list | None = None) -> list[Any]:
    """The scenes the field describes for ``embeddings (M, k)``, exported by the run's scene modality (RGB:
    images of the training size, or of ``signature``)."""
    embeddings = embeddings.to(run.device)

    def field(coords: torch.Tensor) -> torch.Tensor:
        return run.model.scene(coords.to(run.device).expand(len(embeddings), -1, -1), embeddings)[0]

    with torch.no_grad():
        return run.modality.export(field, list(signature or run.dataset["scene_signature"]))


def decode_motion(model: NFMP, embeddings: torch.Tensor, steps: int, init: np.ndarray | None = None) -> tuple[list[MotionSolutions], np.ndarray]:
    """Every trajectory the motion field gives for ``embeddings (M, k)`` at ``steps`` evenly spaced times, and the
    times ``(steps,)``; ``init (M, steps, n)`` are starting trajectories for motion modalities that optimise."""
    if steps < 2:
        raise ConfigError(f"need at least 2 time steps, got {steps}")
    return model.motion_field.decode(embeddings, steps, init), np.linspace(0.0, 1.0, steps)


def fit_hull_to_motion(model: NFMP, target: np.ndarray, steps: int = 400, lr: float = 0.05) -> torch.Tensor:
    """Convex-hull embeddings ``(M, k)`` whose decoded motion best fits known motions ``target (M, T, n)`` (mean
    squared error in the dataset's units, Adam from the mean of the training embeddings).

    The **oracle hull** of the benchmarks: how well any test-time optimisation on the scene could do with this
    motion field, had it found the right weights.
    """
    codes = model.embeddings.detach()
    goal = torch.from_numpy(np.asarray(target)).float().to(codes.device)
    logits = torch.zeros(len(goal), len(codes), device=codes.device, requires_grad=True)
    optimizer = torch.optim.Adam([logits], lr=lr)
    times = torch.linspace(0, 1, goal.shape[1], device=codes.device).expand(len(goal), -1)
    for _ in range(steps):
        loss = ((model.motion_field(times, torch.softmax(logits, 1) @ codes) - goal) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return torch.softmax(logits, 1).detach() @ codes


def predict(
    run: TrainedRun,
    scenes: Sequence[Any],
    steps: int | None = None,
    tto: TTOConfig | None = None,
    init: np.ndarray | None = None,
    show_progress: bool = False,
) -> Prediction:
    """TTO on M ``scenes`` then the motion at ``steps`` time steps (default: the training resolution)."""
    steps = run.dataset["trajectory_steps"] if steps is None else steps
    if steps < 2:
        raise ConfigError(f"need at least 2 time steps, got {steps}")
    run.modality.check_compatible(scenes, run.dataset["scene_signature"], "scene")
    result = test_time_optimise(run.model, run.modality, scenes, tto or run.config.tto, show_progress=show_progress)
    solutions, times = decode_motion(run.model, result.embeddings, steps, init)
    calibration = run.calibration
    verdict = None if calibration is None else calibration.judge(run.modality, scenes, result.reconstruction_error)
    return Prediction(best_trajectories(solutions), times, result, solutions, verdict)
