"""Inference: load a trained run, test-time optimisation (TTO) on the convex hull of the training embeddings,
and motion decoding at any time resolution.

TTO freezes the networks and, for each new scene, optimises logits ``a (N_train,)`` so that
``z = softmax(a) @ Z_train`` reconstructs the scene; the motion is then decoded from ``z``. Many scenes are
optimised together in one batch: each scene's loss is summed (not averaged) so that every scene's gradient, and
with Adam its whole trajectory, is independent of the others in the batch, and each scene draws its samples from
its own generator seeded from its content, so that its result does not depend on its place in the input.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.optimize import nnls
from tqdm.auto import tqdm

from nfmp.checkpoint import load_module_state
from nfmp.config import Config, TTOConfig
from nfmp.data import DatasetSummary
from nfmp.device import precision_context, resolve_device
from nfmp.errors import CheckpointError, ConfigError
from nfmp.fields import ALL_BANDS, BandMask
from nfmp.model import NFMP, ModelSpec
from nfmp.motions import MotionSolutions, best_trajectories
from nfmp.ood import Calibration, Verdict
from nfmp.runs import read_run
from nfmp.scenes import SceneBank, SceneModality

WARM_START_FLOOR = 1e-6
"""Smallest weight a warm start (:func:`test_time_optimise` ``start_weights``) keeps: its logit is log(1e-6) =
-13.8, where a zero weight would be -inf and could never grow back."""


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
    """

    model: NFMP
    config: Config
    dataset: DatasetSummary
    path: Path
    calibration: Calibration | None = None

    @classmethod
    def restore(cls, tensors: dict[str, torch.Tensor], meta: dict, path: Path, device: str = "cpu") -> TrainedRun:
        """Rebuild a run from its checkpoint's tensors and (upgraded, :func:`nfmp.runs.read_run`) metadata."""
        try:
            config = Config.from_dict(meta["config"])
            spec = ModelSpec(**meta["spec"])
            dataset = DatasetSummary.from_dict(meta["dataset"], str(path))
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
        warm: ``(M,)`` bool, for a warm-started TTO (``start_weights``): whether each scene started from its given
            weights (``False``: ``recheck`` found a training demo that explains it better and started there);
            ``None`` otherwise.
    """

    weights: np.ndarray
    embeddings: torch.Tensor
    reconstruction_error: np.ndarray
    loss_history: np.ndarray
    warm: np.ndarray | None = None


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
    start_weights: np.ndarray | torch.Tensor | None = None,
    recheck: bool = False,
    error_samples: int = 0,
    basis: torch.Tensor | None = None,
) -> TTOResult:
    """Find convex-hull embeddings for M ``scenes`` (observations of ``modality``) by minimising the scene loss alone.

    Scenes are optimised ``batch_size`` at a time. Each scene's pixel samples come from its own generator, seeded
    from ``config.seed`` and the scene's content, so its result does not depend on the other scenes of the call.
    ``leave_out (M,)`` removes one training embedding from each scene's hull (leave-one-out fits of the training
    scenes, :func:`nfmp.ood.calibrate`); its weight is then exactly 0.
    ``start_weights (M, N_train)``, convex rows (a previous frame's :attr:`TTOResult.weights`), warm-start each
    scene there instead of at its best training demo (no ranking; ``config.starts`` must be 1): the logits are
    ``log(max(weights, WARM_START_FLOOR))``, whose softmax gives the weights back. ``recheck`` scores the warm
    start and every training demo on ``config.pixels_per_scene`` pixels of each scene (the samples of the ranking)
    and starts a scene from its best demo instead (logit ``config.init_logit``) where that demo's loss is lower:
    after a jump of the scene, the few steps of a warm start would not get there. ``error_samples > 0`` estimates
    each scene's final :attr:`TTOResult.reconstruction_error` on that many samples (drawn with the scene's own
    generator) instead of computing it over every sample: the full-image error of a 128 x 128 scene costs more
    than a few re-planning steps.

    With ``config.objective`` ``blend`` (or ``auto`` on a :attr:`SceneModality.blendable` modality,
    :func:`tto_objective`) the weights are the exact solution of the blend objective (:func:`blend_weights`) on
    ``basis`` (:func:`blend_basis`; computed here when ``None``): no steps, no samples, so ``start_weights`` and
    ``recheck`` do not change them (every scene counts as warm) and ``loss_history`` has one row, the blend
    objective at the solution.
    """
    if error_samples < 0:
        raise ConfigError(f"error_samples must be >= 0 (0: every sample), got {error_samples}")
    if recheck and start_weights is None:
        raise ConfigError("recheck compares a warm start with the training demos; give start_weights too")
    start_logits = None if start_weights is None else _warm_start_logits(start_weights, len(scenes), len(model.embeddings), config)
    if config.starts > len(model.embeddings) - (leave_out is not None):
        raise ConfigError(f"tto.starts is {config.starts} but the model has only {len(model.embeddings)} training scenes to start from")
    if leave_out is not None and len(leave_out) != len(scenes):
        raise ValueError(f"leave_out needs one training index per scene, got {len(leave_out)} for {len(scenes)} scenes")
    if tto_objective(config, modality) == "blend":
        if basis is None:
            basis = blend_basis(model, modality, scenes[0], config)
        return _blend_optimise(model, modality, scenes, config, basis, leave_out, start_logits is not None, error_samples)
    results = [
        _optimise_batch(
            model, modality, scenes[start : start + batch_size], config, show_progress,
            None if leave_out is None else leave_out[start : start + batch_size],
            None if start_logits is None else start_logits[start : start + batch_size],
            recheck,
            error_samples,
        )
        for start in range(0, len(scenes), batch_size)
    ]
    return TTOResult(
        weights=np.concatenate([r.weights for r in results]),
        embeddings=torch.cat([r.embeddings for r in results]),
        reconstruction_error=np.concatenate([r.reconstruction_error for r in results]),
        loss_history=np.concatenate([r.loss_history for r in results], axis=1),
        warm=None if start_logits is None else np.concatenate([r.warm for r in results]),
    )


def _warm_start_logits(weights: np.ndarray | torch.Tensor, count: int, train_count: int, config: TTOConfig) -> torch.Tensor:
    """Logits ``(count, train_count)`` whose softmax is ``weights`` (floored at :data:`WARM_START_FLOOR`), or a
    :class:`ConfigError` naming what is wrong with them."""
    weights = torch.as_tensor(weights).detach().cpu().double()
    if config.starts != 1:
        raise ConfigError(f"a warm start is a single starting point per scene; set tto.starts to 1, not {config.starts}")
    if tuple(weights.shape) != (count, train_count):
        raise ConfigError(f"start_weights must have shape ({count}, {train_count}) (scenes, training scenes), got {tuple(weights.shape)}")
    if not torch.isfinite(weights).all() or (weights < 0).any():
        raise ConfigError("start_weights must be finite and non-negative")
    if not torch.allclose(weights.sum(dim=1), torch.ones(count, dtype=weights.dtype), atol=1e-3):
        raise ConfigError(f"every row of start_weights must sum to 1 (convex weights), got sums {weights.sum(dim=1).tolist()}")
    return weights.clamp_min(WARM_START_FLOOR).log().float()


def _optimise_batch(
    model: NFMP,
    modality: SceneModality,
    scenes: Sequence[Any],
    config: TTOConfig,
    show_progress: bool,
    leave_out: Sequence[int] | None,
    start_logits: torch.Tensor | None = None,
    recheck: bool = False,
    error_samples: int = 0,
) -> TTOResult:
    device = model.embeddings.device
    bank = modality.bank(scenes).to(device)
    digests = [modality.content_digest(scene) for scene in scenes]
    train_codes = model.embeddings.detach()
    hull = torch.zeros(len(scenes), len(train_codes), device=device)  # (M, N_train): 0 inside a scene's hull, -inf outside
    if leave_out is not None:
        hull[torch.arange(len(scenes)), torch.as_tensor(list(leave_out), dtype=torch.long)] = -torch.inf
    autocast = precision_context(device, config.precision, "tto.precision")
    frozen = [p.requires_grad for p in model.parameters()]
    model.requires_grad_(False)
    try:
        if start_logits is None:
            scene_index, logits = _initial_logits(model, modality, bank, config, [_generator(config.seed, "rank", d) for d in digests], hull)
        else:
            scene_index, logits = torch.arange(len(scenes), device=device), start_logits.to(device)
            warm = np.ones(len(scenes), bool)
            if recheck:
                warm = _recheck(model, modality, bank, config, [_generator(config.seed, "rank", d) for d in digests], hull, logits)
        generators = [_generator(config.seed, f"start {s}", d) for s in range(config.starts) for d in digests]
        rows = [row.clone().requires_grad_(True) for row in logits.split(1)]  # one optimised tensor per start
        hull_rows = hull.repeat(config.starts, 1).split(1)
        optimizer = torch.optim.Adam(rows, lr=config.lr)
        history = np.zeros((config.steps, len(scene_index)))
        for step in tqdm(range(config.steps), desc="test-time optimisation", disable=not show_progress, unit="step"):
            mask = _tto_mask(step, config, model)
            coords, targets = bank.sample_each(scene_index, config.pixels_per_scene, generators)
            with autocast():
                per_scene = _scene_losses(model, modality, coords, targets, _hull_embeddings(rows, hull_rows, train_codes)[1], mask).float()
            optimizer.zero_grad(set_to_none=True)
            per_scene.sum().backward()
            optimizer.step()
            history[step] = per_scene.detach().cpu().numpy()
    finally:
        for param, flag in zip(model.parameters(), frozen):
            param.requires_grad_(flag)
    with torch.no_grad():
        weights, embeddings = _hull_embeddings(rows, hull_rows, train_codes)
    errors = _final_errors(model, modality, bank, scene_index, embeddings, config, digests, error_samples)
    best = errors.reshape(config.starts, len(scenes)).argmin(axis=0) * len(scenes) + np.arange(len(scenes))
    return TTOResult(weights[best].cpu().numpy(), embeddings[best], errors[best], history[:, best], None if start_logits is None else warm)


BLEND_SUM_WEIGHT = 10.0
"""Weight of the sum-to-one row of the blend's non-negative least squares, relative to the mean norm of the
basis' columns: a weight sum off by 1 % costs as much as a tenth of a whole scene left unexplained, so the
solution sums to 1 within about 1e-4 before it is normalised."""


def blend_basis(model: NFMP, modality: SceneModality, scene: Any, config: TTOConfig) -> torch.Tensor:
    """The ``blend`` objective's basis ``(N_train, F)`` float64: each training embedding's scene, rendered on the
    whole sample grid of ``scene`` (any scene the model takes) and turned into features by
    ``modality.blend_features`` (blur ``config.blur``). Computed once per model and scene size, and reused for
    every scene (:class:`Replanner` keeps it)."""
    _check_blendable(modality)
    codes = model.embeddings.detach()
    coords, _ = modality.bank([scene]).everything(0)
    with torch.no_grad(), precision_context(codes.device, config.precision, "tto.precision")():
        values = torch.cat([_render(model, coords.to(codes.device), code[None]) for code in codes])
    return modality.blend_features(values.float(), modality.signature(scene), config.blur).double().cpu()


def tto_objective(config: TTOConfig, modality: SceneModality) -> str:
    """The objective ``config.objective`` names for scenes of ``modality``: ``auto`` is ``blend`` where the
    modality is :attr:`SceneModality.blendable` (RGB images) and ``field`` elsewhere; ``blend`` on another
    modality raises :class:`ConfigError`."""
    if config.objective == "auto":
        return "blend" if modality.blendable else "field"
    if config.objective == "blend":
        _check_blendable(modality)
    return config.objective


def _check_blendable(modality: SceneModality) -> None:
    if not modality.blendable:
        raise ConfigError(f"tto.objective 'blend' needs scenes on one grid (rgb images); the {modality.name!r} scene modality has none: use 'field' or 'auto'")


def _render(model: NFMP, coords: torch.Tensor, embedding: torch.Tensor, chunk: int = 16384) -> torch.Tensor:
    """The scene field at ``coords (1, P, d)`` for one ``embedding (1, k)``: ``(1, P, c)``, ``chunk`` samples at a time."""
    return torch.cat([model.scene(coords[:, start : start + chunk], embedding)[0] for start in range(0, coords.shape[1], chunk)], dim=1)


def blend_weights(basis: np.ndarray, target: np.ndarray, allowed: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Convex weights ``(N,)`` whose blend of ``basis (N, F)`` rows is closest to ``target (F,)`` in least
    squares, only the ``allowed (N,)`` rows taking weight (default all), and the mean squared error of that blend.

    Non-negative least squares (Lawson-Hanson, exact) with the sum-to-one constraint as an extra row of weight
    :data:`BLEND_SUM_WEIGHT`, then normalised.
    """
    allowed = np.ones(len(basis), bool) if allowed is None else np.asarray(allowed, bool)
    columns = basis[allowed].T
    row = BLEND_SUM_WEIGHT * float(np.linalg.norm(columns, axis=0).mean())
    solution, _ = nnls(np.vstack([columns, np.full((1, columns.shape[1]), row)]), np.append(target, row), maxiter=50 * columns.shape[1])
    weights = np.zeros(len(basis))
    weights[allowed] = solution / solution.sum() if solution.sum() > 0 else 1.0 / allowed.sum()
    return weights, float(((weights @ basis - target) ** 2).mean())


