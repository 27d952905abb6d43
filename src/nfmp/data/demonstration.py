"""In-memory demonstrations: a scene observation paired with the motion (or motions) an expert made in it."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nfmp.codecs import SceneCodec, scene_codec
from nfmp.errors import ConfigError, DatasetError
from nfmp.kinematics import RobotDescription
from nfmp.safety import MotionLimits


@dataclass
class Trajectory:
    """One demonstrated motion.

    Attributes:
        values: ``(T, n)`` float64, one row per time stamp, one column per joint or coordinate.
        times: ``(T,)`` strictly increasing time stamps normalised to [0, 1] (first 0, last 1); evenly spaced when
            not given.
    """

    values: np.ndarray
    times: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.values = np.asarray(self.values, dtype=np.float64)
        if self.times is None:
            self.times = np.linspace(0.0, 1.0, len(self.values))
        self.times = np.asarray(self.times, dtype=np.float64)

    def resampled(self, steps: int) -> np.ndarray:
        """The values on ``linspace(0, 1, steps)``: ``(steps, n)``."""
        return resample_trajectory(self.times, self.values, steps)


@dataclass
class Demonstration:
    """One scene and the motion(s) an expert made in it.

    Attributes:
        name: unique name inside its dataset (also its folder name on disk).
        scene: the scene observation, as its modality holds it (for ``rgb`` an ``(H, W, 3)`` uint8 image).
        trajectories: one or more demonstrated motions in this scene (several when more than one is right,
            e.g. around either end of a wall).
        task_parameters: optional named scalars describing the scene (used by baselines, never by NFMP).
    """

    name: str
    scene: Any
    trajectories: list[Trajectory]
    task_parameters: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.trajectories = list(self.trajectories)
        self.task_parameters = {str(k): float(v) for k, v in self.task_parameters.items()}


@dataclass
class DemonstrationSet:
    """A dataset: shared metadata and a list of demonstrations.

    Attributes:
        task: task name (free text, e.g. ``peg-in-hole``).
        scene_modality: the name of a registered scene modality (its codec: :data:`nfmp.codecs.SCENE_CODECS`).
        joint_names: one name per trajectory column.
        units: unit of the trajectory values (``rad`` for joint angles, ``m`` for positions).
        demos: the demonstrations.
        task_parameter_bounds: optional ``{name: (low, high)}``; every demo then carries every name.
        metadata: free-form JSON-serialisable information (generator settings, provenance).
        joint_limits: optional ``{joint: (low, high)}`` for every joint, in ``units`` (:mod:`nfmp.safety`).
        max_joint_step: optional largest change of any joint per step of a 100-row trajectory (:mod:`nfmp.safety`).
        robot: optional robot description (URDF and tool frame) whose joints the trajectory columns are; with it a
            method can learn the motions as tool poses (:mod:`nfmp.kinematics`, ``motion_space``).
    """

    task: str
    scene_modality: str
    joint_names: list[str]
    units: str
    demos: list[Demonstration]
    task_parameter_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    joint_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    max_joint_step: float | None = None
    robot: RobotDescription | None = None

    def __len__(self) -> int:
        return len(self.demos)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def task_parameter_names(self) -> list[str]:
        return list(self.task_parameter_bounds)

    @property
    def codec(self) -> SceneCodec:
        """The codec of :attr:`scene_modality` (reading, writing and validating its observations)."""
        return scene_codec(self.scene_modality)

    @property
    def has_several_trajectories(self) -> bool:
        """Whether some scene has more than one demonstrated trajectory."""
        return any(len(d.trajectories) > 1 for d in self.demos)

    def scene_list(self) -> list[Any]:
        """Every demo's scene observation, in order."""
        return [d.scene for d in self.demos]

    def scenes(self) -> np.ndarray:
        """All scenes stacked by their codec (``(N, H, W, 3)`` uint8 for RGB)."""
        return self.codec.stack(self.scene_list())

    def trajectories(self, steps: int) -> np.ndarray:
        """The trajectory of every demo resampled onto ``linspace(0, 1, steps)``: ``(N, steps, n)`` float64.

        Only for datasets with one trajectory per scene; see :meth:`trajectory_groups` and
        :meth:`one_trajectory_per_demo` otherwise.
        """
        if self.has_several_trajectories:
            raise DatasetError(
                "dataset", "some scenes have several trajectories; use trajectory_groups() (or one_trajectory_per_demo())"
            )
        return np.stack([d.trajectories[0].resampled(steps) for d in self.demos])

    def trajectory_groups(self, steps: int) -> list[np.ndarray]:
        """Per demo, its trajectories resampled onto ``linspace(0, 1, steps)``: ``[(K_i, steps, n), ...]``."""
        return [np.stack([t.resampled(steps) for t in d.trajectories]) for d in self.demos]

    def one_trajectory_per_demo(self) -> DemonstrationSet:
        """The same data with one demo per (scene, trajectory) pair, for methods that take one motion per scene.

        A scene with K trajectories becomes demos ``<name>#0 .. <name>#K-1``; a dataset that already has one
        trajectory per scene is returned as it is.
        """
        if not self.has_several_trajectories:
            return self
        demos = [
            Demonstration(f"{d.name}#{k}" if len(d.trajectories) > 1 else d.name, d.scene, [t], d.task_parameters)
            for d in self.demos
            for k, t in enumerate(d.trajectories)
        ]
        return dataclasses.replace(self, demos=demos)

    def task_parameter_matrix(self) -> np.ndarray:
        """``(N, m)`` task parameters in the order of :attr:`task_parameter_names`."""
        names = self.task_parameter_names
        return np.array([[d.task_parameters[n] for n in names] for d in self.demos], dtype=np.float64)

    def summary(self) -> str:
        """A few human-readable lines: task, counts, shapes, units and task-parameter bounds."""
        every = [t for d in self.demos for t in d.trajectories]
        lengths = sorted({len(t.values) for t in every})
        values = np.concatenate([t.values for t in every])
        lines = [
            f"task: {self.task}   scene modality: {self.scene_modality}   demos: {len(self)}   trajectories: {len(every)}",
            f"scene: {self.codec.signature(self.demos[0].scene)}   time steps: {lengths[0]}..{lengths[-1]}",
            f"joints ({self.units}): " + ", ".join(
                f"{n} [{lo:.3g}, {hi:.3g}]" for n, lo, hi in zip(self.joint_names, values.min(0), values.max(0))
            ),
        ]
        if self.robot is not None:
            lines.append(f"robot: {self.robot.source}   tool frame: {self.robot.tool_frame}")
        if self.task_parameter_bounds:
            lines.append("task parameters: " + ", ".join(f"{k} [{lo:.3g}, {hi:.3g}]" for k, (lo, hi) in self.task_parameter_bounds.items()))
        return "\n".join(lines)

    def validate(self, where: str = "dataset") -> None:
        """Raise :class:`DatasetError` naming the demo and the problem if anything is inconsistent."""
        self.validate_header(where)
        if not self.demos:
            raise DatasetError(where, "the dataset has no demonstrations")
        names = [d.name for d in self.demos]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise DatasetError(where, f"duplicate demo names: {duplicates}")
        first = None
        for demo in self.demos:
            first = self.validate_demo(demo, where, first)

    def validate_header(self, where: str = "dataset") -> None:
        """Check everything but the demos: codec, joint names, task-parameter bounds, motion limits, robot."""
        try:
            self.codec
        except ConfigError as err:
            raise DatasetError(where, str(err)) from None
        if not self.joint_names:
            raise DatasetError(where, "joint_names is empty")
        if len(set(self.joint_names)) != len(self.joint_names):
            raise DatasetError(where, f"joint_names has duplicates: {self.joint_names}")
        for low_high_name, (low, high) in self.task_parameter_bounds.items():
            if not (np.isfinite(low) and np.isfinite(high) and low <= high):
                raise DatasetError(where, f"task parameter {low_high_name!r} has invalid bounds ({low}, {high})")
        _validate_limits(self, where)
        if self.robot is not None:
            self.robot.check(self.joint_names)

    def validate_demo(self, demo: Demonstration, where: str = "dataset", first_signature: list | None = None) -> list:
        """Check one demo against this dataset's header (its scene, trajectories, task parameters and motion
        limits) and, where the modality needs one size, its scene against ``first_signature`` (the first demo's);
        returns the signature to compare later demos with. Lets a writer check demos one at a time."""
        codec = self.codec
        at = f"{where}: demo {demo.name!r}"
        _validate_demo(demo, self, codec, at)
        signature = codec.signature(demo.scene)
        if codec.one_signature and first_signature is not None and signature != first_signature:
            raise DatasetError(at, f"scene has {signature}, but the first demo's has {first_signature}; all {codec.name} scenes must match")
        limits = MotionLimits.of(self)
        for trajectory in demo.trajectories:
            found = limits.violations(trajectory.values[None], self.joint_names, [f"demo {demo.name!r}"])
            if found:
                raise DatasetError(where, f"a demonstration breaks the declared limits: {found[0]}")
        return signature if first_signature is None else first_signature


