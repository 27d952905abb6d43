"""The diffusion baselines behind the :class:`~nfmp.methods.base.Method` interface: what both share
(:class:`DiffusionMethod`: normalisation, fitting, sampling, modes, checkpointing) and the registered methods, which
differ in the scene encoder (``diffusion-policy``: images, ``diffusion-policy-3d``: surface points)."""

from __future__ import annotations

import hashlib
import time
from abc import abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np
import torch
from torch import nn

from nfmp.checkpoint import load_module_state
from nfmp.config import with_overrides
from nfmp.data import DemonstrationSet, resample_trajectory
from nfmp.device import resolve_device
from nfmp.errors import CheckpointError, ConfigError
from nfmp.methods.base import Method, register, require_tensor
from nfmp.methods.diffusion.config import INFERENCE_OPTIONS, PRESETS, DiffusionPolicyConfig
from nfmp.methods.diffusion.encoders import PointEncoder, ResNetKeypointEncoder, prepared_images, random_crops, surface_points
from nfmp.methods.diffusion.network import DiffusionPolicyNetwork
from nfmp.methods.diffusion.schedule import group_modes, sample
from nfmp.methods.diffusion.training import TrainingData, train
from nfmp.methods.prediction import MethodPrediction
from nfmp.metrics import joint_error
from nfmp.motions import MotionSolutions
from nfmp.seeding import content_generator

MIN_RANGE = 1e-3
"""A column whose training range is below this is predicted as its constant: min-max normalisation would blow its
rounding noise up to the full [-1, 1] range (peg-in-hole's tool poses have six constant rotation columns)."""