def _blend_optimise(
    model: NFMP,
    modality: SceneModality,
    scenes: Sequence[Any],
    config: TTOConfig,
    basis: torch.Tensor,
    leave_out: Sequence[int] | None,
    warm_started: bool,
    error_samples: int,
) -> TTOResult:
    """:func:`test_time_optimise` with the ``blend`` objective, one scene at a time (each result is its own)."""
    if basis.shape[0] != len(model.embeddings):
        raise ConfigError(f"the blend basis has {basis.shape[0]} rows but the model has {len(model.embeddings)} training embeddings")
    device = model.embeddings.device
    signature = modality.signature(scenes[0])
    bank = modality.bank(scenes)
    rows, losses = [], []
    for index in range(len(scenes)):
        target = modality.blend_features(bank.everything(index)[1], signature, config.blur).double()[0].numpy()
        allowed = np.ones(len(basis), bool)
        if leave_out is not None:
            allowed[leave_out[index]] = False
        weights, loss = blend_weights(basis.numpy(), target, allowed)
        rows.append(weights)
        losses.append(loss)
    weights = torch.from_numpy(np.stack(rows)).float().to(device)
    codes = model.embeddings.detach()
    embeddings = torch.cat([row[None] @ codes for row in weights])  # one row at a time, as _hull_embeddings
    digests = [modality.content_digest(scene) for scene in scenes]
    errors = _final_errors(model, modality, bank.to(device), torch.arange(len(scenes), device=device), embeddings, config, digests, error_samples)
    return TTOResult(weights.cpu().numpy(), embeddings, errors, np.array([losses]), np.ones(len(scenes), bool) if warm_started else None)


