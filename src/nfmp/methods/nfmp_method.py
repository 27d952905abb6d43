"""NFMP itself behind the :class:`~nfmp.methods.base.Method` interface, so that benchmarks, ``nfmp predict`` and
``nfmp evaluate`` treat it like any other method.

Training is :func:`nfmp.train.train`, prediction :func:`nfmp.predict.predict` (test-time optimisation, then the
decoded motion). The run folder keeps NFMP's own entries (``spec``, ``kind``, ``step``, and ``log.jsonl`` and the
training state beside the weights); :func:`nfmp.train.train` writes the model once, with the training info (steps,
seconds, seed, final losses) in its metadata.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from nfmp.auto import resolved_config
from nfmp.config import PRESETS, Config, with_overrides
from nfmp.data import DemonstrationSet
from nfmp.errors import ConfigError
from nfmp.methods.base import Method, register
from nfmp.ood import calibration_state
from nfmp.predict import Prediction, TrainedRun, load_run, predict
from nfmp.train import train


@register
class NFMPMethod(Method):
    """Neural Field Movement Primitives; its config is an :class:`nfmp.config.Config` (presets demo, paper, official).

    Attributes:
        run: the trained model (:class:`nfmp.predict.TrainedRun`), ``None`` before :meth:`fit` or loading.
    """

    name = "nfmp"
    presets: ClassVar[dict[str, Config]] = PRESETS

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
        return self.training

    def configure_inference(self, assignments: list[str]) -> None:
        """Change test-time optimisation options, e.g. ``["tto.steps=150"]``; every other option is fixed by training."""
        fixed = [a for a in assignments if not a.strip().startswith("tto.")]
        if fixed:
            raise ConfigError(f"only tto.* options can change after training; {', '.join(fixed)} were fixed when the model was trained")
        self.config = resolved_config(with_overrides(self.config, assignments), self.config.model.scene.name)
        if self.run is not None:
            self.run.config = self.config

    def infer(self, scenes: Sequence[Any], steps: int, init: np.ndarray | None = None, show_progress: bool = False) -> Prediction:
        """Test-time optimisation on M ``scenes``, then the motion at ``steps`` time steps: the whole
        :class:`nfmp.predict.Prediction` (best trajectories ``(M, steps, n)``, every solution with its cost, TTO
        embeddings and reconstruction errors)."""
        if self.run is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        return predict(self.run, self._check_scenes(scenes), steps, init=init, show_progress=show_progress)

    def predict(self, scenes: Sequence[Any] | None, task_parameters: np.ndarray | None, steps: int) -> np.ndarray:
        """The best trajectory ``(M, steps, n)`` for each of M ``scenes``; NFMP ignores ``task_parameters``."""
        return self.infer(scenes, steps).trajectories

    def _meta(self) -> dict:
        """Besides the common entries, what :class:`nfmp.predict.TrainedRun` needs (model spec, final step, the
        out-of-distribution calibration)."""
        return {
            **super()._meta(),
            "spec": self.run.model.spec.to_dict(),
            "kind": "model",
            "step": self.run.config.train.optimiser_steps(len(self.run.dataset["demo_names"])),
            **calibration_state(self.run.calibration)[1],
        }

    def _tensors(self) -> dict[str, torch.Tensor]:
        return {f"model.{k}": v.cpu() for k, v in self.run.model.state_dict().items()} | calibration_state(self.run.calibration)[0]

    def _restore(self, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> None:
        self.run = TrainedRun.restore(tensors, meta, Path(where))
