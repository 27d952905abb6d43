"""NFMP itself behind the :class:`~nfmp.methods.base.Method` interface, so that benchmarks, ``nfmp predict`` and
``nfmp evaluate`` treat it like any other method.

Training is :func:`nfmp.train.train`, prediction :func:`nfmp.predict.predict` (test-time optimisation, then the
decoded motion). The run folder keeps NFMP's own entries (``spec``, ``kind``, ``step``, and ``log.jsonl`` and the
training state beside the weights); :func:`nfmp.train.train` writes the model once, with the training info (steps,
seconds, seed, final losses) in its metadata.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from nfmp.auto import resolved_config, resolved_for_training
from nfmp.config import PRESETS, Config, with_overrides
from nfmp.data import DemonstrationSet
from nfmp.device import precision_context, resolve_device
from nfmp.errors import ConfigError
from nfmp.methods.base import Method, register
from nfmp.methods.prediction import MethodPrediction
from nfmp.ood import calibration_state
from nfmp.predict import TrainedRun, load_run, predict, render_scenes
from nfmp.scenes.centroid import reading_state
from nfmp.train import train


@register
class NFMPMethod(Method):
    """Neural Field Movement Primitives; its config is an :class:`nfmp.config.Config` (presets demo, paper, official).

    Attributes:
        run: the trained model (:class:`nfmp.predict.TrainedRun`), ``None`` before :meth:`fit` or loading.
    """

    name = "nfmp"
    label = "NFMP"
    family = "nfmp"
    presets: ClassVar[dict[str, Config]] = PRESETS
    cost_rank = 0
    judges_scenes = True
    renders_scenes = True

    def __init__(self, config: Config | None = None) -> None:
        super().__init__(config)
        self.run: TrainedRun | None = None

    def fit(
        self, dataset: DemonstrationSet, run_dir: Path, *, seed: int = 0, device: str = "cpu", show_progress: bool = True
    ) -> dict:
        """Train with ``train.seed = seed`` into ``run_dir`` (which must not hold a run; :func:`nfmp.train.train` writes
        it) and keep the model on ``device``.

        Returns ``{"steps", "best_step", "seconds", "final_losses", "seed", "device"}`` (NFMP keeps its last weights,
        so ``best_step`` is ``steps``). NFMP learns every trajectory of a scene with that scene's one embedding.
        """
        config = self.config.replace(train=dataclasses.replace(self.config.train, seed=seed))
        result = train(dataset, config, run_dir, device=device, show_progress=show_progress)
        self.run = load_run(run_dir, device)
        self.config, self.dataset, self.training = self.run.config, self.run.dataset, result.training
        self.tool_space = self.run.tool_space
        return self.training

    def requested_motion_space(self) -> str:
        return self.config.model.motion_space

    def configure_inference(self, assignments: list[str]) -> None:
        """Change test-time optimisation options, e.g. ``["tto.steps=150"]``; every other option is fixed by training."""
        fixed = [a for a in assignments if not a.strip().startswith("tto.")]
        if fixed:
            raise ConfigError(f"only tto.* options can change after training; {', '.join(fixed)} were fixed when the model was trained")
        self.config = resolved_config(with_overrides(self.config, assignments), self.config.model.scene.name)
        if self.run is not None:
            self.run.config = self.config

    def with_steps(self, steps: int) -> NFMPMethod:
        """A fresh, unfitted NFMP trained for ``steps`` passes over the demos (``train.steps``)."""
        return NFMPMethod(self.config.replace(train=dataclasses.replace(self.config.train, steps=steps)))

    def fit_key(self, dataset: DemonstrationSet) -> dict:
        """The config resolved for ``dataset`` (:func:`nfmp.auto.resolved_for_training`), without ``train.seed`` and with
        the demos a step actually trains (0 and anything above the dataset's size both mean all of them)."""
        config, _, _ = resolved_for_training(self.config, dataset)
        key = json.loads(json.dumps(dataclasses.asdict(config)))
        key["train"].pop("seed")
        key["train"]["demos_per_step"] = min(config.train.demos_per_step or len(dataset), len(dataset))
        return key

    def check_device(self, device: str) -> None:
        """Refuse a training or TTO precision that ``device`` of this machine lacks
        (:func:`nfmp.device.precision_context`)."""
        for section in ("train", "tto"):
            precision_context(resolve_device(device), getattr(self.config, section).precision, f"{section}.precision")

    def to_device(self, device: str) -> None:
        """Move the fitted model to ``device`` (``cpu``, ``cuda``)."""
        self.run.model.to(resolve_device(device))

    @property
    def is_calibrated(self) -> bool:
        """Whether the run has its out-of-distribution calibration (training adds it; ``nfmp calibrate`` too)."""
        return self.run is not None and self.run.calibration is not None

    def predict_motion(
        self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int, *, show_progress: bool = False
    ) -> MethodPrediction:
        """Test-time optimisation on M ``scenes``, then the motion at ``steps`` time steps (:func:`nfmp.predict.predict`,
        in the run's motion space): the best trajectories ``(M, steps, n)``, every solution with its cost, the TTO result (embeddings, weights,
        reconstruction errors) and, for a calibrated run, the out-of-distribution verdict. NFMP ignores
        ``task_parameters``."""
        if self.run is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        found = predict(self.run, self._check_scenes(scenes), steps, show_progress=show_progress)
        return MethodPrediction(found.trajectories, found.times, found.solutions, found.tto, found.verdict)

    def training_reconstructions(self, index: np.ndarray) -> list[Any]:
        """The scene field rendered at the learned embeddings of the training scenes ``index (K,)``."""
        return render_scenes(self.run, self.run.model.embeddings.detach()[index])

    def reconstructions(self, prediction: MethodPrediction) -> list[Any]:
        """The scene field rendered at the TTO embeddings of ``prediction``'s scenes."""
        return render_scenes(self.run, prediction.tto.embeddings)

    def reconstructions_at(self, weights: np.ndarray) -> list[Any]:
        """The scene field rendered at the embeddings ``weights (M, N_train) @ Z_train`` (where test-time
        optimisation puts a scene whose weights these are)."""
        codes = self.run.model.embeddings.detach()
        return render_scenes(self.run, torch.as_tensor(np.asarray(weights), dtype=codes.dtype, device=codes.device) @ codes)

    def _meta(self) -> dict:
        """Besides the common entries, what :class:`nfmp.predict.TrainedRun` needs (model spec, final step, the
        out-of-distribution calibration)."""
        return {
            **super()._meta(),
            "spec": self.run.model.spec.to_dict(),
            "kind": "model",
            "step": self.run.config.train.optimiser_steps(len(self.run.dataset.demo_names)),
            **calibration_state(self.run.calibration)[1],
            **reading_state(self.run.reading)[1],
        }

    def _tensors(self) -> dict[str, torch.Tensor]:
        tensors = {f"model.{k}": v.cpu() for k, v in self.run.model.state_dict().items()}
        return tensors | calibration_state(self.run.calibration)[0] | reading_state(self.run.reading)[0]

    def _restore(self, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> None:
        self.run = TrainedRun.restore(tensors, meta, Path(where))