def _final_errors(
    model: NFMP,
    modality: SceneModality,
    bank: SceneBank,
    scene_index: torch.Tensor,
    embeddings: torch.Tensor,
    config: TTOConfig,
    digests: list[bytes],
    error_samples: int,
) -> np.ndarray:
    """:attr:`TTOResult.reconstruction_error` ``(B,)`` of ``embeddings (B, k)`` for scenes ``scene_index (B,)`` of
    ``bank`` (start-major when there are several starts per scene): over every sample, or estimated on
    ``error_samples`` samples drawn with each scene's own generator (one per start, from ``digests``)."""
    with torch.no_grad():
        if not error_samples:
            return scene_reconstruction_error(model, modality, bank, embeddings, scene_index)
        starts = len(scene_index) // len(digests)
        generators = [_generator(config.seed, f"error {s}", d) for s in range(starts) for d in digests]
        coords, targets = bank.sample_each(scene_index, error_samples, generators)
        return _scene_losses(model, modality, coords, targets, embeddings, ALL_BANDS).cpu().numpy()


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
    losses = _sample_losses(model, modality, bank, config, generators, [code.expand(count, -1) for code in codes])  # (M, N_train)
    ranked = (losses - hull).argsort(dim=1)[:, : config.starts]  # (M, starts); a left-out embedding ranks last
    logits[torch.arange(len(logits)), ranked.T.reshape(-1)] = config.init_logit
    return scene_index, logits


