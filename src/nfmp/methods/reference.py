"""Reference methods with nothing to train: they store their training data and look up or interpolate it.

- **nearest** (:class:`NearestDemo`): the training trajectory whose scene image is closest in pixel L2.
- **tp-interp** (:class:`TaskParameterInterpolation`): a radial-basis-function interpolator
  (:class:`scipy.interpolate.RBFInterpolator`) from the task parameters, normalised to [-1, 1] with the training
  bounds, to the flattened trajectory. An oracle: it sees the true task parameters, which NFMP never does.
"""

from __future__ import annotations

import time
from abc import abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from scipy.interpolate import RBFInterpolator

from nfmp.data import DemonstrationSet, resample_trajectory
from nfmp.errors import CheckpointError, ConfigError, DatasetError
from nfmp.methods.base import Method, normalise_task_parameters, register, require_task_parameters, require_tensor
from nfmp.methods.prediction import MethodPrediction

RBF_KERNELS = ("thin_plate_spline", "cubic", "quintic", "linear")


@dataclass(frozen=True)
class NearestConfig:
    """``trajectory_steps``: the time resolution at which the training trajectories are stored."""

    preset: str = "paper"
    trajectory_steps: int = 100

    def validate(self) -> None:
        if self.trajectory_steps < 2:
            raise ConfigError("nearest config: trajectory_steps must be >= 2")


@dataclass(frozen=True)
class InterpolationConfig:
    """RBF interpolation: ``kernel`` (one of :data:`RBF_KERNELS`, scale-free so no shape parameter is needed),
    ``smoothing`` (0 interpolates the training demos exactly); trajectories stored at ``trajectory_steps``."""

    preset: str = "paper"
    trajectory_steps: int = 100
    kernel: str = "thin_plate_spline"
    smoothing: float = 0.0

    def validate(self) -> None:
        if self.trajectory_steps < 2:
            raise ConfigError("tp-interp config: trajectory_steps must be >= 2")
        if self.kernel not in RBF_KERNELS:
            raise ConfigError(f"tp-interp config: kernel must be one of {RBF_KERNELS}, got {self.kernel!r}")
        if self.smoothing < 0:
            raise ConfigError("tp-interp config: smoothing must be >= 0")


def _resample_all(trajectories: np.ndarray, steps: int) -> np.ndarray:
    """``(M, T, n)`` on ``linspace(0, 1, T)`` -> ``(M, steps, n)`` on ``linspace(0, 1, steps)``."""
    if steps < 2:
        raise ConfigError(f"steps must be >= 2, got {steps}")
    grid = np.linspace(0.0, 1.0, trajectories.shape[1])
    return np.stack([resample_trajectory(grid, trajectory, steps) for trajectory in trajectories])


