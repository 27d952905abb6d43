"""Test-time optimisation (TTO) on the convex hull of the training embeddings.

TTO freezes the networks and, for each new scene, finds convex weights ``w (N_train,)`` so that
``z = w @ Z_train`` explains the scene; the motion is then decoded from ``z`` (:mod:`nfmp.predict`). Two objectives:

- ``field`` (the paper's): Adam on logits ``a (N_train,)``, ``w = softmax(a)``, minimising the scene field's loss
  at ``z``. Many scenes are optimised together in one batch: each scene's loss is summed (not averaged) so that
  every scene's gradient, and with Adam its whole trajectory, is independent of the others in the batch, and each
  scene draws its samples from its own generator seeded from its content, so that its result does not depend on its
  place in the input.
- ``blend``: the exact convex blend of the training embeddings' rendered scenes closest to the scene's blurred
  image (non-negative least squares, :func:`blend_weights`), for modalities on one grid (RGB images).
- ``centroid``: the nearest convex combination of the training scenes whose centroids of changed pixels average to
  the scene's (:class:`nfmp.scenes.centroid.CentroidReading`, kept by the run), RGB images too; a scene whose
  change is not one patch of a size the training scenes showed is read by the blend.

The scenes come as a :class:`nfmp.scenes.batch.SceneBatch` (or a plain sequence, made into one), encoded once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from nfmp.blend import blend_basis, blend_weights
from nfmp.config import AUTO, TTOConfig
from nfmp.device import precision_context
from nfmp.errors import ConfigError
from nfmp.fields import ALL_BANDS, BandMask
from nfmp.model import NFMP
from nfmp.scenes import SceneBank
from nfmp.scenes.batch import SceneBatch
from nfmp.scenes.centroid import CentroidReading
from nfmp.seeding import content_generator

WARM_START_FLOOR = 1e-6
"""Smallest weight a warm start (:func:`test_time_optimise` ``start_weights``) keeps: its logit is log(1e-6) =
-13.8, where a zero weight would be -inf and could never grow back."""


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


def test_time_optimise(
    model: NFMP,
    scenes: SceneBatch | Sequence[Any],
    config: TTOConfig,
    batch_size: int = 32,
    show_progress: bool = False,
    leave_out: Sequence[int | Sequence[int]] | None = None,
    start_weights: np.ndarray | torch.Tensor | None = None,
    recheck: bool = False,
    error_samples: int = 0,
    basis: torch.Tensor | None = None,
    reading: CentroidReading | None = None,
) -> TTOResult:
    """Find convex-hull embeddings for M ``scenes`` (a batch, or observations of the model's scene modality) by
    minimising the scene loss alone.

    Scenes are optimised ``batch_size`` at a time. Each scene's pixel samples come from its own generator, seeded
    from ``config.seed`` and the scene's content, so its result does not depend on the other scenes of the call.
    ``leave_out (M,)`` removes a training embedding (or several: a collection of indices) from each scene's hull
    (leave-one-out fits of the training scenes, :func:`nfmp.calibration.calibrate`); their weights are then exactly 0.
    ``start_weights (M, N_train)``, convex rows (a previous frame's :attr:`TTOResult.weights`), warm-start each
    scene there instead of at its best training demo (no ranking; ``config.starts`` must be 1): the logits are
    ``log(max(weights, WARM_START_FLOOR))``, whose softmax gives the weights back. ``recheck`` scores the warm
    start and every training demo on ``config.pixels_per_scene`` pixels of each scene (the samples of the ranking)
    and starts a scene from its best demo instead (logit ``config.init_logit``) where that demo's loss is lower:
    after a jump of the scene, the few steps of a warm start would not get there. ``error_samples > 0`` estimates
    each scene's final :attr:`TTOResult.reconstruction_error` on that many samples (drawn with the scene's own
    generator) instead of computing it over every sample: the full-image error of a 128 x 128 scene costs more
    than a few re-planning steps.

    ``config.objective`` is ``field``, ``blend`` or ``centroid`` (``auto`` is resolved when a run is trained or
    read, :func:`nfmp.auto.resolved_config`, and refused here). With ``blend`` the weights are the exact solution
    of the blend objective (:func:`blend_weights`) on ``basis`` (:func:`blend_basis`; computed here when ``None``):
    no steps, no samples, so ``start_weights`` and ``recheck`` do not change them (every scene counts as warm) and
    ``loss_history`` has one row, the blend objective at the solution. ``centroid`` likewise, from the training
    scenes' ``reading`` (required; :meth:`CentroidReading.weights`), its loss the squared distance of the
    centroids (shares of the image); a scene without a readable centroid takes the blend's weights on ``basis``.
    """
    batch = SceneBatch.of(model.scene_modality, scenes)
    if error_samples < 0:
        raise ConfigError(f"error_samples must be >= 0 (0: every sample), got {error_samples}")
    if recheck and start_weights is None:
        raise ConfigError("recheck compares a warm start with the training demos; give start_weights too")
    start_logits = None if start_weights is None else _warm_start_logits(start_weights, len(batch), len(model.embeddings), config)
    if leave_out is not None and len(leave_out) != len(batch):
        raise ValueError(f"leave_out needs one training index (or collection of them) per scene, got {len(leave_out)} for {len(batch)} scenes")
    leave_out = None if leave_out is None else [np.atleast_1d(np.asarray(left, dtype=np.intp)) for left in leave_out]
    left = 0 if leave_out is None else max(len(indices) for indices in leave_out)
    if config.starts > len(model.embeddings) - left:
        raise ConfigError(f"tto.starts is {config.starts} but the model has only {len(model.embeddings) - left} training scenes to start from")
    if config.objective == AUTO:
        raise ConfigError("tto.objective 'auto' is resolved when a run is trained or read (nfmp.auto.resolved_config); give 'field', 'blend' or 'centroid'")
    if config.objective == "centroid":
        if reading is None:
            raise ConfigError(
                "tto.objective 'centroid' needs the training scenes' centroids, which this run does not keep (trained before nfmp had them, "
                "or on scenes without one): use 'blend', or retrain"
            )
        return _centroid_optimise(model, batch, config, reading, basis, leave_out, start_logits is not None, error_samples)
    if config.objective == "blend":
        if basis is None:
            basis = blend_basis(model, batch, config)
        return _blend_optimise(model, batch, config, basis, leave_out, start_logits is not None, error_samples)
    results = [
        _optimise_batch(
            model, batch, range(start, min(start + batch_size, len(batch))), config, show_progress,
            None if leave_out is None else leave_out[start : start + batch_size],
            None if start_logits is None else start_logits[start : start + batch_size],
            recheck,
            error_samples,
        )
        for start in range(0, len(batch), batch_size)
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
    batch: SceneBatch,
    rows: range,
    config: TTOConfig,
    show_progress: bool,
    leave_out: Sequence[np.ndarray] | None,
    start_logits: torch.Tensor | None = None,
    recheck: bool = False,
    error_samples: int = 0,
) -> TTOResult:
    """The ``field`` objective for the scenes ``rows`` of ``batch`` (B of them), optimised together."""
    device = model.embeddings.device
    bank = batch.bank_on(device)
    digests = batch.digests[rows.start : rows.stop]
    count = len(rows)
    scenes = torch.arange(rows.start, rows.stop, device=device)  # (B,) the rows' scenes in the batch's bank
    train_codes = model.embeddings.detach()
    hull = torch.zeros(count, len(train_codes), device=device)  # (B, N_train): 0 inside a scene's hull, -inf outside
    for row, indices in enumerate(leave_out or []):
        hull[row, torch.as_tensor(indices, dtype=torch.long)] = -torch.inf
    autocast = precision_context(device, config.precision, "tto.precision")
    frozen = [p.requires_grad for p in model.parameters()]
    model.requires_grad_(False)
    try:
        if start_logits is None:
            scene_index, logits = _initial_logits(model, bank, scenes, config, [content_generator(config.seed, "rank", d) for d in digests], hull)
        else:
            scene_index, logits = scenes, start_logits.to(device)
            warm = np.ones(count, bool)
            if recheck:
                warm = _recheck(model, bank, scenes, config, [content_generator(config.seed, "rank", d) for d in digests], hull, logits)
        generators = [content_generator(config.seed, f"start {s}", d) for s in range(config.starts) for d in digests]
        optimised = [row.clone().requires_grad_(True) for row in logits.split(1)]  # one optimised tensor per start
        hull_rows = hull.repeat(config.starts, 1).split(1)
        optimizer = torch.optim.Adam(optimised, lr=config.lr)
        history = np.zeros((config.steps, len(scene_index)))
        for step in tqdm(range(config.steps), desc="test-time optimisation", disable=not show_progress, unit="step"):
            mask = _tto_mask(step, config, model)
            coords, targets = bank.sample_each(scene_index, config.pixels_per_scene, generators)
            with autocast():
                per_scene = _scene_losses(model, coords, targets, _hull_embeddings(optimised, hull_rows, train_codes)[1], mask).float()
            optimizer.zero_grad(set_to_none=True)
            per_scene.sum().backward()
            optimizer.step()
            history[step] = per_scene.detach().cpu().numpy()
    finally:
        for param, flag in zip(model.parameters(), frozen):
            param.requires_grad_(flag)
    with torch.no_grad():
        weights, embeddings = _hull_embeddings(optimised, hull_rows, train_codes)
    errors = _final_errors(model, bank, scene_index, embeddings, config, digests, error_samples)
    best = errors.reshape(config.starts, count).argmin(axis=0) * count + np.arange(count)
    return TTOResult(weights[best].cpu().numpy(), embeddings[best], errors[best], history[:, best], None if start_logits is None else warm)


def _blend_optimise(
    model: NFMP,
    batch: SceneBatch,
    config: TTOConfig,
    basis: torch.Tensor,
    leave_out: Sequence[np.ndarray] | None,
    warm_started: bool,
    error_samples: int,
) -> TTOResult:
    """:func:`test_time_optimise` with the ``blend`` objective, one scene at a time (each result is its own)."""
    if basis.shape[0] != len(model.embeddings):
        raise ConfigError(f"the blend basis has {basis.shape[0]} rows but the model has {len(model.embeddings)} training embeddings")
    rows, losses = [], []
    for index, target in enumerate(batch.blend_targets(config.blur, config.features)):
        allowed = np.ones(len(basis), bool)
        if leave_out is not None:
            allowed[leave_out[index]] = False
        weights, loss = blend_weights(basis.numpy(), target, allowed)
        rows.append(weights)
        losses.append(loss)
    return _solved(model, batch, config, np.stack(rows), losses, warm_started, error_samples)


def _centroid_optimise(
    model: NFMP,
    batch: SceneBatch,
    config: TTOConfig,
    reading: CentroidReading,
    basis: torch.Tensor | None,
    leave_out: Sequence[np.ndarray] | None,
    warm_started: bool,
    error_samples: int,
) -> TTOResult:
    """:func:`test_time_optimise` with the ``centroid`` objective, one scene at a time; scenes without a centroid
    by the blend (its ``basis`` rendered only if one needs it)."""
    if len(reading.centroids) != len(model.embeddings):
        raise ConfigError(f"the centroid reading has {len(reading.centroids)} training scenes but the model has {len(model.embeddings)} training embeddings")
    centroids = reading.scene_centroids(batch.stacked)
    rows, losses = [], []
    for index, centroid in enumerate(centroids):
        allowed = np.ones(len(reading.centroids), bool)
        if leave_out is not None:
            allowed[leave_out[index]] = False
        if np.isnan(centroid).any():
            basis = blend_basis(model, batch, config) if basis is None else basis
            weights, loss = blend_weights(basis.numpy(), batch.blend_targets(config.blur, config.features)[index], allowed)
        else:
            weights, loss = reading.weights(centroid, allowed)
        rows.append(weights)
        losses.append(loss)
    return _solved(model, batch, config, np.stack(rows), losses, warm_started, error_samples)


def _solved(
    model: NFMP, batch: SceneBatch, config: TTOConfig, weights: np.ndarray, losses: list[float], warm_started: bool, error_samples: int
) -> TTOResult:
    """The result of an exactly solved objective: ``weights (M, N_train)`` and each scene's objective ``losses``,
    with the embeddings and reconstruction errors they give."""
    device = model.embeddings.device
    rows = torch.from_numpy(weights).float().to(device)
    codes = model.embeddings.detach()
    embeddings = torch.cat([row[None] @ codes for row in rows])  # one row at a time, as _hull_embeddings
    scenes = torch.arange(len(batch), device=device)
    errors = _final_errors(model, batch.bank_on(device), scenes, embeddings, config, batch.digests, error_samples)
    return TTOResult(rows.cpu().numpy(), embeddings, errors, np.array([losses]), np.ones(len(batch), bool) if warm_started else None)


def _final_errors(
    model: NFMP,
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
            return scene_reconstruction_error(model, bank, embeddings, scene_index)
        starts = len(scene_index) // len(digests)
        generators = [content_generator(config.seed, f"error {s}", d) for s in range(starts) for d in digests]
        coords, targets = bank.sample_each(scene_index, error_samples, generators)
        return _scene_losses(model, coords, targets, embeddings, ALL_BANDS).cpu().numpy()


def _hull_embeddings(rows: list[torch.Tensor], hull: Sequence[torch.Tensor], codes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Convex weights ``(B, N_train)`` from logit ``rows`` (B of ``(1, N_train)``) inside ``hull`` (B of ``(1,
    N_train)``, 0 or -inf), and the embeddings ``(B, k)`` they give over ``codes (N_train, k)``; one row at a time,
    like :func:`_scene_losses`."""
    weights = [torch.softmax(row + inside, dim=1) for row, inside in zip(rows, hull)]
    return torch.cat(weights), torch.cat([w @ codes for w in weights])


def _scene_losses(model: NFMP, coords: torch.Tensor, targets: torch.Tensor, embeddings: torch.Tensor, mask: BandMask) -> torch.Tensor:
    """The scene loss ``(B,)`` of ``embeddings (B, k)`` at samples ``coords (B, P, d)``, ``targets (B, P, c)``, one
    row at a time: batched products round differently with the batch size and Adam amplifies that rounding over a
    TTO, so a batched row would depend on its neighbours."""
    loss = model.scene_modality.loss
    return torch.cat([loss(model.scene(coords[i : i + 1], embeddings[i : i + 1], mask)[0], targets[i : i + 1]) for i in range(len(embeddings))])


def _initial_logits(
    model: NFMP, bank: SceneBank, scenes: torch.Tensor, config: TTOConfig, generators: list[torch.Generator], hull: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Starting points: the ``starts`` training embeddings of its ``hull (B, N_train)`` that best explain each of
    the B scenes ``scenes (B,)`` of ``bank`` (scored on samples drawn with that scene's generator), as boosted logits.

    Returns the bank's scene index of each start ``(starts * B,)`` (start-major) and the logits
    ``(starts * B, N_train)``.
    """
    count, codes = len(scenes), model.embeddings.detach()
    logits = torch.zeros(config.starts * count, codes.shape[0], device=codes.device)
    scene_index = scenes.repeat(config.starts)
    if config.init == "uniform":
        if config.starts != 1:
            raise ConfigError("tto.init 'uniform' has a single starting point; set tto.starts to 1")
        return scene_index, logits
    losses = _sample_losses(model, bank, scenes, config, generators, [code.expand(count, -1) for code in codes])  # (B, N_train)
    ranked = (losses - hull).argsort(dim=1)[:, : config.starts]  # (B, starts); a left-out embedding ranks last
    logits[torch.arange(len(logits)), ranked.T.reshape(-1)] = config.init_logit
    return scene_index, logits


def _sample_losses(
    model: NFMP, bank: SceneBank, scenes: torch.Tensor, config: TTOConfig, generators: list[torch.Generator], codes: list[torch.Tensor]
) -> torch.Tensor:
    """The scene loss ``(B, C)`` of each of the B scenes ``scenes (B,)`` of ``bank`` under each of ``codes`` (C of
    ``(B, k)``, one embedding per scene), all bands open, on ``config.pixels_per_scene`` samples drawn with each
    scene's generator."""
    coords, targets = bank.sample_each(scenes.to(codes[0].device), config.pixels_per_scene, generators)
    with torch.no_grad():
        return torch.stack([_scene_losses(model, coords, targets, code, ALL_BANDS) for code in codes], dim=1)


def _recheck(
    model: NFMP,
    bank: SceneBank,
    scenes: torch.Tensor,
    config: TTOConfig,
    generators: list[torch.Generator],
    hull: torch.Tensor,
    logits: torch.Tensor,
) -> np.ndarray:
    """Move each warm start ``logits (B, N_train)`` of the scenes ``scenes (B,)`` of ``bank`` (in place) to its best
    training demo inside ``hull`` where that demo explains the scene better on samples of ``generators``; returns
    ``(B,)`` bool, the starts left warm."""
    codes = model.embeddings.detach()
    warm_codes = torch.softmax(logits + hull, dim=1) @ codes
    losses = _sample_losses(model, bank, scenes, config, generators, [warm_codes, *[code.expand(len(scenes), -1) for code in codes]])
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
    model: NFMP,
    bank: SceneBank,
    embeddings: torch.Tensor,
    scene_index: torch.Tensor | None = None,
    chunk: int = 16384,
    keep: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """The scene loss (the model's scene modality's) of the field with ``embeddings (M, k)`` over every sample of
    the scenes ``scene_index (M,)`` of ``bank`` (default: its first M), or over the samples ``keep`` (M of
    ``(P_scene,)`` bool, each with some ``True``) marks: ``(M,)``."""
    if scene_index is None:
        scene_index = torch.arange(len(embeddings))
    errors = []
    with torch.no_grad():
        for i, scene in enumerate(scene_index.tolist()):
            coords, targets = bank.everything(scene)
            if keep is not None:
                kept = torch.from_numpy(np.flatnonzero(keep[i])).to(coords.device)
                coords, targets = coords[:, kept], targets[:, kept]
            total = 0.0
            for start in range(0, coords.shape[1], chunk):
                values, _ = model.scene(coords[:, start : start + chunk], embeddings[i : i + 1])
                part = targets[:, start : start + chunk]
                total += float(model.scene_modality.loss(values, part)[0]) * part.shape[1]
            errors.append(total / targets.shape[1])
    return np.array(errors)