def _sample_losses(
    model: NFMP, modality: SceneModality, bank: SceneBank, config: TTOConfig, generators: list[torch.Generator], codes: list[torch.Tensor]
) -> torch.Tensor:
    """The scene loss ``(M, C)`` of each of the M scenes of ``bank`` under each of ``codes`` (C of ``(M, k)``, one
    embedding per scene), all bands open, on ``config.pixels_per_scene`` samples drawn with each scene's generator."""
    coords, targets = bank.sample_each(torch.arange(len(bank), device=codes[0].device), config.pixels_per_scene, generators)
    with torch.no_grad():
        return torch.stack([_scene_losses(model, modality, coords, targets, code, ALL_BANDS) for code in codes], dim=1)


def _recheck(
    model: NFMP, modality: SceneModality, bank: SceneBank, config: TTOConfig, generators: list[torch.Generator], hull: torch.Tensor, logits: torch.Tensor
) -> np.ndarray:
    """Move each warm start ``logits (M, N_train)`` (in place) to its best training demo inside ``hull`` where that
    demo explains the scene better on samples of ``generators``; returns ``(M,)`` bool, the starts left warm."""
    codes = model.embeddings.detach()
    warm_codes = torch.softmax(logits + hull, dim=1) @ codes
    losses = _sample_losses(model, modality, bank, config, generators, [warm_codes, *[code.expand(len(bank), -1) for code in codes]])
    demo_losses, demos = (losses[:, 1:] - hull).min(dim=1)  # a left-out embedding is never the best
    moved = demo_losses < losses[:, 0]
    logits[moved] = 0.0
    logits[moved, demos[moved]] = config.init_logit
    return (~moved).cpu().numpy()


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
        return run.modality.export(field, list(signature or run.dataset.scene_signature))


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
    steps = run.dataset.trajectory_steps if steps is None else steps
    if steps < 2:
        raise ConfigError(f"need at least 2 time steps, got {steps}")
    run.modality.check_compatible(scenes, run.dataset.scene_signature, "scene")
    result = test_time_optimise(run.model, run.modality, scenes, tto or run.config.tto, show_progress=show_progress)
    return _decoded(run, scenes, result, steps, init)


