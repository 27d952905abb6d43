"""The interface every method (NFMP and its baselines) implements, the method registry, and checkpoint dispatch.

A fitted method is written to a run folder (:mod:`nfmp.runs`): ``model.safetensors`` holds its tensors (weights,
or the stored training data of reference methods) and the metadata ``{"method", "config", "dataset",
"training"}``. :func:`load_method` reads the folder of any method.

``scenes`` are a sequence of M observations of the training dataset's scene modality (for RGB an ``(M, H, W, 3)``
uint8 array works too); ``task_parameters`` are always ``(M, m)`` raw values in the order of the training
dataset's ``task_parameter_bounds``; every method's :meth:`Method.predict` answers with a
:class:`~nfmp.methods.prediction.MethodPrediction` (trajectories ``(M, T, n)`` in the dataset's units, their times,
every solution, and the test-time optimisation and out-of-distribution verdict where the method has them).

A method may learn its motions as tool poses instead of the dataset's columns (its ``motion_space``,
:func:`nfmp.auto.resolved_motion_space`): :meth:`Method._begin_fit` then hands it the dataset in tool space, the
run keeps the :class:`~nfmp.kinematics.tool_space.ToolSpace` (metadata ``tool_space``), and :meth:`Method.predict`
turns what :meth:`Method.predict_motion` gives back into joint trajectories by inverse kinematics, the same way for
every method.

What the layers above need to know of a method it declares as class attributes (:attr:`Method.label`,
:attr:`Method.scene_modalities`, :attr:`Method.cost_rank`, ...) and offers as methods with a default for the
methods without the capability (:meth:`Method.configure_inference`, :meth:`Method.to_device`,
:meth:`Method.reconstructions`, ...), so that nothing above ``methods/`` asks which method it holds.
"""

from __future__ import annotations

import dataclasses
import json
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from nfmp.auto import resolved_tool_space
from nfmp.codecs import scene_codec
from nfmp.config import dataclass_from_dict, with_overrides
from nfmp.data import DatasetSummary, DemonstrationSet
from nfmp.errors import CheckpointError, ConfigError, DatasetError
from nfmp.kinematics.tool_space import ToolSpace
from nfmp.methods.prediction import MethodPrediction
from nfmp.registry import Registry
from nfmp.runs import MODEL_FILE, check_run_folder, read_run, write_run


