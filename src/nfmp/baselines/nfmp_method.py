"""NFMP itself behind the :class:`~nfmp.baselines.base.Method` interface, so benchmarks treat it like a baseline.

Training is :func:`nfmp.train.train`, loading :func:`nfmp.infer.load_run` and prediction
:func:`nfmp.infer.predict` (test-time optimisation, then the decoded motion). The run folder keeps NFMP's own
format (``model.safetensors`` with ``method: nfmp``, ``config``, ``spec`` and ``dataset`` metadata), so
:func:`~nfmp.baselines.base.load_method`, ``nfmp predict`` and ``nfmp evaluate`` all read it; :meth:`NFMPMethod.fit`
adds the training info (steps, seconds, seed, final losses) to that metadata.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch

from nfmp.baselines.base import Method, register
from nfmp.config import PRESETS, Config
from nfmp.data import DemonstrationSet
from nfmp.infer import Prediction, TrainedRun, load_run, predict
from nfmp.train import train


@register
class NFMPMethod(Method):
    """Neural Field Movement Primitives; its config is an :class:`nfmp.config.Config` (presets demo, paper, official).

    Attributes:
        run: the trained model (:class:`nfmp.infer.TrainedRun`), ``None`` before :meth:`fit` or loading.
    """

    name = "nfmp"
    presets: ClassVar[dict[str, Config]] = PRESETS

    def __init__(self, config: Config | None = None) -> None:
        super().__init__(config)
        self.run: TrainedRun | None = None

    def fit(
        self, dataset: DemonstrationSet, run_dir: Path, *, seed: int = 0, device: str = "cpu", show_progress: bool = True
    ) -> dict:
        """Train with ``train.seed = seed`` into ``run_dir`` (which must not hold a run) and keep the model on ``device``.

        Returns ``{"steps", "best_step", "seconds", "final_losses", "seed", "device"}`` (NFMP keeps its last weights,
        so ``best_step`` is ``steps``).
        """
        self.config = self.config.replace(train=dataclasses.replace(self.config.train, seed=seed))
        result = train(dataset, self.config, run_dir, device=device, show_progress=show_progress)
        self.run = load_run(run_dir, device)
        self.dataset = self.run.dataset
        self.training = {
            "steps": result.steps,
            "best_step": result.steps,
            "seconds": result.seconds,
            "final_losses": result.final_losses,
            "seed": seed,
            "device": device,
        }
        self.save(run_dir)
        return self.training

    def infer(self, scenes: np.ndarray, steps: int) -> Prediction:
        """Test-time optimisation on ``scenes (M, H, W, 3)``, then the motion at ``steps`` time steps: the whole
        :class:`nfmp.infer.Prediction` (trajectories ``(M, steps, n)``, TTO embeddings and reconstruction errors)."""
        if self.run is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        return predict(self.run, self._check_scenes(scenes), steps)

    def predict(self, scenes: np.ndarray, task_parameters: np.ndarray | None, steps: int) -> np.ndarray:
        """Trajectories ``(M, steps, n)`` for ``scenes (M, H, W, 3)``; NFMP ignores ``task_parameters``."""
        return self.infer(scenes, steps).trajectories

    def _meta(self) -> dict:
        """The metadata :func:`nfmp.infer.load_run` reads (model spec, final step) besides the common entries."""
        return {**super()._meta(), "spec": self.run.model.spec.to_dict(), "kind": "model", "step": self.run.config.train.steps}

    def _tensors(self) -> dict[str, torch.Tensor]:
        return {f"model.{k}": v.cpu() for k, v in self.run.model.state_dict().items()}

    @classmethod
    def _from_checkpoint(cls, path: Path, tensors: dict[str, torch.Tensor], meta: dict) -> Method:
        """NFMP's nested config and model spec are read and checked by :func:`nfmp.infer.load_run`."""
        run = load_run(path)
        method = cls(run.config)
        method.run, method.dataset, method.training = run, run.dataset, dict(meta.get("training", {}))
        return method

    def _restore(self, tensors: dict[str, torch.Tensor], where: str) -> None:
        raise NotImplementedError("NFMP runs are restored by nfmp.infer.load_run in _from_checkpoint")