def _decoded(run: TrainedRun, scenes: Sequence[Any], result: TTOResult, steps: int, init: np.ndarray | None = None) -> Prediction:
    """The motions of M ``scenes`` at ``steps`` time steps from their TTO ``result``, with the out-of-distribution verdict."""
    solutions, times = decode_motion(run.model, result.embeddings, steps, init)
    calibration = run.calibration
    verdict = None if calibration is None else calibration.judge(run.modality, scenes, result.reconstruction_error)
    return Prediction(best_trajectories(solutions), times, result, solutions, verdict)


@dataclass(frozen=True)
class ReplanConfig:
    """How a :class:`Replanner` follows a scene that moves between frames (defaults measured in BENCHMARKS.md,
    "Re-planning at camera rate").

    Attributes:
        steps: TTO steps of a warm frame: Adam from the previous frame's hull weights, all bands open.
        pixels_per_scene: pixels sampled per warm step.
        lr: Adam's learning rate on a warm frame (each frame's Adam starts afresh, so its first steps move every
            logit by about ``lr``).
        recheck: before each warm frame, score the previous weights and every training demo on the frame
            (``pixels_per_scene`` pixels, :func:`test_time_optimise` ``recheck``) and start from the best demo where
            it explains the frame better, with the same few steps, for scenes that jump: the previous weights would
            take many frames to follow. Off by default: on a smoothly moving box it restarted 5-8 % of the frames
            from a demo, which the few steps do not refine as well as the previous weights.
        error_pixels: pixels the frame's reconstruction error (and so the out-of-distribution verdict) is
            estimated on (0: every pixel, as a cold TTO does; at 128 x 128 that costs about 20 ms, half the budget).

    The defaults (10 steps of 512 pixels at lr 0.05) follow a box moving 2 mm a frame on peg-in-hole within 3 %
    of a cold TTO's joint error; 5 steps or 256 pixels lag behind it (14 % and more).
    """

    steps: int = 10
    pixels_per_scene: int = 512
    lr: float = 0.05
    recheck: bool = False
    error_pixels: int = 2048

    def __post_init__(self) -> None:
        if self.steps < 1 or self.pixels_per_scene < 1 or not self.lr > 0 or self.error_pixels < 0:
            raise ConfigError(
                "replan steps and pixels_per_scene must be >= 1, lr > 0 and error_pixels >= 0, "
                f"got {self.steps}, {self.pixels_per_scene}, {self.lr} and {self.error_pixels}"
            )


