"""Evaluate a trained run on a test dataset: TTO on every scene, then trajectory errors per demo and overall."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nfmp.data import DemonstrationSet
from nfmp.eval.metrics import joint_error, joint_mae, unit_factor
from nfmp.infer import Prediction, TrainedRun, predict


@dataclass
class Evaluation:
    """Errors of a run's predictions on a test set, in reporting units (degrees for angles)."""

    unit: str
    joint_names: list[str]
    demo_names: list[str]
    joint_error: np.ndarray  # (S,)
    joint_mae: np.ndarray  # (S, n)
    reconstruction_error: np.ndarray  # (S,)
    prediction: Prediction
    seconds: float

    def to_dict(self) -> dict:
        """JSON form with top-level ``joint_error_<unit>`` (mean over demos) and ``joint_mae_<unit>`` (per joint)."""
        u = self.unit
        return {
            f"joint_error_{u}": float(self.joint_error.mean()),
            f"joint_mae_{u}": {name: float(v) for name, v in zip(self.joint_names, self.joint_mae.mean(axis=0))},
            f"joint_mae_{u}_mean": float(self.joint_mae.mean()),
            "scene_reconstruction_mse": float(self.reconstruction_error.mean()),
            "num_demos": len(self.demo_names),
            "seconds": self.seconds,
            "demos": [
                {
                    "name": name,
                    f"joint_error_{u}": float(err),
                    f"joint_mae_{u}": {j: float(v) for j, v in zip(self.joint_names, mae)},
                    "scene_reconstruction_mse": float(rec),
                }
                for name, err, mae, rec in zip(self.demo_names, self.joint_error, self.joint_mae, self.reconstruction_error)
            ],
        }

    def table(self) -> str:
        """A Markdown table: one row per demo and an overall row."""
        u = self.unit
        header = f"| demo | joint error ({u}) | " + " | ".join(f"{j} MAE" for j in self.joint_names) + " | scene MSE |"
        rule = "|" + "---|" * (3 + len(self.joint_names))
        rows = [
            f"| {name} | {err:.3f} | " + " | ".join(f"{v:.3f}" for v in mae) + f" | {rec:.2e} |"
            for name, err, mae, rec in zip(self.demo_names, self.joint_error, self.joint_mae, self.reconstruction_error)
        ]
        overall = (
            f"| **overall** | **{self.joint_error.mean():.3f}** | "
            + " | ".join(f"{v:.3f}" for v in self.joint_mae.mean(axis=0))
            + f" | {self.reconstruction_error.mean():.2e} |"
        )
        return "\n".join([header, rule, *rows, overall])


def evaluate(run: TrainedRun, dataset: DemonstrationSet, show_progress: bool = False) -> Evaluation:
    """TTO on each scene of ``dataset``, decode at the training resolution and compare with its trajectories."""
    if dataset.joint_names != run.dataset["joint_names"]:
        raise ValueError(f"test joints {dataset.joint_names} differ from the training joints {run.dataset['joint_names']}")
    started = time.perf_counter()
    steps = run.dataset["trajectory_steps"]
    prediction = predict(run, dataset.scenes(), steps, show_progress=show_progress)
    expected = dataset.trajectories(steps)
    factor, unit = unit_factor(dataset.units)
    return Evaluation(
        unit=unit,
        joint_names=list(dataset.joint_names),
        demo_names=[d.name for d in dataset.demos],
        joint_error=joint_error(prediction.trajectories, expected) * factor,
        joint_mae=joint_mae(prediction.trajectories, expected) * factor,
        reconstruction_error=prediction.tto.reconstruction_error,
        prediction=prediction,
        seconds=time.perf_counter() - started,
    )
