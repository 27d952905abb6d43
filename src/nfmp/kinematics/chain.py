"""Forward and inverse kinematics of a dataset's joints with Pinocchio (the ``kinematics`` extra).

:class:`Kinematics` builds the URDF's kinematic tree, locks every joint the dataset does not name at its neutral
position, and maps the dataset's column order onto the tree's. Its inverse kinematics follows a tool path row by
row: each row starts from the previous row's solution (the first from a given seed), so consecutive rows stay on
one IK branch, and takes damped Gauss-Newton steps on the pose error ``log6(current^-1 target)``, each clipped to
the joint limits and to ``max_step`` around the previous row. What is left of the error is reported per row; the
caller decides what is too much (:class:`nfmp.kinematics.tool_space.ToolSpace`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.errors import ConfigError, DatasetError
from nfmp.kinematics.description import RobotDescription

INSTALL_HINT = "pip install 'nfmp[kinematics]'"
MAX_ITERATIONS = 60
"""Gauss-Newton steps per row at most (a row seeded by its neighbour converges in 2-4)."""
CONVERGED = 1e-14
"""Squared norm of the 6-D pose error (m, rad) below which a row stops iterating."""
DAMPING = 1e-8
"""Levenberg damping of the step, relative to the squared error; keeps the step finite near singularities."""


def require_pinocchio():
    """Import and return :mod:`pinocchio`, or raise :class:`ConfigError` with the install hint."""
    try:
        import pinocchio
    except ImportError:
        raise ConfigError(f"motions in tool space need Pinocchio, which is not installed; run: {INSTALL_HINT}") from None
    return pinocchio


@dataclass(frozen=True)
class IKSolution:
    """Joint angles that follow a tool path, and how far each row stays from it.

    Attributes:
        joints: ``(T, n)`` in the dataset's column order.
        position_residuals: ``(T,)`` distance (m) from each row's tool position to the asked one.
        rotation_residuals: ``(T,)`` angle (rad) between each row's tool orientation and the asked one.
    """

    joints: np.ndarray
    position_residuals: np.ndarray
    rotation_residuals: np.ndarray


class Kinematics:
    """The kinematic chain from the URDF's root to the tool frame, over the dataset's joints ``joint_names``.

    ``joint_limits`` (``{joint: (low, high)}``, the dataset's declared limits) narrow the URDF's own.
    """

    def __init__(self, description: RobotDescription, joint_names: list[str], joint_limits: dict | None = None) -> None:
        pin = require_pinocchio()
        self._pin = pin
        description.check(joint_names)
        try:
            full = pin.buildModelFromXML(description.urdf)
        except (RuntimeError, ValueError) as err:
            raise DatasetError(description.source, f"Pinocchio cannot build a model from the robot description ({err})") from None
        locked = [full.getJointId(name) for name in list(full.names)[1:] if name not in joint_names]
        self.model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        self.data = self.model.createData()
        self.joint_names = list(joint_names)
        self.order = np.array([self.model.joints[self.model.getJointId(name)].idx_q for name in joint_names])
        """For each dataset column, its index in the tree's configuration vector."""
        if not self.model.existFrame(description.tool_frame):
            raise DatasetError(description.source, f"Pinocchio finds no frame {description.tool_frame!r} for the tool")
        self.frame = self.model.getFrameId(description.tool_frame)
        low, high = self.model.lowerPositionLimit.copy(), self.model.upperPositionLimit.copy()
        for name, (lower, upper) in (joint_limits or {}).items():
            at = self.order[self.joint_names.index(name)]
            low[at], high[at] = max(low[at], lower), min(high[at], upper)
        self.lower, self.upper = low, high

    def _tree_order(self, joints: np.ndarray) -> np.ndarray:
        q = np.empty(self.model.nq)
        q[self.order] = joints
        return q

    def forward(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool rotations ``(T, 3, 3)`` and positions ``(T, 3)`` (m) of joint rows ``joints (T, n)``."""
        joints = np.asarray(joints, dtype=np.float64)
        rotations, positions = np.empty((len(joints), 3, 3)), np.empty((len(joints), 3))
        for row, q in enumerate(joints):
            self._pin.framesForwardKinematics(self.model, self.data, self._tree_order(q))
            placement = self.data.oMf[self.frame]
            rotations[row], positions[row] = placement.rotation, placement.translation
        return rotations, positions

    def link_poses(self, joints: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Every link's pose along joint rows ``joints (T, n)``: the link names ``(L,)``, rotations ``(T, L, 3, 3)``
        and positions ``(T, L, 3)`` (m) in the URDF's root frame (what a viewer draws the robot with)."""
        pin = self._pin
        frames = [k for k, frame in enumerate(self.model.frames) if frame.type == pin.FrameType.BODY]
        joints = np.asarray(joints, dtype=np.float64)
        rotations, positions = np.empty((len(joints), len(frames), 3, 3)), np.empty((len(joints), len(frames), 3))
        for row, q in enumerate(joints):
            pin.framesForwardKinematics(self.model, self.data, self._tree_order(q))
            for column, frame in enumerate(frames):
                placement = self.data.oMf[frame]
                rotations[row, column], positions[row, column] = placement.rotation, placement.translation
        return [self.model.frames[k].name for k in frames], rotations, positions

    def inverse(self, rotations: np.ndarray, positions: np.ndarray, seed: np.ndarray, max_step: float | None = None) -> IKSolution:
        """Joint rows putting the tool at ``rotations (T, 3, 3)`` / ``positions (T, 3)``, row by row from ``seed (n,)``
        (dataset order), each row within the joint limits and at most ``max_step`` from the previous one (the first
        from the seed clipped to the limits)."""
        pin = self._pin
        q = np.clip(self._tree_order(np.asarray(seed, dtype=np.float64)), self.lower, self.upper)
        count = len(positions)
        joints, position_residuals, rotation_residuals = np.empty((count, self.model.nq)), np.empty(count), np.empty(count)
        identity = np.eye(self.model.nv)
        for row in range(count):
            target = pin.SE3(np.asarray(rotations[row], dtype=np.float64), np.asarray(positions[row], dtype=np.float64))
            low, high = self.lower, self.upper
            if max_step is not None and row > 0:
                low, high = np.maximum(low, q - max_step), np.minimum(high, q + max_step)
            for _ in range(MAX_ITERATIONS):
                pin.framesForwardKinematics(self.model, self.data, q)
                offset = self.data.oMf[self.frame].actInv(target)
                error = pin.log6(offset).vector
                squared = float(error @ error)
                if squared < CONVERGED:
                    break
                jacobian = pin.Jlog6(offset) @ pin.computeFrameJacobian(self.model, self.data, q, self.frame, pin.LOCAL)
                step = np.linalg.solve(jacobian.T @ jacobian + (DAMPING + squared * 1e-3) * identity, jacobian.T @ error)
                moved = np.clip(q + step, low, high)
                if np.array_equal(moved, q):
                    break
                q = moved
            pin.framesForwardKinematics(self.model, self.data, q)
            reached = self.data.oMf[self.frame]
            joints[row] = q
            position_residuals[row] = np.linalg.norm(reached.translation - target.translation)
            rotation_residuals[row] = np.linalg.norm(pin.log3(reached.rotation.T @ target.rotation))
        return IKSolution(joints[:, self.order], position_residuals, rotation_residuals)
