"""Motion limits checked before a trajectory is written for, or replayed on, a robot.

A dataset may declare ``joint_limits`` (``{joint: [low, high]}`` for every joint, in its units) and
``max_joint_step``: the largest change of any joint between consecutive rows of a trajectory of
:data:`STEP_ROWS` rows (for a trajectory of T rows the bound scales by ``(STEP_ROWS - 1) / (T - 1)``, so it is a
speed limit in normalised time and does not depend on the output resolution). A trained run remembers them and
``nfmp predict`` / ``nfmp execute`` refuse trajectories outside them unless ``--force``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from nfmp.errors import UnsafeOutputError


class DeclaresLimits(Protocol):
    """What declares motion limits: a :class:`nfmp.data.DemonstrationSet` or a run's
    :class:`nfmp.data.DatasetSummary`."""

    joint_limits: Mapping[str, Sequence[float]]
    max_joint_step: float | None

STEP_ROWS = 100
"""The resolution at which ``max_joint_step`` is stated."""


@dataclass(frozen=True)
class MotionLimits:
    """``joint_limits`` ``{joint: (low, high)}`` (empty: unchecked) and ``max_joint_step`` (``None``: unchecked)."""

    joint_limits: dict[str, tuple[float, float]]
    max_joint_step: float | None

    @classmethod
    def of(cls, declared: DeclaresLimits) -> MotionLimits:
        """The limits a dataset or a run's dataset summary declares; none when it declares none."""
        limits = {str(k): (float(v[0]), float(v[1])) for k, v in declared.joint_limits.items()}
        step = declared.max_joint_step
        return cls(limits, None if step is None else float(step))

    def violations(self, trajectories: np.ndarray, joint_names: list[str], scene_names: list[str]) -> list[str]:
        """One line per trajectory of ``trajectories (S, T, n)`` that leaves the limits, naming scene and joint."""
        found = []
        for name, trajectory in zip(scene_names, np.asarray(trajectories, dtype=np.float64)):
            for column, joint in enumerate(joint_names):
                if joint in self.joint_limits:
                    low, high = self.joint_limits[joint]
                    values = trajectory[:, column]
                    if values.min() < low or values.max() > high:
                        found.append(f"{name}: {joint} reaches [{values.min():.4g}, {values.max():.4g}], outside its limits [{low:.4g}, {high:.4g}]")
            if self.max_joint_step is not None and len(trajectory) > 1:
                steps = np.abs(np.diff(trajectory, axis=0)) * (len(trajectory) - 1) / (STEP_ROWS - 1)
                row, column = np.unravel_index(steps.argmax(), steps.shape)
                if steps[row, column] > self.max_joint_step:
                    found.append(
                        f"{name}: {joint_names[column]} moves {steps[row, column]:.4g} per step (of {STEP_ROWS}) after row {row}, "
                        f"more than max_joint_step {self.max_joint_step:.4g}"
                    )
        return found

    def enforce(self, trajectories: np.ndarray, joint_names: list[str], scene_names: list[str], force: bool) -> list[str]:
        """Raise :class:`UnsafeOutputError` listing the violations, or with ``force`` return them (to be warned about)."""
        found = self.violations(trajectories, joint_names, scene_names)
        if found and not force:
            raise UnsafeOutputError("trajectories outside the motion limits (nothing written; --force to override): " + "; ".join(found))
        return found
