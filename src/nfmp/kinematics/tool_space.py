"""What a method fitted in tool space remembers, and the two conversions it needs.

A method whose ``motion_space`` is ``tool`` (:func:`nfmp.auto.resolved_motion_space`) learns every demonstrated
joint trajectory as the tool poses forward kinematics gives for it (:meth:`ToolSpace.learned_dataset`: 9 columns,
:data:`nfmp.kinematics.TOOL_POSE_NAMES`), and its predicted tool paths are turned back into joint trajectories by
inverse kinematics (:meth:`ToolSpace.joint_motion`): each path from the demonstrated start whose tool pose is
nearest the path's first row, row by row within the joint limits and ``max_joint_step``. The rows IK cannot reach
within :data:`POSITION_TOLERANCE` and :data:`ROTATION_TOLERANCE` are named by :meth:`JointMotion.unreachable`;
``nfmp predict`` refuses them (``--force`` writes them anyway).

The state (:meth:`ToolSpace.state`) is plain JSON in the run's metadata: the URDF text, the tool frame, the joints,
their limits and the demonstrated start rows, so that a run predicts on a machine without the training files.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nfmp.errors import CheckpointError, DatasetError
from nfmp.kinematics.description import RobotDescription
from nfmp.kinematics.pose import TOOL_POSE_NAMES, feature_poses, pose_features
from nfmp.safety import STEP_ROWS

if TYPE_CHECKING:
    from nfmp.data import DemonstrationSet
    from nfmp.kinematics.chain import Kinematics

POSITION_TOLERANCE = 1e-3
"""Largest distance (m) between a predicted tool position and the one IK reaches that counts as reached."""
ROTATION_TOLERANCE = float(np.radians(0.5))
"""Largest angle (rad) between a predicted tool orientation and the one IK reaches that counts as reached."""


@dataclass(frozen=True)
class JointMotion:
    """Predicted tool paths and the joint trajectories IK found for them.

    Attributes:
        joints: ``(M, T, n)`` joint values in the dataset's units and column order.
        tool_paths: ``(M, T, 9)`` the predicted tool poses (:data:`nfmp.kinematics.TOOL_POSE_NAMES`).
        position_residuals: ``(M, T)`` m, per row, from the predicted tool position to the reached one.
        rotation_residuals: ``(M, T)`` rad, per row, between the predicted and the reached tool orientation.
    """

    joints: np.ndarray
    tool_paths: np.ndarray
    position_residuals: np.ndarray
    rotation_residuals: np.ndarray

    @classmethod
    def concatenate(cls, motions: list[JointMotion]) -> JointMotion:
        """Several predictions' motions as one, in order (e.g. the frames of a re-planned sequence)."""
        return cls(*(np.concatenate([getattr(m, f.name) for m in motions]) for f in dataclasses.fields(cls)))

    def unreachable(self, scene_names: list[str]) -> list[str]:
        """One line per scene with a row IK did not reach within tolerance, naming the scene, its worst row and the
        residual."""
        found = []
        for name, position, rotation in zip(scene_names, self.position_residuals, self.rotation_residuals):
            bad = (position > POSITION_TOLERANCE) | (rotation > ROTATION_TOLERANCE)
            if bad.any():
                row = int(np.argmax(np.maximum(position / POSITION_TOLERANCE, rotation / ROTATION_TOLERANCE)))
                found.append(
                    f"{name}: inverse kinematics misses {int(bad.sum())} of {len(bad)} rows, worst row {row} by "
                    f"{1000 * position[row]:.2f} mm and {np.degrees(rotation[row]):.2f} deg (tolerance "
                    f"{1000 * POSITION_TOLERANCE:g} mm, {np.degrees(ROTATION_TOLERANCE):g} deg)"
                )
        return found


