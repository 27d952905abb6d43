"""The CNMP baselines behind the :class:`~nfmp.methods.base.Method` interface: what the variants share
(:class:`_CNMPMethod`: standardisation, fitting, prediction, checkpointing) and the registered variants, which
differ in their conditioning."""

from __future__ import annotations

import time
from abc import abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np
import torch
from torch import nn

from nfmp.checkpoint import load_module_state
from nfmp.data import DemonstrationSet
from nfmp.device import resolve_device
from nfmp.errors import CheckpointError, ConfigError, DatasetError
from nfmp.methods.base import (
    Method,
    normalise_task_parameters,
    register,
    require_task_parameters,
    require_tensor,
)
from nfmp.methods.cnmp.config import CCNMP_PRESETS, CNMP_PRESETS, CNMPConfig, pinned_presets
from nfmp.methods.cnmp.encoders import ImageEncoder, image_normalisation
from nfmp.methods.cnmp.network import CNMP
from nfmp.methods.cnmp.training import CNMPTrainer
from nfmp.methods.prediction import MethodPrediction
from nfmp.metrics import joint_error

_MIN_TRAJECTORY_SCALE = 1e-3
_PREDICT_BATCH = 64


class _CNMPMethod(Method):
    """Training, model selection, prediction and checkpointing shared by the CNMP variants.

    Subclasses say what the conditioning is: :meth:`_conditioner` builds its encoder, :meth:`_dataset_condition`
    and :meth:`_predict_condition` turn a dataset or prediction inputs into the conditioner's input ``(N, ...)``.
    """

    family = "cnmp"
    presets: ClassVar[dict[str, CNMPConfig]] = CNMP_PRESETS
    pinned: ClassVar[dict[str, object]] = {}
    """Options a named variant fixes (e.g. the NFMP paper's definition of a baseline); other values are refused."""

    def __init__(self, config: CNMPConfig | None = None) -> None:
        super().__init__(config)
        wrong = {key: value for key, value in self.pinned.items() if getattr(self.config, key) != value}
        if wrong:
            raise ConfigError(f"{self.name} is defined by {self.pinned}; got {wrong} (use another method for those)")
        self.model: CNMP | None = None
        self.trajectory_mean = torch.zeros(0)
        self.trajectory_scale = torch.ones(0)
        self.start = torch.zeros(0)
        self.varying = torch.ones(0, dtype=torch.bool)
        """``(n,)`` the columns the network learns; the others never vary in the training data and are predicted as
        their constant (a Gaussian likelihood on a constant column pulls its deviation to ``min_std`` and lets its
        gradient swamp the others': measured on peg-in-hole's tool poses, whose six rotation columns are constant,
        BENCHMARKS.md "Tool space")."""

    @abstractmethod
    def _check_dataset(self, dataset: DemonstrationSet) -> None:
        """Refuse a dataset the conditioning cannot use."""

    @abstractmethod
    def _conditioner(self) -> tuple[nn.Module, int]:
        """The conditioning encoder for the fitted dataset and its output size."""

    @abstractmethod
    def _dataset_condition(self, dataset: DemonstrationSet) -> torch.Tensor:
        """The conditioner's input for every demo of ``dataset``: ``(N, ...)``."""

    @abstractmethod
    def _predict_condition(self, scenes: np.ndarray | None, task_parameters: np.ndarray | None) -> torch.Tensor:
        """The conditioner's input for M new scenes: ``(M, ...)``."""

    def requested_motion_space(self) -> str:
        return self.config.motion_space

    def _build(self) -> CNMP:
        """A fresh network for the fitted dataset, kept as :attr:`model`."""
        conditioner, cond_dim = self._conditioner()
        self.model = CNMP(conditioner, cond_dim, int(self.varying.sum()), self.config)
        return self.model


    def fit(
        self,
        dataset: DemonstrationSet,
        run_dir: Path,
        *,
        seed: int = 0,
        device: str = "cpu",
        show_progress: bool = True,
        monitor: Callable[[int, _CNMPMethod], None] | None = None,
    ) -> dict:
        """Train with the config's budget and selection (:class:`CNMPConfig`) and save into ``run_dir``.

        ``monitor(step, self)``, when given, runs every ``validate_every`` steps of the run that gives the final
        weights (and after its last step), with the model as it is at that step: the learning-curve hook of
        ``benchmarks/bench_cnmp_curves.py``. It must not train the model.

        Returns ``{"selection", "steps", "best_step", "history", "seconds", "seed", "device"}``: ``steps`` trained
        for the final weights, ``history`` the ``[step, error]`` of the training demos predicted from their start
        (mean joint error in the dataset's units, radians for joint angles). ``validation`` selection adds
        ``best_validation_error``, ``selection_steps`` (run on the split before it stopped), ``refit``,
        ``validation_demos`` and ``validation_history``.
        """
        config = self.config
        dataset = self._begin_fit(dataset, run_dir, config.trajectory_steps)
        self._check_dataset(dataset)
        started = time.perf_counter()
        target_device = resolve_device(device)
        raw = dataset.trajectories(config.trajectory_steps)  # (N, T, n)
        # Standardisation from every demo: only scale constants, no targets, reach the selection run.
        self.trajectory_mean = torch.from_numpy(raw.mean(axis=(0, 1))).float()
        spread = raw.std(axis=(0, 1))
        self.trajectory_scale = torch.from_numpy(np.maximum(spread, _MIN_TRAJECTORY_SCALE)).float()
        self.start = torch.from_numpy(raw[:, 0].mean(axis=0)).float()
        self.varying = torch.from_numpy(spread >= _MIN_TRAJECTORY_SCALE if (spread >= _MIN_TRAJECTORY_SCALE).any() else np.ones(len(spread), bool))
        standardised = (torch.from_numpy(raw).float() - self.trajectory_mean) / self.trajectory_scale
        trajectories = standardised[..., self.varying].to(target_device)
        condition = self._dataset_condition(dataset).to(target_device)
        every_demo = np.arange(len(dataset))

        def error_of(index: np.ndarray) -> float:
            predicted = self._predict_tensor(condition[torch.from_numpy(index).to(target_device)], config.trajectory_steps)
            return float(joint_error(predicted, raw[index]).mean())

        history: list[list[float]] = []

        def checkpoint(step: int, last: int) -> bool:
            """Record the training demos' error (and call ``monitor``) every ``validate_every`` steps."""
            if step % config.validate_every == 0 or step == last:
                history.append([step, error_of(every_demo)])
                if monitor is not None:
                    monitor(step, self)
            return False


        self.training = {"selection": config.selection}
        trainer = CNMPTrainer(config, self._build, trajectories, condition, seed, target_device, self.name, show_progress)
        if config.selection == "validation":
            selection = trainer.select_by_validation(error_of, checkpoint)
            self.training.update(
                best_validation_error=selection.best_error,
                selection_steps=selection.selection_steps,
                refit=config.refit,
                validation_demos=[self._fitted().demo_names[i] for i in selection.validation_index],
                validation_history=selection.history,
            )
            steps = selection.best_step
        else:
            steps = trainer.train(every_demo, config.steps, checkpoint)
        self.model = self.model.cpu().eval().requires_grad_(False)
        self.training.update(
            steps=steps, best_step=steps, history=history, seconds=time.perf_counter() - started, seed=seed, device=device
        )
        self.save(run_dir)
        return self.training

    @torch.no_grad()
    def _predict_tensor(self, condition: torch.Tensor, steps: int) -> np.ndarray:
        """Mean trajectories ``(M, steps, n)`` float64 in the dataset's units for conditioner inputs ``(M, ...)``,
        conditioned on the start configuration only."""
        model = self.model
        device = next(model.parameters()).device
        was_training = model.training
        model.eval()
        start = ((self.start - self.trajectory_mean) / self.trajectory_scale)[self.varying].to(device)
        times = torch.linspace(0.0, 1.0, steps, device=device)
        chunks = []
        for begin in range(0, len(condition), _PREDICT_BATCH):
            part = condition[begin : begin + _PREDICT_BATCH].to(device)
            count = len(part)
            obs_t = torch.zeros(count, 1, device=device)
            obs_q = start.expand(count, 1, -1)
            obs_mask = torch.ones(count, 1, dtype=torch.bool, device=device)
            mean, _ = model(part, obs_t, obs_q, obs_mask, times.expand(count, -1))
            full = self.trajectory_mean.expand(count, steps, -1).clone()
            full[..., self.varying] = mean.cpu() * self.trajectory_scale[self.varying] + self.trajectory_mean[self.varying]
            chunks.append(full)
        model.train(was_training)
        return torch.cat(chunks).double().numpy()


    def predict_motion(
        self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int, *, show_progress: bool = False
    ) -> MethodPrediction:
        """Mean trajectories ``(M, steps, n)`` conditioned on the scenes' conditioning and the start configuration."""
        if self.model is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        if steps < 2:
            raise ConfigError(f"steps must be >= 2, got {steps}")
        return MethodPrediction.single_valued(self._predict_tensor(self._predict_condition(scenes, task_parameters), steps))

    def _tensors(self) -> dict[str, torch.Tensor]:
        tensors = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        tensors.update(trajectory_mean=self.trajectory_mean, trajectory_scale=self.trajectory_scale, start=self.start, varying=self.varying)
        return tensors

    def _restore(self, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> None:
        self.trajectory_mean = require_tensor(tensors, "trajectory_mean", where)
        self.trajectory_scale = require_tensor(tensors, "trajectory_scale", where)
        self.start = require_tensor(tensors, "start", where)
        # a run from before constant columns were held out learned every column
        self.varying = tensors.get("varying", torch.ones(len(self.trajectory_mean), dtype=torch.bool))
        if self.varying.shape != self.trajectory_mean.shape or self.varying.dtype != torch.bool:
            raise CheckpointError(where, f"its tensor 'varying' must be bool of shape {tuple(self.trajectory_mean.shape)}, got {self.varying.dtype} {tuple(self.varying.shape)}")
        self._build()
        load_module_state(self.model, tensors, "model.", where)
        self.model.eval().requires_grad_(False)


@register
class TPCNMP(_CNMPMethod):
    """CNMP conditioned on the task parameters (normalised to [-1, 1] with the training bounds)."""

    name = "tp-cnmp"
    label = "TP-CNMP"
    cost_rank = 2

    def _check_dataset(self, dataset: DemonstrationSet) -> None:
        require_task_parameters(dataset, self.name)

    def _conditioner(self) -> tuple[nn.Module, int]:
        return nn.Identity(), len(self._fitted().task_parameter_bounds)

    def _normalised(self, values: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(normalise_task_parameters(values, self._fitted().task_parameter_bounds)).float()

    def _dataset_condition(self, dataset: DemonstrationSet) -> torch.Tensor:
        return self._normalised(dataset.task_parameter_matrix())

    def _predict_condition(self, scenes: np.ndarray | None, task_parameters: np.ndarray | None) -> torch.Tensor:
        return self._normalised(self._check_task_parameters(task_parameters, scenes))


@register
class TPCNMPEncoderOnly(TPCNMP):
    """TP-CNMP as the NFMP paper defines it: the task parameters in the encoder observations only, never in the
    decoder's target queries."""

    name = "tp-cnmp-encoder"
    label = "TP-CNMP, encoder-only (NFMP paper)"
    pinned: ClassVar[dict[str, object]] = {"condition_decoder": False}
    presets: ClassVar[dict[str, CNMPConfig]] = pinned_presets(CNMP_PRESETS, pinned)


@register
class CCNMP(_CNMPMethod):
    """CNMP conditioned on a CNN embedding of the scene image, trained end to end."""

    name = "c-cnmp"
    label = "C-CNMP"
    presets: ClassVar[dict[str, CNMPConfig]] = CCNMP_PRESETS
    scene_modalities = ("rgb",)
    cost_rank = 1

    def __init__(self, config: CNMPConfig | None = None) -> None:
        super().__init__(config)
        self.pixel_mean: torch.Tensor | None = None
        self.pixel_scale: torch.Tensor | None = None

    def _check_dataset(self, dataset: DemonstrationSet) -> None:
        height, width = dataset.demos[0].scene.shape[:2]
        if min(height, width) < ImageEncoder.min_size:
            raise DatasetError(
                "training dataset",
                f"c-cnmp needs images of at least {ImageEncoder.min_size}x{ImageEncoder.min_size} pixels, got {width}x{height}",
            )

    def _conditioner(self) -> tuple[nn.Module, int]:
        if self.pixel_mean is None:  # restoring: the checkpoint's buffers replace these
            height, width, channels = self._fitted().scene_signature
            self.pixel_mean, self.pixel_scale = torch.zeros(channels, height, width), torch.ones(())
        encoder = ImageEncoder(self.pixel_mean, self.pixel_scale, self.config.image_encoder)
        return encoder, encoder.out_dim

    def _dataset_condition(self, dataset: DemonstrationSet) -> torch.Tensor:
        images = _images(dataset.scenes())
        self.pixel_mean, self.pixel_scale = image_normalisation(images, self.config.image_normalisation)
        return images

    def _predict_condition(self, scenes: np.ndarray | None, task_parameters: np.ndarray | None) -> torch.Tensor:
        return _images(self._stacked_scenes(scenes))


@register
class CCNMPPaperEncoder(CCNMP):
    """C-CNMP as the NFMP paper defines it: its DCGAN-style scene CNN, the image code in the encoder only."""

    name = "c-cnmp-dcgan"
    label = "C-CNMP, DCGAN encoder (NFMP paper)"
    pinned: ClassVar[dict[str, object]] = {"image_encoder": "dcgan", "condition_decoder": False}
    presets: ClassVar[dict[str, CNMPConfig]] = pinned_presets(CCNMP_PRESETS, pinned)


def _images(scenes: np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 -> ``(N, 3, H, W)`` float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(scenes)).permute(0, 3, 1, 2).float() / 255.0
