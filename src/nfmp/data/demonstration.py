"""In-memory demonstrations: a scene observation paired with the motion an expert made in it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nfmp.errors import DatasetError

SCENE_MODALITIES = ("rgb",)


@dataclass
class Demonstration:
    """One demonstration.

    Attributes:
        name: unique name inside its dataset (also its folder name on disk).
        scene: the scene observation; for the ``rgb`` modality an ``(H, W, 3)`` uint8 image.
        trajectory: ``(T, n)`` float64 motion, one row per time stamp, one column per joint or coordinate.
        times: ``(T,)`` strictly increasing time stamps normalised to [0, 1] (first 0, last 1).
        task_parameters: optional named scalars describing the scene (used by baselines, never by NFMP).
    """

    name: str
    scene: np.ndarray
    trajectory: np.ndarray
    times: np.ndarray | None = None
    task_parameters: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.trajectory = np.asarray(self.trajectory, dtype=np.float64)
        if self.times is None:
            self.times = np.linspace(0.0, 1.0, len(self.trajectory))
        self.times = np.asarray(self.times, dtype=np.float64)
        self.task_parameters = {str(k): float(v) for k, v in self.task_parameters.items()}


@dataclass
class DemonstrationSet:
    """A dataset: shared metadata and a list of demonstrations.

    Attributes:
        task: task name (free text, e.g. ``peg-in-hole``).
        scene_modality: one of :data:`SCENE_MODALITIES`.
        joint_names: one name per trajectory column.
        units: unit of the trajectory values (``rad`` for joint angles, ``m`` for positions).
        demos: the demonstrations.
        task_parameter_bounds: optional ``{name: (low, high)}``; every demo then carries every name.
        metadata: free-form JSON-serialisable information (generator settings, provenance).
    """

    task: str
    scene_modality: str
    joint_names: list[str]
    units: str
    demos: list[Demonstration]
    task_parameter_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.demos)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def task_parameter_names(self) -> list[str]:
        return list(self.task_parameter_bounds)

    def scenes(self) -> np.ndarray:
        """All scenes stacked: ``(N, H, W, 3)`` uint8 for RGB."""
        return np.stack([d.scene for d in self.demos])

    def trajectories(self, steps: int) -> np.ndarray:
        """All trajectories resampled onto ``linspace(0, 1, steps)``: ``(N, steps, n)`` float64."""
        return np.stack([resample_trajectory(d.times, d.trajectory, steps) for d in self.demos])

    def task_parameter_matrix(self) -> np.ndarray:
        """``(N, m)`` task parameters in the order of :attr:`task_parameter_names`."""
        names = self.task_parameter_names
        return np.array([[d.task_parameters[n] for n in names] for d in self.demos], dtype=np.float64)

    def summary(self) -> str:
        """A few human-readable lines: task, counts, shapes, units and task-parameter bounds."""
        lengths = sorted({len(d.trajectory) for d in self.demos})
        values = np.concatenate([d.trajectory for d in self.demos])
        lines = [
            f"task: {self.task}   scene modality: {self.scene_modality}   demos: {len(self)}",
            f"scene shape: {self.demos[0].scene.shape}   time steps: {lengths[0]}..{lengths[-1]}",
            f"joints ({self.units}): " + ", ".join(
                f"{n} [{lo:.3g}, {hi:.3g}]" for n, lo, hi in zip(self.joint_names, values.min(0), values.max(0))
            ),
        ]
        if self.task_parameter_bounds:
            lines.append("task parameters: " + ", ".join(f"{k} [{lo:.3g}, {hi:.3g}]" for k, (lo, hi) in self.task_parameter_bounds.items()))
        return "\n".join(lines)

    def validate(self, where: str = "dataset") -> None:
        """Raise :class:`DatasetError` naming the demo and the problem if anything is inconsistent."""
        if self.scene_modality not in SCENE_MODALITIES:
            raise DatasetError(where, f"unknown scene modality {self.scene_modality!r}; known: {', '.join(SCENE_MODALITIES)}")
        if not self.joint_names:
            raise DatasetError(where, "joint_names is empty")
        if len(set(self.joint_names)) != len(self.joint_names):
            raise DatasetError(where, f"joint_names has duplicates: {self.joint_names}")
        if not self.demos:
            raise DatasetError(where, "the dataset has no demonstrations")
        names = [d.name for d in self.demos]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise DatasetError(where, f"duplicate demo names: {duplicates}")
        for low_high_name, (low, high) in self.task_parameter_bounds.items():
            if not (np.isfinite(low) and np.isfinite(high) and low <= high):
                raise DatasetError(where, f"task parameter {low_high_name!r} has invalid bounds ({low}, {high})")
        first_shape = self.demos[0].scene.shape
        for demo in self.demos:
            _validate_demo(demo, self, f"{where}: demo {demo.name!r}")
            if demo.scene.shape != first_shape:
                raise DatasetError(
                    f"{where}: demo {demo.name!r}",
                    f"scene has shape {demo.scene.shape}, but the first demo's is {first_shape}; all scenes must match",
                )


def _validate_demo(demo: Demonstration, dataset: DemonstrationSet, where: str) -> None:
    validate_scene(demo.scene, dataset.scene_modality, where)
    validate_trajectory(demo.trajectory, demo.times, dataset.num_joints, where)
    expected = set(dataset.task_parameter_bounds)
    given = set(demo.task_parameters)
    if given != expected:
        raise DatasetError(
            where,
            f"task parameters {sorted(given)} do not match the dataset's declared names {sorted(expected)}",
        )
    for key, value in demo.task_parameters.items():
        if not np.isfinite(value):
            raise DatasetError(where, f"task parameter {key!r} is not finite ({value})")


def validate_scene(scene: np.ndarray, modality: str, where: str) -> None:
    """Check a scene array for ``modality``; raise :class:`DatasetError` otherwise."""
    if modality == "rgb":
        if scene.ndim != 3 or scene.shape[2] != 3:
            raise DatasetError(where, f"an RGB scene must have shape (H, W, 3), got {scene.shape}")
        if scene.dtype != np.uint8:
            raise DatasetError(where, f"an RGB scene must be uint8, got {scene.dtype}")
        if scene.shape[0] < 2 or scene.shape[1] < 2:
            raise DatasetError(where, f"the image is too small: {scene.shape[1]}x{scene.shape[0]} pixels")
    else:
        raise DatasetError(where, f"unknown scene modality {modality!r}")


def validate_trajectory(trajectory: np.ndarray, times: np.ndarray, num_joints: int, where: str) -> None:
    """Check a ``(T, n)`` trajectory and its ``(T,)`` normalised times."""
    if trajectory.ndim != 2:
        raise DatasetError(where, f"the trajectory must be a 2-D array (T, n), got shape {trajectory.shape}")
    if trajectory.shape[1] != num_joints:
        raise DatasetError(
            where, f"the trajectory has {trajectory.shape[1]} columns but the dataset declares {num_joints} joints"
        )
    if trajectory.shape[0] < 2:
        raise DatasetError(where, f"the trajectory needs at least 2 time steps, got {trajectory.shape[0]}")
    bad_rows = np.flatnonzero(~np.isfinite(trajectory).all(axis=1))
    if bad_rows.size:
        raise DatasetError(where, f"the trajectory has NaN or infinite values in row(s) {bad_rows[:5].tolist()}")
    if times.shape != (trajectory.shape[0],):
        raise DatasetError(where, f"times has shape {times.shape}, expected ({trajectory.shape[0]},)")
    if not np.isfinite(times).all():
        raise DatasetError(where, "times has NaN or infinite values")
    if np.any(np.diff(times) <= 0):
        raise DatasetError(where, "time stamps must be strictly increasing")
    if times[0] != 0.0 or times[-1] != 1.0:
        raise DatasetError(where, f"normalised times must run from 0 to 1, got {times[0]} .. {times[-1]}")


def normalise_times(stamps: np.ndarray) -> np.ndarray:
    """Map strictly increasing time stamps (any unit) onto [0, 1]: ``(T,) -> (T,)``."""
    stamps = np.asarray(stamps, dtype=np.float64)
    span = stamps[-1] - stamps[0]
    normalised = (stamps - stamps[0]) / span if span > 0 else stamps - stamps[0]
    normalised[-1] = 1.0
    return normalised


def resample_trajectory(times: np.ndarray, trajectory: np.ndarray, steps: int) -> np.ndarray:
    """Linearly resample ``(T, n)`` samples at ``times`` onto ``linspace(0, 1, steps)``: returns ``(steps, n)``."""
    grid = np.linspace(0.0, 1.0, steps)
    if len(times) == steps and np.array_equal(times, grid):
        return trajectory.copy()
    return np.stack([np.interp(grid, times, trajectory[:, j]) for j in range(trajectory.shape[1])], axis=1)