class ToolSpace:
    """Forward and inverse kinematics of one fitted dataset's robot.

    Attributes:
        robot: the robot description (URDF text and tool frame).
        joint_names: the dataset's joints, in its column order.
        joint_limits: ``{joint: (low, high)}`` the dataset declares (IK keeps them; the URDF's own limits apply too).
        max_joint_step: the dataset's ``max_joint_step`` (:mod:`nfmp.safety`), or ``None``.
        start_joints: ``(P, n)`` the first row of every demonstrated trajectory, the seeds of IK.
    """

    def __init__(
        self,
        robot: RobotDescription,
        joint_names: list[str],
        joint_limits: dict[str, tuple[float, float]],
        max_joint_step: float | None,
        start_joints: np.ndarray,
    ) -> None:
        self.robot = robot
        self.joint_names = list(joint_names)
        self.joint_limits = {str(k): (float(v[0]), float(v[1])) for k, v in joint_limits.items()}
        self.max_joint_step = max_joint_step
        self.start_joints = np.asarray(start_joints, dtype=np.float64)
        self._kinematics: Kinematics | None = None
        self._start_features: np.ndarray | None = None

    @classmethod
    def of_dataset(cls, dataset: DemonstrationSet) -> ToolSpace:
        """The tool space of a joint dataset with a robot description; :class:`DatasetError` without one."""
        if dataset.robot is None:
            raise DatasetError(
                "training dataset",
                "motion_space 'tool' needs a robot description: name it in the manifest "
                '("robot": {"urdf": FILE, "tool_frame": FRAME}) or with --robot URDF --tool-frame FRAME',
            )
        starts = np.stack([t.values[0] for d in dataset.demos for t in d.trajectories])
        space = cls(dataset.robot, dataset.joint_names, dataset.joint_limits, dataset.max_joint_step, starts)
        space.start_features()  # builds the chain now: a bad URDF or frame fails before training starts
        return space

    @property
    def kinematics(self) -> Kinematics:
        """The Pinocchio chain, built on first use."""
        if self._kinematics is None:
            from nfmp.kinematics.chain import Kinematics

            self._kinematics = Kinematics(self.robot, self.joint_names, self.joint_limits)
        return self._kinematics

    def features(self, joints: np.ndarray) -> np.ndarray:
        """Joint rows ``(T, n)`` -> tool-pose features ``(T, 9)`` by forward kinematics."""
        return pose_features(*self.kinematics.forward(joints))

    def start_features(self) -> np.ndarray:
        """The tool poses ``(P, 9)`` of :attr:`start_joints`, computed once."""
        if self._start_features is None:
            self._start_features = self.features(self.start_joints)
        return self._start_features

    def learned_dataset(self, dataset: DemonstrationSet) -> DemonstrationSet:
        """``dataset`` with every trajectory replaced by its tool poses (same times), the columns
        :data:`TOOL_POSE_NAMES` (unit ``m`` for the positions; the axes have none), and no joint limits."""
        demos = [
            dataclasses.replace(d, trajectories=[dataclasses.replace(t, values=self.features(t.values)) for t in d.trajectories])
            for d in dataset.demos
        ]
        return dataclasses.replace(
            dataset, joint_names=list(TOOL_POSE_NAMES), units="m", demos=demos, joint_limits={}, max_joint_step=None, robot=None
        )

    def joint_motion(self, tool_paths: np.ndarray) -> JointMotion:
        """IK of tool paths ``(M, T, 9)``: each from the demonstrated start nearest its first row, every row
        within the joint limits and ``max_joint_step`` (scaled to ``T`` rows)."""
        tool_paths = np.asarray(tool_paths, dtype=np.float64)
        starts = self.start_features()
        steps = tool_paths.shape[1]
        # a hair inside the bound, so that a step IK clipped to it passes the limit check (nfmp.safety) too
        max_step = None if self.max_joint_step is None else self.max_joint_step * (1 - 1e-9) * (STEP_ROWS - 1) / max(steps - 1, 1)
        joints, positions, rotations = [], [], []
        for path in tool_paths:
            seed = self.start_joints[np.argmin(np.linalg.norm(starts - path[0], axis=1))]
            solution = self.kinematics.inverse(*feature_poses(path), seed, max_step)
            joints.append(solution.joints)
            positions.append(solution.position_residuals)
            rotations.append(solution.rotation_residuals)
        return JointMotion(np.stack(joints), tool_paths, np.stack(positions), np.stack(rotations))

    def state(self) -> dict:
        """The JSON a run stores (:meth:`from_state` reads it)."""
        return {
            "robot": self.robot.to_dict(),
            "joint_names": self.joint_names,
            "joint_limits": {k: list(v) for k, v in self.joint_limits.items()},
            "max_joint_step": self.max_joint_step,
            "start_joints": self.start_joints.tolist(),
        }

    @classmethod
    def from_state(cls, data: object, where: str) -> ToolSpace:
        """Read :meth:`state` output; :class:`CheckpointError` naming ``where`` when it is malformed."""
        try:
            robot = RobotDescription.from_dict(data["robot"], f"{where} (robot description)")
            space = cls(robot, data["joint_names"], data["joint_limits"], data["max_joint_step"], np.array(data["start_joints"], dtype=np.float64))
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise CheckpointError(where, f"its tool-space entry is incomplete or foreign ({err})") from None
        if space.start_joints.ndim != 2 or space.start_joints.shape[1] != len(space.joint_names):
            raise CheckpointError(where, f"its tool-space start rows have shape {space.start_joints.shape}, not (P, {len(space.joint_names)})")
        return space
