"""Re-planning at camera rate: the motion of every frame of a moving scene, each frame's test-time optimisation
warm-started from the previous frame's hull weights (measured in BENCHMARKS.md, "Re-planning at camera rate")."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nfmp.blend import blend_basis
from nfmp.data import DatasetSummary, load_dataset, read_scene_file
from nfmp.errors import ConfigError, DatasetError
from nfmp.kinematics.tool_space import JointMotion
from nfmp.predict import Prediction, TrainedRun, decoded_prediction
from nfmp.scenes.batch import SceneBatch
from nfmp.tto import test_time_optimise


@dataclass(frozen=True)
class ReplanConfig:
    """How a :class:`Replanner` follows a scene that moves between frames (defaults measured in BENCHMARKS.md,
    "Re-planning at camera rate").

    Attributes:
        steps: TTO steps of a warm frame: Adam from the previous frame's hull weights, all bands open.
        pixels_per_scene: pixels sampled per warm step.
        lr: Adam's learning rate on a warm frame (each frame's Adam starts afresh, so its first steps move every
            logit by about ``lr``).
        recheck: before each warm frame, score the previous weights and every training demo on the frame
            (``pixels_per_scene`` pixels, :func:`test_time_optimise` ``recheck``) and start from the best demo where
            it explains the frame better, with the same few steps, for scenes that jump: the previous weights would
            take many frames to follow. Off by default: on a smoothly moving box it restarted 5-8 % of the frames
            from a demo, which the few steps do not refine as well as the previous weights.
        error_pixels: pixels the frame's reconstruction error (and so the out-of-distribution verdict) is
            estimated on (0: every pixel, as a cold TTO does; at 128 x 128 that costs about 20 ms, half the budget).

    The defaults (10 steps of 512 pixels at lr 0.05) follow a box moving 2 mm a frame on peg-in-hole within 3 %
    of a cold TTO's joint error; 5 steps or 256 pixels lag behind it (14 % and more).
    """

    steps: int = 10
    pixels_per_scene: int = 512
    lr: float = 0.05
    recheck: bool = False
    error_pixels: int = 2048

    def __post_init__(self) -> None:
        if self.steps < 1 or self.pixels_per_scene < 1 or not self.lr > 0 or self.error_pixels < 0:
            raise ConfigError(
                "replan steps and pixels_per_scene must be >= 1, lr > 0 and error_pixels >= 0, "
                f"got {self.steps}, {self.pixels_per_scene}, {self.lr} and {self.error_pixels}"
            )


@dataclass
class ReplanFrame:
    """One frame planned by a :class:`Replanner`.

    Attributes:
        prediction: the frame's :class:`nfmp.predict.Prediction` (M = 1).
        seconds: wall time of :meth:`Replanner.plan` for it: TTO, decoding and the out-of-distribution verdict.
        start: ``cold`` (the first frame after a reset: the run's TTO), ``warm`` (from the previous frame's
            weights) or ``demo`` (the recheck found a training demo that explains it better and started there).
        tool_motion: for a run in tool space, the frame's tool path and its inverse kinematics (M = 1;
            :class:`nfmp.kinematics.tool_space.JointMotion`), ``None`` otherwise.
    """

    prediction: Prediction
    seconds: float
    start: str
    tool_motion: JointMotion | None = None

    @property
    def trajectory(self) -> np.ndarray:
        """``(T, n)`` the frame's best trajectory in the dataset's joints."""
        return self.prediction.trajectories[0] if self.tool_motion is None else self.tool_motion.joints[0]


class Replanner:
    """Plans the motion of every frame of a moving scene at camera rate.

    The first frame (and the first after :meth:`reset`) gets a cold TTO, the run's ``tto`` config; each later frame
    starts from the previous frame's hull weights (:func:`test_time_optimise` ``start_weights``), or from a better
    training demo (``config.recheck``), and takes ``config.steps`` steps of ``config.pixels_per_scene`` pixels. The
    motion is decoded as :func:`nfmp.predict.predict` does. With the ``blend`` objective every frame is solved exactly, on a
    basis rendered once at the first frame, so warm and cold frames give the same weights (each frame's
    reconstruction error is still estimated on ``config.error_pixels``).
    """

    def __init__(self, run: TrainedRun, config: ReplanConfig | None = None, time_steps: int | None = None) -> None:
        self.run, self.config = run, config or ReplanConfig()
        self.time_steps = run.dataset.trajectory_steps if time_steps is None else time_steps
        if self.time_steps < 2:
            raise ConfigError(f"need at least 2 time steps, got {self.time_steps}")
        self.warm_tto = dataclasses.replace(
            run.config.tto, steps=self.config.steps, pixels_per_scene=self.config.pixels_per_scene, lr=self.config.lr, anneal_until=0.0, starts=1
        )
        self._basis: torch.Tensor | None = None  # (N_train, F) the blend objective's basis, from the first frame
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame: the next one is planned cold."""
        self._weights: np.ndarray | None = None  # (1, N_train) the previous frame's hull weights

    def plan(self, scene: Any) -> ReplanFrame:
        """Plan one frame ``scene`` (an observation of the run's scene modality, e.g. an ``(H, W, 3)`` image)."""
        started = time.perf_counter()
        run = self.run
        run.modality.check_compatible([scene], run.dataset.scene_signature, "scene")
        batch = SceneBatch(run.modality, [scene])
        if run.config.tto.objective == "blend" and self._basis is None:
            self._basis = blend_basis(run.model, batch, run.config.tto)
        if self._weights is None:
            result = test_time_optimise(run.model, batch, run.config.tto, basis=self._basis, reading=run.reading)
        else:
            result = test_time_optimise(
                run.model, batch, self.warm_tto, start_weights=self._weights, recheck=self.config.recheck,
                error_samples=self.config.error_pixels, basis=self._basis, reading=run.reading,
            )
        self._weights = result.weights
        prediction = decoded_prediction(run, batch, result, self.time_steps)
        tool_motion = None if run.tool_space is None else run.tool_space.joint_motion(prediction.trajectories)
        start = "cold" if result.warm is None else "warm" if result.warm[0] else "demo"
        return ReplanFrame(prediction, time.perf_counter() - started, start, tool_motion)


def read_frames(folder: Path, trained_on: DatasetSummary) -> tuple[list[str], list[Any], np.ndarray | None]:
    """The frames in ``folder`` for a run trained on ``trained_on``: their names, scenes and the expert trajectories
    ``(F, T, n)`` at the run's time steps, from a dataset folder (its demos in order) or, for a run on images,
    the ``.png`` files in name order (no trajectories: ``None``); :class:`DatasetError` naming the folder otherwise."""
    if not folder.is_dir():
        raise DatasetError(folder, "no such folder of frames")
    if (folder / "manifest.json").exists():
        dataset = load_dataset(folder)
        if dataset.joint_names != list(trained_on.joint_names):
            raise DatasetError(folder, f"its joints {dataset.joint_names} are not the run's {trained_on.joint_names}")
        return [d.name for d in dataset.demos], dataset.scene_list(), dataset.trajectories(trained_on.trajectory_steps)
    if trained_on.scene_modality != "rgb":
        raise DatasetError(folder, f"a run on {trained_on.scene_modality} scenes replays a dataset folder, not images")
    images = sorted(folder.glob("*.png"))
    if not images:
        raise DatasetError(folder, "neither a dataset folder (manifest.json) nor a folder of .png frames")
    return [p.name for p in images], [read_scene_file(p, "rgb") for p in images], None