class DiffusionMethod(Method):
    """Fitting, prediction and checkpointing shared by the diffusion baselines.

    Subclasses say what the scene encoder is: :meth:`_encoder` builds it, :meth:`_scene_inputs` turns scenes into
    its input ``(N, ...)`` and :meth:`_augment` is its training augmentation.

    Attributes:
        network: the fitted :class:`DiffusionPolicyNetwork` (its EMA weights), ``None`` before.
        low, high: ``(n,)`` each column's training minimum and maximum (normalisation to [-1, 1]).
        start: ``(n,)`` the mean start configuration of the training trajectories, which prediction conditions on.
        varying: ``(n,)`` bool, the columns the network learns (:data:`MIN_RANGE`).
    """

    family = "diffusion"
    presets: ClassVar[dict[str, DiffusionPolicyConfig]] = PRESETS
    cost_rank = 1
    samples_modes = True

    def __init__(self, config: DiffusionPolicyConfig | None = None) -> None:
        super().__init__(config)
        self.network: DiffusionPolicyNetwork | None = None
        self.low = torch.zeros(0)
        self.high = torch.ones(0)
        self.start = torch.zeros(0)
        self.varying = torch.ones(0, dtype=torch.bool)

    @abstractmethod
    def _encoder(self) -> tuple[nn.Module, int]:
        """A fresh scene encoder and its feature count."""

    @abstractmethod
    def _scene_inputs(self, scenes: Sequence[Any]) -> torch.Tensor:
        """The encoder's inputs ``(N, ...)`` for N scenes of the method's modality (already checked)."""

    def _augment(self, inputs: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """The encoder's view of inputs ``(B, ...)``: augmented with ``generator`` in training, as they are at
        prediction (``None``)."""
        return inputs

    def requested_motion_space(self) -> str:
        return self.config.motion_space

    def check_device(self, device: str) -> None:
        resolve_device(device)

    def _build(self) -> DiffusionPolicyNetwork:
        encoder, features = self._encoder()
        self.network = DiffusionPolicyNetwork(encoder, features, int(self.varying.sum()), self.config)
        return self.network

    def _normalised(self, trajectories: np.ndarray) -> torch.Tensor:
        """``(..., n)`` in the learned space -> the varying columns in [-1, 1], ``(..., d)`` float32."""
        low, high = self.low.double().numpy(), self.high.double().numpy()
        scaled = 2.0 * (trajectories - low) / np.where(high > low, high - low, 1.0) - 1.0
        return torch.from_numpy(scaled[..., self.varying.numpy()]).float()

    def _denormalised(self, normalised: torch.Tensor) -> np.ndarray:
        """``(..., d)`` -> ``(..., n)`` float64 in the learned space, the constant columns at their value."""
        low, high = self.low.double(), self.high.double()
        full = ((low + high) / 2).expand(*normalised.shape[:-1], -1).clone()
        full[..., self.varying] = (normalised.double().cpu() + 1.0) / 2.0 * (high - low)[self.varying] + low[self.varying]
        return full.numpy()

    def fit(
        self,
        dataset: DemonstrationSet,
        run_dir: Path,
        *,
        seed: int = 0,
        device: str = "cpu",
        show_progress: bool = True,
        monitor: Callable[[int, DiffusionMethod], None] | None = None,
    ) -> dict:
        """Train for the config's ``steps`` and save into ``run_dir``.

        ``monitor(step, self)``, when given, runs every ``validate_every`` steps and after the last with the EMA
        of the weights as :attr:`network` (the learning-curve hook of ``benchmarks/bench_cnmp_curves.py``); it must not
        train the model.

        Returns ``{"steps", "best_step", "history", "seconds", "seed", "device"}``, ``history`` the ``[step, error]``
        of the training demos predicted from the mean start (mean joint error in the learned space's units).
        """
        config = self.config
        dataset = self._begin_fit(dataset, run_dir, config.trajectory_steps)
        started = time.perf_counter()
        target = resolve_device(device)
        raw = dataset.trajectories(config.trajectory_steps)  # (N, T, n)
        low, high = raw.min(axis=(0, 1)), raw.max(axis=(0, 1))
        varying = high - low >= MIN_RANGE
        self.low, self.high = torch.from_numpy(low), torch.from_numpy(high)
        self.varying = torch.from_numpy(varying if varying.any() else np.ones(len(low), bool))
        self.start = torch.from_numpy(raw[:, 0].mean(axis=0))
        normalised = self._normalised(raw)
        scenes = dataset.scene_list()
        inputs = self._scene_inputs(scenes)
        data = TrainingData(normalised.to(target), normalised[:, 0].to(target), inputs.to(target), self._augment)
        history: list[list[float]] = []
        self.training = {"seed": seed}  # the checks' predictions draw their noise for this run's seed

        def on_check(step: int, average: DiffusionPolicyNetwork) -> None:
            self.network = average
            predicted = self.predict_motion(scenes, None, config.trajectory_steps).trajectories
            history.append([step, float(joint_error(predicted, raw).mean())])
            if monitor is not None:
                monitor(step, self)

        network = train(self._build, data, config, seed, self.name, show_progress, on_check)
        self.network = network.cpu().eval().requires_grad_(False)
        self.training = {
            "steps": config.steps, "best_step": config.steps, "history": history,
            "seconds": time.perf_counter() - started, "seed": seed, "device": device,
        }  # fmt: skip
        self.save(run_dir)
        return self.training

    def configure_inference(self, assignments: list[str]) -> None:
        """Change the sampling options (:data:`~nfmp.methods.diffusion.config.INFERENCE_OPTIONS`:
        ``sampling_steps``, ``samples``, ``mode_distance``, ``sampling_seed``) of a fitted run."""
        for assignment in assignments:
            key = assignment.partition("=")[0].strip()
            if key not in INFERENCE_OPTIONS:
                raise ConfigError(f"{self.name} can change only {', '.join(INFERENCE_OPTIONS)} at prediction, not {key!r}")
        self.config = with_overrides(self.config, assignments)

    def to_device(self, device: str) -> None:
        if self.network is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        self.network.to(resolve_device(device))

    @torch.no_grad()
    def predict_motion(
        self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int, *, show_progress: bool = False
    ) -> MethodPrediction:
        """``config.samples`` trajectories per scene sampled from the scene and the mean start configuration
        (task parameters are not used), from noise seeded by ``sampling_seed``, the run's training seed and the
        scene's content (a scene gets the same samples alone or among others, anywhere in ``scenes``; two seeds
        of a benchmark draw different noise, so their spread includes the sampler's), grouped into modes when
        there are several (the most populated first, cost ``1 - share of the samples``), resampled from the
        trained horizon to ``steps``."""
        if self.network is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        if steps < 2:
            raise ConfigError(f"steps must be >= 2, got {steps}")
        config, network = self.config, self.network
        device = next(network.parameters()).device
        inputs = self._augment(self._scene_inputs(self._check_scenes(scenes)), None)
        start = self._normalised(self.start.numpy()).to(device).unsqueeze(0)
        dims, horizon = int(self.varying.sum()), config.trajectory_steps
        purpose = f"sampling, run seed {int(self.training.get('seed', 0))}"
        drawn = []
        for scene in inputs:
            # one scene at a time, its noise seeded from its content: its samples do not depend on the scenes
            # predicted with it (neither through the noise nor through how a batch rounds)
            digest = hashlib.sha256(scene.numpy().tobytes()).digest()
            cond = network.condition(scene.unsqueeze(0).to(device), start).expand(config.samples, -1)
            generator = content_generator(config.sampling_seed, purpose, digest)
            drawn.append(sample(network, cond, horizon, dims, config, generator).cpu().numpy())
        grid = np.linspace(0.0, 1.0, horizon)
        solutions = []
        for scene in drawn:
            members, shares = group_modes(scene, config.mode_distance) if config.samples > 1 else ([np.array([0])], np.ones(1))
            modes = self._denormalised(torch.from_numpy(np.stack([scene[m].mean(axis=0) for m in members])))
            solutions.append(MotionSolutions(np.stack([resample_trajectory(grid, mode, steps) for mode in modes]), 1.0 - shares))
        best = np.stack([solution.best for solution in solutions])
        return MethodPrediction(best, np.linspace(0.0, 1.0, steps), solutions)

    def _tensors(self) -> dict[str, torch.Tensor]:
        tensors = {f"network.{k}": v for k, v in self.network.state_dict().items()}
        tensors.update(low=self.low, high=self.high, start=self.start, varying=self.varying)
        return tensors

    def _restore(self, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> None:
        self.low, self.high = require_tensor(tensors, "low", where), require_tensor(tensors, "high", where)
        self.start, self.varying = require_tensor(tensors, "start", where), require_tensor(tensors, "varying", where)
        columns = len(self.low)
        for key in ("low", "high", "start", "varying"):
            tensor = getattr(self, key)
            if tensor.shape != (columns,) or (tensor.dtype == torch.bool) != (key == "varying"):
                raise CheckpointError(where, f"its tensor {key!r} has {tensor.dtype} of shape {tuple(tensor.shape)}, expected {columns} values")
        self._build()
        load_module_state(self.network, tensors, "network.", where)
        self.network.eval().requires_grad_(False)


@register
class DiffusionPolicy(DiffusionMethod):
    """Diffusion Policy (Chi et al., RSS 2023) over the whole trajectory, conditioned on the scene image."""

    name = "diffusion-policy"
    label = "Diffusion Policy"
    scene_modalities = ("rgb",)

    def _encoder(self) -> tuple[nn.Module, int]:
        config = self.config
        return ResNetKeypointEncoder(config.resnet_width, config.keypoints, config.scene_features), config.scene_features

    def _scene_inputs(self, scenes: Sequence[Any]) -> torch.Tensor:
        return prepared_images(np.stack([np.asarray(scene) for scene in scenes]), self.config.image_size)

    def _augment(self, inputs: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        return random_crops(inputs, self.config.crop_size, generator)


@register
class DiffusionPolicy3D(DiffusionMethod):
    """3D Diffusion Policy (Ze et al., RSS 2024) over the whole trajectory, conditioned on points of the scene's
    surface."""

    name = "diffusion-policy-3d"
    label = "DP3"
    scene_modalities = ("sdf",)

    def _encoder(self) -> tuple[nn.Module, int]:
        return PointEncoder(self.config.scene_features), self.config.scene_features

    def _scene_inputs(self, scenes: Sequence[Any]) -> torch.Tensor:
        return torch.stack([surface_points(s.points, s.distances, s.bounds, self.config.points) for s in scenes])