@dataclass
class ReplanFrame:
    """One frame planned by a :class:`Replanner`.

    Attributes:
        prediction: the frame's :class:`Prediction` (M = 1).
        seconds: wall time of :meth:`Replanner.plan` for it: TTO, decoding and the out-of-distribution verdict.
        start: ``cold`` (the first frame after a reset: the run's TTO), ``warm`` (from the previous frame's
            weights) or ``demo`` (the recheck found a training demo that explains it better and started there).
    """

    prediction: Prediction
    seconds: float
    start: str

    @property
    def trajectory(self) -> np.ndarray:
        """``(T, n)`` the frame's best trajectory."""
        return self.prediction.trajectories[0]


class Replanner:
    """Plans the motion of every frame of a moving scene at camera rate.

    The first frame (and the first after :meth:`reset`) gets a cold TTO, the run's ``tto`` config; each later frame
    starts from the previous frame's hull weights (:func:`test_time_optimise` ``start_weights``), or from a better
    training demo (``config.recheck``), and takes ``config.steps`` steps of ``config.pixels_per_scene`` pixels. The
    motion is decoded as :func:`predict` does. With the ``blend`` objective every frame is solved exactly, on a
    basis rendered once at the first frame, so warm and cold frames give the same weights (each frame's
    reconstruction error is still estimated on ``config.error_pixels``).
    """

    def __init__(self, run: TrainedRun, config: ReplanConfig | None = None, time_steps: int | None = None) -> None:
        self.run, self.config = run, config or ReplanConfig()
        self.time_steps = run.dataset.trajectory_steps if time_steps is None else time_steps
        if self.time_steps < 2:
            raise ConfigError(f"need at least 2 time steps, got {self.time_steps}")
        self.warm_tto = dataclasses.replace(
            run.config.tto, steps=self.config.steps, pixels_per_scene=self.config.pixels_per_scene, lr=self.config.lr, anneal_until=0.0, starts=1
        )
        self._basis: torch.Tensor | None = None  # (N_train, F) the blend objective's basis, from the first frame
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame: the next one is planned cold."""
        self._weights: np.ndarray | None = None  # (1, N_train) the previous frame's hull weights

    def plan(self, scene: Any) -> ReplanFrame:
        """Plan one frame ``scene`` (an observation of the run's scene modality, e.g. an ``(H, W, 3)`` image)."""
        started = time.perf_counter()
        run, scenes = self.run, [scene]
        run.modality.check_compatible(scenes, run.dataset.scene_signature, "scene")
        if tto_objective(run.config.tto, run.modality) == "blend" and self._basis is None:
            self._basis = blend_basis(run.model, run.modality, scene, run.config.tto)
        if self._weights is None:
            result = test_time_optimise(run.model, run.modality, scenes, run.config.tto, basis=self._basis)
        else:
            result = test_time_optimise(
                run.model, run.modality, scenes, self.warm_tto, start_weights=self._weights, recheck=self.config.recheck,
                error_samples=self.config.error_pixels, basis=self._basis,
            )
        self._weights = result.weights
        prediction = _decoded(run, scenes, result, self.time_steps)
        start = "cold" if result.warm is None else "warm" if result.warm[0] else "demo"
        return ReplanFrame(prediction, time.perf_counter() - started, start)