class Method(ABC):
    """A learning-from-demonstration method: fit on demonstrations, predict trajectories for new scenes.

    Subclasses set :attr:`name`, :attr:`label`, :attr:`family`, :attr:`presets` (``demo`` and ``paper`` at least,
    all of one frozen dataclass type) and the other class attributes where the default does not fit, and implement
    :meth:`fit`, :meth:`predict_motion`, :meth:`_tensors` and :meth:`_restore`.

    Attributes:
        config: the method's frozen configuration.
        dataset: summary of the dataset it was fitted on (:class:`nfmp.data.DatasetSummary`), ``None`` before; its
            joints are what :meth:`predict` answers in, whichever space the method learned in.
        training: what :meth:`fit` returned (steps, chosen step, seconds, ...), saved with the model.
        tool_space: the kinematics of a method fitted in tool space, ``None`` for one that learned the dataset's
            own columns.
    """

    name: ClassVar[str]
    """The registry key, written in run folders."""
    label: ClassVar[str]
    """The display name in tables and figures."""
    family: ClassVar[str]
    """Which per-family options of a benchmark configure it (``nfmp``, ``cnmp`` or ``reference``:
    :meth:`nfmp.eval.benchmark.BenchmarkConfig.overrides`)."""
    presets: ClassVar[dict[str, Any]]
    deterministic: ClassVar[bool] = False
    """Whether fitting ignores the seed (a benchmark then fits it once)."""
    scene_modalities: ClassVar[tuple[str, ...] | None] = None
    """The scene modalities :meth:`fit` accepts (``None``: any registered one)."""
    cost_rank: ClassVar[int] = 3
    """How costly a fit is, costliest 0: a benchmark starts the costly runs first so parallel workers finish close
    together."""
    judges_scenes: ClassVar[bool] = False
    """Whether :meth:`predict` judges each scene in or out of distribution (:attr:`MethodPrediction.verdict`) once
    the run is calibrated (:attr:`is_calibrated`)."""
    renders_scenes: ClassVar[bool] = False
    """Whether the method reconstructs scenes (:meth:`training_reconstructions`, :meth:`reconstructions`)."""
    samples_modes: ClassVar[bool] = False
    """Whether the method draws its motions at random and groups several draws of a scene into modes: its inference
    option ``samples`` (:meth:`configure_inference`) sets how many draws per scene."""

    def __init__(self, config: Any = None) -> None:
        config = self.presets["paper"] if config is None else config
        expected = type(self.presets["paper"])
        if not isinstance(config, expected):
            raise ConfigError(f"{self.name} takes a {expected.__name__}, got {type(config).__name__}")
        config.validate()
        self.config = config
        self.dataset: DatasetSummary | None = None
        self.training: dict = {}
        self.tool_space: ToolSpace | None = None

    @classmethod
    def from_preset(cls, preset: str) -> Method:
        """A fresh method configured by the named preset; :class:`ConfigError` lists the known ones otherwise."""
        if preset not in cls.presets:
            raise ConfigError(f"{cls.name} has no preset {preset!r}; choose one of {', '.join(cls.presets)}")
        return cls(cls.presets[preset])

    @classmethod
    def accepts(cls, modality: str) -> bool:
        """Whether :meth:`fit` takes datasets of the scene ``modality``."""
        return cls.scene_modalities is None or modality in cls.scene_modalities

    def with_overrides(self, assignments: Sequence[str]) -> Method:
        """A fresh, unfitted method of this class whose config is this one's with the ``option=value`` assignments
        (``section.option=value`` for a config in sections, as NFMP's) applied; :class:`ConfigError` names an
        unknown option or a bad value."""
        return type(self)(with_overrides(self.config, list(assignments)))

    def with_steps(self, steps: int) -> Method:
        """A fresh, unfitted method of this class trained for ``steps`` steps; :class:`ConfigError` for a method that
        trains nothing."""
        if "steps" not in {field.name for field in dataclasses.fields(self.config)}:
            raise ConfigError(f"{self.name} trains nothing, so it takes no --steps")
        return type(self)(dataclasses.replace(self.config, steps=steps))

    def fit_key(self, dataset: DemonstrationSet) -> dict:
        """The config as plain data that decides a fit on ``dataset``, without the training seed: a finished run
        whose key equals a fresh method's can stand for its fit."""
        return json.loads(json.dumps(dataclasses.asdict(self.config)))

    def check_device(self, device: str) -> None:
        """Refuse a config that cannot run on ``device`` of this machine, before anything is generated or trained
        (every option runs anywhere unless a method says otherwise)."""

    @abstractmethod
    def fit(
        self, dataset: DemonstrationSet, run_dir: Path, *, seed: int = 0, device: str = "cpu", show_progress: bool = True
    ) -> dict:
        """Fit on ``dataset``, save into ``run_dir`` and return the training info (steps, best step, seconds)."""

    def requested_motion_space(self) -> str:
        """The ``motion_space`` the config asks for (:data:`nfmp.config.MOTION_SPACES`); a method without the option
        learns the dataset's own columns."""
        return "recorded"

    def predict(
        self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int, *, show_progress: bool = False
    ) -> MethodPrediction:
        """The motions for M ``scenes`` / ``task_parameters (M, m)`` at ``steps`` time steps: trajectories
        ``(M, steps, n)`` float64 in the dataset's joints and every solution (``show_progress``: a progress bar where
        prediction optimises). A method fitted in tool space predicts tool paths (:meth:`predict_motion`) and
        answers with their inverse kinematics (:meth:`MethodPrediction.in_joints`, which keeps the tool paths and
        the residuals)."""
        motion = self.predict_motion(scenes, task_parameters, steps, show_progress=show_progress)
        return motion if self.tool_space is None else motion.in_joints(self.tool_space)

    @abstractmethod
    def predict_motion(
        self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int, *, show_progress: bool = False
    ) -> MethodPrediction:
        """:meth:`predict` in the space the method learned: ``(M, steps, n)`` in the dataset's columns, or tool
        poses ``(M, steps, 9)`` for a method fitted in tool space."""

    @abstractmethod
    def _tensors(self) -> dict[str, torch.Tensor]:
        """Everything :meth:`_restore` needs, as named CPU tensors."""

    @abstractmethod
    def _restore(self, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> None:
        """Rebuild the fitted state from :meth:`_tensors` output and the run's metadata (``self.config`` and
        ``self.dataset`` are set)."""

    def configure_inference(self, assignments: list[str]) -> None:
        """Change inference options (``section.option=value``) of a fitted method; a method without any refuses."""
        if assignments:
            raise ConfigError(f"{self.name} has no inference options to set (got {', '.join(assignments)})")

    def to_device(self, device: str) -> None:
        """Move a fitted method's model to ``device``; a method that predicts on the CPU only refuses another."""
        if device != "cpu":
            raise ConfigError(f"{self.name} predicts on the CPU only, not on {device!r}")

    @property
    def is_calibrated(self) -> bool:
        """Whether the fitted run can judge scenes out of distribution (see :attr:`judges_scenes`)."""
        return False

    def training_reconstructions(self, index: np.ndarray) -> list[Any]:
        """The training scenes ``index (K,)`` as the fitted method reconstructs them (:attr:`renders_scenes`),
        in their scene modality's export form (RGB: ``(H, W, 3)`` uint8 images)."""
        raise ConfigError(f"{self.name} reconstructs no scenes")

    def reconstructions(self, prediction: MethodPrediction) -> list[Any]:
        """The M scenes of ``prediction`` as the method explained them when it predicted their motion
        (:attr:`renders_scenes`), in their scene modality's export form."""
        raise ConfigError(f"{self.name} reconstructs no scenes")

    def reconstructions_at(self, weights: np.ndarray) -> list[Any]:
        """The scenes the method reconstructs at the convex blends ``weights (M, N_train)`` of its training scenes
        (:attr:`renders_scenes`), in their scene modality's export form: a predictions file's scenes, or the
        interpolation between two training scenes."""
        raise ConfigError(f"{self.name} reconstructs no scenes")

    def save(self, run_dir: Path) -> None:
        """Write ``run_dir/model.safetensors`` (and ``run.json``)."""
        write_run(run_dir, self._tensors(), self._meta())

    @classmethod
    def load(cls, run_dir: Path) -> Method:
        """Load a method of this class from a run folder (or its ``model.safetensors``), on the CPU."""
        path, tensors, meta = read_run(run_dir)
        if meta.get("method") != cls.name:
            raise CheckpointError(path, f"holds a {meta.get('method')!r} model, not a {cls.name!r} one")
        return cls._from_checkpoint(path, tensors, meta)

    @classmethod
    def _from_checkpoint(cls, path: Path, tensors: dict[str, torch.Tensor], meta: dict) -> Method:
        try:
            config = dataclass_from_dict(type(cls.presets["paper"]), meta["config"], "config")
            method = cls(config)
            method.dataset = DatasetSummary.from_dict(meta["dataset"], str(path))
            method.training = dict(meta.get("training", {}))
            method.tool_space = ToolSpace.from_state(meta["tool_space"], str(path)) if "tool_space" in meta else None
        except (KeyError, TypeError, ConfigError) as err:
            raise CheckpointError(path, f"metadata is incomplete or foreign ({err})") from None
        method._restore(tensors, meta, str(path))
        return method

    # Helpers shared by the methods.

    def _begin_fit(self, dataset: DemonstrationSet, run_dir: Path, trajectory_steps: int) -> DemonstrationSet:
        """Validate ``dataset``, refuse a scene modality the method does not take (:attr:`scene_modalities`) and a
        folder that already holds a run, remember the dataset summary and, in tool space, the
        :attr:`tool_space`, and return what the method learns: the dataset with one trajectory per demo
        (:meth:`DemonstrationSet.one_trajectory_per_demo`), in tool poses in tool space."""
        dataset.validate("training dataset")
        if not self.accepts(dataset.scene_modality):
            raise DatasetError(
                "training dataset", f"{self.name} reads {' or '.join(self.scene_modalities)} scenes, not {dataset.scene_modality!r} scenes"
            )
        check_run_folder(run_dir)
        if (Path(run_dir) / MODEL_FILE).exists():
            raise CheckpointError(run_dir, "already holds a run; choose a new folder")
        dataset = dataset.one_trajectory_per_demo()
        self.dataset = DatasetSummary.of(dataset, trajectory_steps)
        self.tool_space = resolved_tool_space(self.requested_motion_space(), dataset)
        return dataset if self.tool_space is None else self.tool_space.learned_dataset(dataset)

    def _meta(self) -> dict:
        return {
            "method": self.name,
            "config": dataclasses.asdict(self.config),
            "dataset": self._fitted().to_dict(),
            "training": self.training,
            **({"tool_space": self.tool_space.state()} if self.tool_space is not None else {}),
        }

    def _fitted(self) -> DatasetSummary:
        if self.dataset is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        return self.dataset

    def _check_scenes(self, scenes: Sequence[Any] | None) -> Sequence[Any]:
        """Scenes must be observations of the training scenes' modality and compatible with them."""
        info = self._fitted()
        if scenes is None:
            raise DatasetError("scenes", f"{self.name} needs the scene observations, got None")
        scene_codec(info.scene_modality).check_compatible(scenes, info.scene_signature, "scenes")
        return scenes

    def _stacked_scenes(self, scenes: Sequence[Any] | None) -> np.ndarray:
        """:meth:`_check_scenes`, then the scenes as one array ``(M, ...)`` (their modality's :meth:`stack`)."""
        return scene_codec(self._fitted().scene_modality).stack(self._check_scenes(scenes))

    def _check_task_parameters(self, task_parameters: np.ndarray | None, scenes: np.ndarray | None) -> np.ndarray:
        """``(M, m)`` float64 raw task parameters (M = number of scenes, when given), or a :class:`DatasetError`."""
        names = self._fitted().task_parameter_names
        if task_parameters is None:
            raise DatasetError("task parameters", f"{self.name} needs the task parameters {names} of every scene, got None")
        values = np.asarray(task_parameters, dtype=np.float64)
        count = len(scenes) if scenes is not None else len(values)
        if values.shape != (count, len(names)):
            raise DatasetError(
                "task parameters", f"expected shape ({count}, {len(names)}) for the parameters {names}, got {values.shape}"
            )
        if not np.isfinite(values).all():
            raise DatasetError("task parameters", "contain NaN or infinite values")
        return values


def normalise_task_parameters(values: np.ndarray, bounds: dict[str, list[float]]) -> np.ndarray:
    """Map raw ``(M, m)`` parameters to [-1, 1] with the training dataset's bounds (a fixed parameter maps to 0)."""
    low = np.array([b[0] for b in bounds.values()], dtype=np.float64)
    high = np.array([b[1] for b in bounds.values()], dtype=np.float64)
    span = np.where(high > low, high - low, 1.0)
    return np.where(high > low, 2.0 * (values - low) / span - 1.0, 0.0)


def require_task_parameters(dataset: DemonstrationSet, method: str) -> None:
    """Refuse a dataset that declares no task parameters."""
    if not dataset.task_parameter_bounds:
        raise DatasetError(
            "training dataset",
            f"{method} is conditioned on task parameters, but this dataset declares none "
            "(its manifest has no task_parameter_bounds); use c-cnmp or nearest instead",
        )


def require_tensor(tensors: dict[str, torch.Tensor], key: str, where: str) -> torch.Tensor:
    """``tensors[key]`` or a :class:`CheckpointError` naming the missing entry."""
    if key not in tensors:
        raise CheckpointError(where, f"has no tensor {key!r}; written by another version or method?")
    return tensors[key]


METHODS = Registry("method")
"""Every registered method by name (filled by :func:`register`)."""


def register(cls: type[Method]) -> type[Method]:
    """Class decorator adding a method to :data:`METHODS`."""
    return METHODS.register(cls)


def load_method(run_dir: str | os.PathLike) -> Method:
    """Load whichever method a run folder (or ``model.safetensors``) holds, dispatching on its ``method`` metadata."""
    path, tensors, meta = read_run(run_dir)
    name = meta.get("method")
    if name not in METHODS:
        raise CheckpointError(path, f"holds a model of unknown method {name!r}; known: {', '.join(METHODS)}")
    return METHODS[name]._from_checkpoint(path, tensors, meta)
