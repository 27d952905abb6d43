"""Training: the joint scene-motion loss, the schedule, logging, atomic checkpoints and exact resume.

The loss is the scene modality's loss plus the motion modality's loss plus the deformation and embedding
regularisers (:class:`nfmp.config.LossWeights`). The run folder's layout is :mod:`nfmp.runs`'. :func:`train` is
the one place a run is made: it trains (:class:`Trainer`), calibrates the out-of-distribution flag
(:func:`nfmp.calibration.calibrate`) and writes the model, once, in that order.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm.auto import tqdm

from nfmp.auto import resolved_for_training, resolved_tool_space
from nfmp.calibration import calibrate
from nfmp.checkpoint import load_module_state, save_checkpoint
from nfmp.config import Config
from nfmp.data import DatasetSummary, DemonstrationSet
from nfmp.device import precision_context, resolve_device
from nfmp.errors import CheckpointError, ConfigError
from nfmp.model import NFMP, ModelSpec
from nfmp.ood import Calibration, calibration_state
from nfmp.runs import (
    LOG_FILE,
    MODEL_FILE,
    STATE_FILE,
    check_run_folder,
    read_state,
    stamped,
    write_run,
    write_run_json,
)
from nfmp.scenes import SCENE_MODALITIES, SceneBank
from nfmp.scenes.centroid import reading_state


@dataclass
class TrainResult:
    """What a run reports: the final losses and timing.

    Attributes:
        run_dir: the run folder.
        steps: optimiser steps trained so far (all of them once the run is complete).
        final_losses: the loss terms of the last step trained by this call (empty when it trained none).
        seconds: wall time of this call's training steps.
        training: the training info :func:`train` wrote with the model (``steps``, ``best_step``, ``seconds``,
            ``final_losses``, ``seed``, ``device``); empty from :meth:`Trainer.run`, which writes no model.
    """

    run_dir: Path
    steps: int
    final_losses: dict[str, float]
    seconds: float
    training: dict = dataclasses.field(default_factory=dict)


def build_model(config: Config, dataset: DemonstrationSet) -> NFMP:
    """A fresh model for ``dataset`` (``config`` resolved by :func:`nfmp.auto.resolved_config`), seeded by
    ``train.seed``."""
    torch.manual_seed(config.train.seed)
    modality = SCENE_MODALITIES.lookup(dataset.scene_modality)
    return NFMP(config.model, ModelSpec(len(dataset), modality.coord_dim, modality.value_dim, dataset.num_joints))


class Trainer:
    """Trains NFMP on a dataset into a run folder; :meth:`run` can resume an interrupted run exactly.

    :meth:`run` trains and writes the training state; the model itself is written by :meth:`save_model`, which
    :func:`train` calls once the run is complete, after calibrating it. With ``model.motion_space`` resolving to
    ``tool`` (:func:`nfmp.auto.resolved_motion_space`) the motion field learns the demos' tool poses
    (:attr:`tool_space`, kept in the run's metadata); the run's dataset summary stays the dataset's own.
    """

    def __init__(self, dataset: DemonstrationSet, config: Config, run_dir: str | os.PathLike, device: str = "cpu") -> None:
        config.validate()
        dataset.validate("training dataset")
        if len(dataset) == 1:
            warnings.warn("the training dataset has one scene: test-time optimisation can only return its motion", stacklevel=2)
        config, self.reading, self.scenes = resolved_for_training(config, dataset)
        """:attr:`reading`: the training scenes' centroids (:class:`nfmp.scenes.centroid.CentroidReading`), kept by the
        run, ``None`` for a modality without them or scenes without a centroid; :attr:`scenes`: the training scenes as
        the run learns them (:func:`nfmp.scenes.alignment.as_trained`)."""
        if config.tto.objective == "centroid" and self.reading is None:
            raise ConfigError(
                "tto.objective 'centroid' needs every training scene to differ from the others' pixelwise median somewhere (each has a centroid of "
                "changed pixels); these do not: use 'blend' or 'auto'"
            )
        self.dataset = dataset
        self.config = config
        self.run_dir = Path(run_dir)
        self.device = resolve_device(device)
        self.tool_space = resolved_tool_space(config.model.motion_space, dataset)
        learned = dataset if self.tool_space is None else self.tool_space.learned_dataset(dataset)
        self.model = build_model(config, learned).to(self.device)
        self.bank: SceneBank = self.model.scene_modality.bank(self.scenes).to(self.device)
        self.motion_targets = self.model.motion_field.prepare([d.trajectories for d in learned.demos], config.train, self.device)
        self.optimizer = torch.optim.Adam(
            [
                {"params": self.model.network_parameters(), "lr": config.train.lr_networks},
                {"params": [self.model.embeddings], "lr": config.train.lr_embeddings},
            ]
        )
        self.generator = torch.Generator().manual_seed(config.train.seed)
        self.autocast = precision_context(self.device, config.train.precision, "train.precision")
        self.step = 0
        self.total_steps = config.train.optimiser_steps(len(dataset))
        """Optimiser steps of the whole run (:meth:`nfmp.config.TrainConfig.optimiser_steps`)."""
        self.schedule_steps = self.total_steps
        """The run length the coarse-to-fine schedule is laid out for: :attr:`total_steps`, or the original length of
        a run resumed with a larger ``train.steps`` (its schedule keeps its course; the extra steps train with every
        band open)."""
        self.meta = {
            "method": "nfmp",
            "config": config.to_dict(),
            "spec": self.model.spec.to_dict(),
            "dataset": DatasetSummary.of(dataset, config.train.trajectory_steps).to_dict(),
            **({"tool_space": self.tool_space.state()} if self.tool_space is not None else {}),
        }

    def losses(self, demo_index: torch.Tensor, progress: float) -> dict[str, torch.Tensor]:
        """The weighted loss terms for the demos ``demo_index (B,)`` at training progress ``progress``."""
        train = self.config.train
        mask = self.model.schedule.at(progress)
        coords, targets = self.bank.sample(demo_index, train.pixels_per_scene, self.generator)
        z = self.model.embeddings[demo_index]
        with self.autocast():
            values, offsets = self.model.scene(coords, z, mask)
            motion = self.model.motion_field.loss(z, self.motion_targets, demo_index, mask, self.generator)
        terms = {
            "motion": motion.float(),
            "scene": self.model.scene_modality.loss(values.float(), targets).mean(),
            "deformation": (offsets.float() ** 2).sum(-1).mean(),
            "embedding": (z**2).sum(-1).mean(),
        }
        weights = train.weights
        terms["loss"] = (
            weights.motion * terms["motion"]
            + weights.scene * terms["scene"]
            + weights.deformation * terms["deformation"]
            + weights.embedding * terms["embedding"]
        )
        return terms

    def _demo_batch(self) -> torch.Tensor:
        """The demos of this step ``(B,)``: all of them, or the next ``demos_per_step`` of a stream of shuffled
        passes over the dataset (pass ``p`` shuffled by a generator seeded with ``(train.seed, p)``, so that every
        demo is trained on equally often and a resumed run draws what the uninterrupted one would)."""
        count = len(self.dataset)
        per_step = self.config.train.demos_per_step
        if per_step == 0 or per_step >= count:
            return torch.arange(count, device=self.device)
        start = self.step * per_step
        passes = range(start // count, (start + per_step - 1) // count + 1)
        stream = torch.cat([torch.randperm(count, generator=torch.Generator().manual_seed(self.config.train.seed * 1_000_003 + p)) for p in passes])
        offset = start - passes[0] * count
        return stream[offset : offset + per_step].to(self.device)

    def lr_scale(self, progress: float) -> float:
        """The factor on both learning rates at training ``progress`` (``train.final_lr_fraction``): 1 until every
        band is open, then a cosine down to ``final_lr_fraction`` at the end of the schedule (and after it, for
        extra steps)."""
        decay, open_at = self.config.train.final_lr_fraction, self.config.model.open_bands_at
        if decay == 1.0 or progress <= open_at:
            return 1.0
        phase = min((progress - open_at) / (1.0 - open_at), 1.0)
        return decay + (1.0 - decay) * 0.5 * (1.0 + math.cos(math.pi * phase))

    def train_step(self) -> dict[str, float]:
        """One optimisation step; returns the loss terms as floats."""
        progress = self.step / self.schedule_steps
        terms = self.losses(self._demo_batch(), progress)
        self.optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        scale = self.lr_scale(progress)
        for group, lr in zip(self.optimizer.param_groups, (self.config.train.lr_networks, self.config.train.lr_embeddings)):
            group["lr"] = lr * scale
        self.optimizer.step()
        self.step += 1
        return {k: float(v.detach()) for k, v in terms.items()}

    def run(self, resume: bool = False, show_progress: bool = True, stop_after: int | None = None) -> TrainResult:
        """Train to :attr:`total_steps` (or stop early after ``stop_after`` steps, for tests of resume), writing the
        training state every ``train.checkpoint_every`` steps and at the last; the model is :meth:`save_model`'s."""
        self._prepare_folder(resume)
        total = self.total_steps
        last = total if stop_after is None else min(total, stop_after)
        writer = _TensorBoard(self.run_dir)
        started = time.perf_counter()
        losses: dict[str, float] = {}
        with open(self.run_dir / LOG_FILE, "a") as log, tqdm(
            total=total, initial=self.step, desc="train", disable=not show_progress, unit="step"
        ) as bar:
            while self.step < last:
                step_start = time.perf_counter()
                losses = self.train_step()
                record = {"step": self.step, **losses, "open_bands": self.model.schedule.at(self.step / self.schedule_steps).open_bands, "step_s": time.perf_counter() - step_start}
                log.write(json.dumps(record) + "\n")
                writer.add(losses, self.step)
                bar.update(1)
                if self.step % 10 == 0 or self.step == last:
                    bar.set_postfix(loss=f"{losses['loss']:.4g}", scene=f"{losses['scene']:.3g}", motion=f"{losses['motion']:.3g}")
                if self.step % self.config.train.checkpoint_every == 0 or self.step == last:
                    log.flush()
                    self.save_state()
        writer.close()
        return TrainResult(self.run_dir, self.step, losses, time.perf_counter() - started)

    def _prepare_folder(self, resume: bool) -> None:
        check_run_folder(self.run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        state_path = self.run_dir / STATE_FILE
        if resume:
            if not state_path.exists():
                raise CheckpointError(state_path, "--resume was given but there is no checkpoint to resume from")
            self.load_state(state_path)
            _truncate_log(self.run_dir / LOG_FILE, self.step)
        else:
            if state_path.exists() or (self.run_dir / MODEL_FILE).exists():
                raise CheckpointError(self.run_dir, "already holds a run; pass --resume to continue it or choose a new --out")
            (self.run_dir / LOG_FILE).write_text("")
        write_run_json(self.run_dir, self.meta)

    def save_model(self, calibration: Calibration | None, training: dict) -> None:
        """Write the final weights (no optimiser state), their out-of-distribution ``calibration`` (``None``: none),
        the training scenes' centroid reading and the ``training`` info (under ``"training"``) to ``model.safetensors``."""
        extra, entries = calibration_state(calibration)
        centroid_tensors, centroid_entries = reading_state(self.reading)
        tensors = {f"model.{k}": v for k, v in self.model.state_dict().items()} | extra | centroid_tensors
        meta = {**self.meta, "training": training, "kind": "model", "step": self.step, "schedule_steps": self.schedule_steps}
        write_run(self.run_dir, tensors, meta | entries | centroid_entries)

    def save_state(self) -> None:
        """Write the full training state to ``checkpoint.safetensors``."""
        tensors = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        tensors.update(_optimizer_tensors(self.optimizer, self.model))
        tensors["rng.sampling"] = self.generator.get_state()
        meta = {**self.meta, "kind": "training-state", "step": self.step, "schedule_steps": self.schedule_steps}
        save_checkpoint(self.run_dir / STATE_FILE, tensors, stamped(meta))

    def load_state(self, path: Path) -> None:
        tensors, meta = read_state(path)
        if meta.get("kind") != "training-state":
            raise CheckpointError(path, "not a training-state checkpoint")
        saved, step = meta.get("config"), int(meta.get("step", 0))
        changes = _differences(saved, json.loads(json.dumps(self.meta["config"])))  # as stored: tuples are lists
        extended = [c for c in changes if c.startswith("train.steps:")]
        if len(changes) > len(extended):
            raise CheckpointError(
                path, f"was written with another configuration ({', '.join(changes)}); resume with the same options (only train.steps may grow)"
            )
        if extended and self.total_steps < step:
            raise CheckpointError(
                path, f"has already trained {step} optimiser steps; to continue it, train.steps must give at least {step} (now {self.total_steps})"
            )
        if meta.get("dataset") != self.meta["dataset"]:
            raise CheckpointError(path, "was trained on a different dataset")
        load_module_state(self.model, tensors, "model.", str(path))
        _load_optimizer_tensors(self.optimizer, self.model, tensors, str(path))
        if "rng.sampling" not in tensors:
            raise CheckpointError(path, "has no sampler RNG state")
        self.generator.set_state(tensors["rng.sampling"])
        self.step = step
        self.schedule_steps = int(meta.get("schedule_steps", saved["train"]["steps"]))


def train(
    dataset: DemonstrationSet,
    config: Config,
    run_dir: str | os.PathLike,
    device: str = "cpu",
    resume: bool = False,
    show_progress: bool = True,
) -> TrainResult:
    """Train NFMP on ``dataset`` into ``run_dir`` (see :class:`Trainer`; ``resume`` continues or extends a run from
    its training state; a complete run is calibrated and written again), then calibrate the out-of-distribution
    flag on the training scenes (:func:`nfmp.calibration.calibrate`) and write the model with it and the training
    info (:attr:`TrainResult.training`), once."""
    trainer = Trainer(dataset, config, run_dir, device)
    result = trainer.run(resume=resume, show_progress=show_progress)  # to the last step: the run is complete
    model = trainer.model.eval()
    result.training = {
        "steps": result.steps,
        "best_step": result.steps,  # NFMP keeps its last weights
        "seconds": result.seconds,
        "final_losses": result.final_losses,
        "seed": trainer.config.train.seed,
        "device": device,
    }
    calibration = calibrate(model, trainer.scenes, trainer.config.tto, reading=trainer.reading)
    trainer.save_model(calibration, result.training)
    return result


def _optimizer_tensors(optimizer: torch.optim.Optimizer, model: torch.nn.Module) -> dict[str, torch.Tensor]:
    names = {id(p): n for n, p in model.named_parameters()}
    tensors = {}
    for group in optimizer.param_groups:
        for param in group["params"]:
            for key, value in optimizer.state.get(param, {}).items():
                tensors[f"optimizer.{names[id(param)]}.{key}"] = value if torch.is_tensor(value) else torch.tensor(value)
    return tensors


def _load_optimizer_tensors(optimizer: torch.optim.Optimizer, model: torch.nn.Module, tensors: dict, where: str) -> None:
    names = {id(p): n for n, p in model.named_parameters()}
    state = optimizer.state_dict()
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for index, param in enumerate(params):
        prefix = f"optimizer.{names[id(param)]}."
        entry = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix) and "." not in k[len(prefix):]}
        if entry:
            state["state"][index] = entry
    try:
        optimizer.load_state_dict(state)
    except (ValueError, KeyError, RuntimeError) as err:
        raise CheckpointError(where, f"optimizer state does not match the model ({err})") from None


def _differences(saved: object, given: object, prefix: str = "") -> list[str]:
    """``option: saved -> given`` for every option of two config dicts that differs (nested names dotted)."""
    if isinstance(saved, dict) and isinstance(given, dict):
        keys = list(dict.fromkeys([*saved, *given]))
        return [d for k in keys for d in _differences(saved.get(k), given.get(k), f"{prefix}{k}.")]
    return [] if saved == given else [f"{prefix[:-1]}: {saved!r} -> {given!r}"]


def _truncate_log(path: Path, step: int) -> None:
    """Keep the log lines up to ``step``; a line cut short by a crash (not valid JSON) is dropped."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict) and record.get("step", step + 1) <= step:
            kept.append(line)
    path.write_text("".join(line + "\n" for line in kept))


class _TensorBoard:
    """Mirrors the losses to TensorBoard when the ``tensorboard`` package is installed; otherwise does nothing."""

    def __init__(self, run_dir: Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            self.writer = None
        else:
            self.writer = SummaryWriter(str(run_dir / "tensorboard"))

    def add(self, losses: dict[str, float], step: int) -> None:
        if self.writer is not None:
            for key, value in losses.items():
                self.writer.add_scalar(f"train/{key}", value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