def _validate_limits(dataset: DemonstrationSet, where: str) -> None:
    """Declared motion limits must be well formed and cover every joint (each demo is checked against them by
    :meth:`DemonstrationSet.validate_demo`)."""
    if dataset.joint_limits:
        if sorted(dataset.joint_limits) != sorted(dataset.joint_names):
            raise DatasetError(where, f"joint_limits names {sorted(dataset.joint_limits)}, but the joints are {dataset.joint_names}")
        for joint, (low, high) in dataset.joint_limits.items():
            if not (np.isfinite(low) and np.isfinite(high) and low < high):
                raise DatasetError(where, f"joint_limits[{joint!r}] must be finite with low < high, got ({low}, {high})")
    step = dataset.max_joint_step
    if step is not None and not (np.isfinite(step) and step > 0):
        raise DatasetError(where, f"max_joint_step must be a positive number, got {step}")


def _validate_demo(demo: Demonstration, dataset: DemonstrationSet, codec: SceneCodec, where: str) -> None:
    codec.validate(demo.scene, where)
    if not demo.trajectories:
        raise DatasetError(where, "has no trajectory")
    for index, trajectory in enumerate(demo.trajectories):
        at = where if len(demo.trajectories) == 1 else f"{where} trajectory {index}"
        validate_trajectory(trajectory.values, trajectory.times, dataset.num_joints, at)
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
