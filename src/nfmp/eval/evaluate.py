"""Evaluate a fitted method on a test dataset: predict every scene, then trajectory errors per demo and overall.

A test scene with several demonstrated trajectories is scored against the one nearest the prediction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nfmp.data import DemonstrationSet
from nfmp.errors import DatasetError
from nfmp.methods import Method, MethodPrediction, load_method
from nfmp.metrics import joint_error, joint_mae, nearest_trajectories, unit_factor


@dataclass
class Evaluation:
    """Errors of a method's predictions on a test set, in reporting units (degrees for angles).

    ``prediction`` is the method's whole answer (:class:`nfmp.methods.MethodPrediction`: every solution, and the
    TTO result and verdict where the method has them); ``reconstruction_error`` is ``None`` for a method without
    test-time optimisation, ``in_distribution`` (the out-of-distribution flag, :mod:`nfmp.ood`) for one without a
    verdict (a method that does not judge scenes, or an NFMP run without calibration).
    """

    method: str
    unit: str
    joint_names: list[str]
    demo_names: list[str]
    trajectories: np.ndarray  # (S, T, n) predicted, dataset units
    times: np.ndarray  # (T,)
    joint_error: np.ndarray  # (S,)
    joint_mae: np.ndarray  # (S, n)
    reconstruction_error: np.ndarray | None  # (S,)
    prediction: MethodPrediction
    seconds: float

    @property
    def in_distribution(self) -> np.ndarray | None:
        return self.prediction.in_distribution

    def to_dict(self) -> dict:
        """JSON form with top-level ``joint_error_<unit>`` (mean over demos) and ``joint_mae_<unit>`` (per joint)."""
        u = self.unit
        report = {
            "method": self.method,
            f"joint_error_{u}": float(self.joint_error.mean()),
            f"joint_mae_{u}": {name: float(v) for name, v in zip(self.joint_names, self.joint_mae.mean(axis=0))},
            f"joint_mae_{u}_mean": float(self.joint_mae.mean()),
            "num_demos": len(self.demo_names),
            "seconds": self.seconds,
            "demos": [
                {"name": name, f"joint_error_{u}": float(err), f"joint_mae_{u}": {j: float(v) for j, v in zip(self.joint_names, mae)}}
                for name, err, mae in zip(self.demo_names, self.joint_error, self.joint_mae)
            ],
        }
        if self.reconstruction_error is not None:
            report["scene_reconstruction_mse"] = float(self.reconstruction_error.mean())
            for entry, rec in zip(report["demos"], self.reconstruction_error):
                entry["scene_reconstruction_mse"] = float(rec)
        verdict = self.prediction.verdict
        if verdict is not None:
            report.update(verdict.bounds())
            report["out_of_distribution"] = int((~verdict.in_distribution).sum())
            for index, entry in enumerate(report["demos"]):
                entry.update(verdict.entry(index))
        return report

    def table(self) -> str:
        """A Markdown table: one row per demo and an overall row."""
        u, scene, flags = self.unit, self.reconstruction_error is not None, self.in_distribution
        what = "joint error" if u == "deg" else "position error"  # tool positions (m) are no joints
        header = f"| demo | {what} ({u}) | " + " | ".join(f"{j} MAE" for j in self.joint_names) + (" | scene MSE" if scene else "")
        header += " | in distribution |" if flags is not None else " |"
        rule = "|" + "---|" * (2 + len(self.joint_names) + scene + (flags is not None))
        count = len(self.demo_names)
        rec = self.reconstruction_error if scene else [None] * count
        flag_cells = [" | yes" if f else " | **NO**" for f in flags] if flags is not None else [""] * count
        rows = [
            f"| {name} | {err:.3f} | " + " | ".join(f"{v:.3f}" for v in mae) + (f" | {r:.2e}" if scene else "") + flag + " |"
            for name, err, mae, r, flag in zip(self.demo_names, self.joint_error, self.joint_mae, rec, flag_cells)
        ]
        overall = (
            f"| **overall** | **{self.joint_error.mean():.3f}** | "
            + " | ".join(f"{v:.3f}" for v in self.joint_mae.mean(axis=0))
            + (f" | {self.reconstruction_error.mean():.2e}" if scene else "")
            + (f" | {int(flags.sum())} of {count} ({self.prediction.verdict.limits()})" if flags is not None else "")
            + " |"
        )
        return "\n".join([header, rule, *rows, overall])


def evaluate(method: Method, dataset: DemonstrationSet, show_progress: bool = False) -> Evaluation:
    """Predict each scene of ``dataset`` at the training resolution and compare with its trajectories."""
    info = method.dataset
    if info is None:
        raise RuntimeError(f"{method.name}: fit or load the method first")
    if dataset.joint_names != info.joint_names:
        raise DatasetError("test dataset", f"its joints {dataset.joint_names} differ from the training joints {info.joint_names}")
    started = time.perf_counter()
    steps = info.trajectory_steps
    parameters = dataset.task_parameter_matrix() if dataset.task_parameter_bounds else None
    prediction = method.predict(dataset.scene_list(), parameters, steps, show_progress=show_progress)
    trajectories = prediction.trajectories
    expected = nearest_trajectories(trajectories, dataset.trajectory_groups(steps))
    factor, unit = unit_factor(dataset.units)
    return Evaluation(
        method=method.name,
        unit=unit,
        joint_names=list(dataset.joint_names),
        demo_names=[d.name for d in dataset.demos],
        trajectories=trajectories,
        times=prediction.times,
        joint_error=joint_error(trajectories, expected) * factor,
        joint_mae=joint_mae(trajectories, expected) * factor,
        reconstruction_error=None if prediction.tto is None else prediction.tto.reconstruction_error,
        prediction=prediction,
        seconds=time.perf_counter() - started,
    )


def trajectories_of_run(run_dir: Path, dataset: DemonstrationSet) -> np.ndarray:
    """``(S, T, n)``: what the method trained in ``run_dir`` predicts for every scene of ``dataset`` (its best mode
    where it has several) at the dataset's resolution (its ``trajectory_steps``, else 100), for
    ``nfmp execute --trajectories RUN_DIR``."""
    method = load_method(run_dir)
    parameters = dataset.task_parameter_matrix() if dataset.task_parameter_bounds else None
    return method.predict(dataset.scene_list(), parameters, dataset.metadata.get("trajectory_steps", 100)).trajectories