class _StoredTrajectories(Method):
    """Keeps the training trajectories ``(N, T, n)`` float64 plus one array of keys ``(N, ...)`` to match against."""

    key_name: ClassVar[str]
    family = "reference"
    deterministic = True

    def __init__(self, config: object = None) -> None:
        super().__init__(config)
        self.trajectories = np.zeros((0, 0, 0))
        self.keys = np.zeros(0)

    def fit(
        self, dataset: DemonstrationSet, run_dir: Path, *, seed: int = 0, device: str = "cpu", show_progress: bool = True
    ) -> dict:
        """Store the training data (``seed``, ``device`` and ``show_progress`` have no effect) and save it."""
        started = time.perf_counter()
        dataset = self._begin_fit(dataset, run_dir, self.config.trajectory_steps)
        self.keys = self._dataset_keys(dataset)
        self.trajectories = dataset.trajectories(self.config.trajectory_steps)
        self._prepare()
        self.training = {"steps": 0, "best_step": 0, "seconds": time.perf_counter() - started, "demos": len(dataset)}
        self.save(run_dir)
        return self.training

    @abstractmethod
    def _dataset_keys(self, dataset: DemonstrationSet) -> np.ndarray:
        """What predictions are matched against, one row per demo: ``(N, ...)``."""

    def _prepare(self) -> None:
        """Build whatever prediction needs from :attr:`keys` and :attr:`trajectories`."""

    def _tensors(self) -> dict[str, torch.Tensor]:
        return {"trajectories": torch.from_numpy(self.trajectories), self.key_name: torch.from_numpy(self.keys)}

    def _restore(self, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> None:
        self.trajectories = require_tensor(tensors, "trajectories", where).numpy()
        self.keys = require_tensor(tensors, self.key_name, where).numpy()
        if len(self.keys) != len(self.trajectories):
            raise CheckpointError(where, f"holds {len(self.keys)} {self.key_name} but {len(self.trajectories)} trajectories")
        self._prepare()


def nearest_scene_indices(train_scenes: np.ndarray, scenes: np.ndarray) -> np.ndarray:
    """For each of ``scenes (M, ...)``, the index of the closest of ``train_scenes (N, ...)`` in L2: ``(M,)`` int."""
    train = train_scenes.reshape(len(train_scenes), -1).astype(np.float64)
    return np.array([((train - scene.reshape(1, -1)) ** 2).sum(axis=1).argmin() for scene in scenes.astype(np.float64)], dtype=np.int64)


@register
class NearestDemo(_StoredTrajectories):
    """Returns the trajectory of the training demo whose scene is closest in pixel L2 (ties: the first)."""

    name = "nearest"
    label = "nearest demo"
    presets: ClassVar[dict[str, NearestConfig]] = {"demo": NearestConfig(preset="demo"), "paper": NearestConfig()}
    key_name = "scenes"

    def _dataset_keys(self, dataset: DemonstrationSet) -> np.ndarray:
        return dataset.scenes()

    def nearest(self, scenes: np.ndarray) -> np.ndarray:
        """Index of the closest training scene for each of ``scenes (M, H, W, 3)``: ``(M,)`` int."""
        return nearest_scene_indices(self.keys, self._stacked_scenes(scenes))

    def predict_motion(
        self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int, *, show_progress: bool = False
    ) -> MethodPrediction:
        """The nearest training demo's trajectory per scene, resampled to ``steps``: ``(M, steps, n)``."""
        return MethodPrediction.single_valued(_resample_all(self.trajectories[self.nearest(scenes)], steps))


@register
class TaskParameterInterpolation(_StoredTrajectories):
    """RBF interpolation of the flattened training trajectories over the normalised task parameters."""

    name = "tp-interp"
    label = "TP-interp (oracle)"
    presets: ClassVar[dict[str, InterpolationConfig]] = {"demo": InterpolationConfig(preset="demo"), "paper": InterpolationConfig()}
    key_name = "task_parameters"

    def __init__(self, config: InterpolationConfig | None = None) -> None:
        super().__init__(config)
        self.interpolator: RBFInterpolator | None = None

    def _dataset_keys(self, dataset: DemonstrationSet) -> np.ndarray:
        require_task_parameters(dataset, self.name)
        return normalise_task_parameters(dataset.task_parameter_matrix(), self._fitted().task_parameter_bounds)

    def _prepare(self) -> None:
        count = len(self.trajectories)
        try:
            self.interpolator = RBFInterpolator(
                self.keys, self.trajectories.reshape(count, -1), kernel=self.config.kernel, smoothing=self.config.smoothing
            )
        except (ValueError, np.linalg.LinAlgError) as err:
            raise DatasetError(
                "training dataset", f"cannot interpolate {count} demos over {self.keys.shape[1]} task parameter(s): {err}"
            ) from None

    def predict_motion(
        self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int, *, show_progress: bool = False
    ) -> MethodPrediction:
        """Interpolated trajectories for ``task_parameters (M, m)`` (raw units), resampled: ``(M, steps, n)``."""
        if self.interpolator is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        values = normalise_task_parameters(self._check_task_parameters(task_parameters, scenes), self._fitted().task_parameter_bounds)
        flat = self.interpolator(values)
        return MethodPrediction.single_valued(_resample_all(flat.reshape(len(values), *self.trajectories.shape[1:]), steps))
