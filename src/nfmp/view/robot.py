"""The robot of a URDF drawn along a joint trajectory: its links as segments from each link's origin to its
children's, its link origins as points and the tool tip, one pose per step of the ``step`` timeline.

The link poses come from Pinocchio's forward kinematics (:meth:`nfmp.kinematics.chain.Kinematics.link_poses`); the
URDF's meshes are not drawn (the UR10's are COLLADA files, which Rerun does not read), so the robot is a stick figure
whose links are where the URDF puts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.kinematics import RobotDescription
from nfmp.view import require_rerun

STEP_TIMELINE = "step"
"""The timeline of a trajectory's time steps (sequence 0 .. T-1)."""


@dataclass(frozen=True)
class RobotPoses:
    """A robot along a trajectory of T steps.

    Attributes:
        links: ``(T, L, 3)`` the link origins (m, the URDF's root frame) that a segment ends at.
        segments: ``(E, 2)`` indices into the L links: each joint's parent and child link, where they are apart.
        tool: ``(T, 3)`` the tool frame's origin (m).
    """

    links: np.ndarray
    segments: np.ndarray
    tool: np.ndarray


class RobotFigure:
    """Forward kinematics of ``description`` over the dataset's ``joint_names``, for drawing (needs Pinocchio,
    the ``kinematics`` extra)."""

    def __init__(self, description: RobotDescription, joint_names: list[str]) -> None:
        from nfmp.kinematics.chain import Kinematics

        self.kinematics = Kinematics(description, joint_names)
        self.joint_edges = [(j.find("parent").get("link"), j.find("child").get("link")) for j in description.tree().findall("joint")]

    def poses(self, joints: np.ndarray) -> RobotPoses:
        """The robot at the rows of ``joints (T, n)``."""
        names, _, positions = self.kinematics.link_poses(joints)
        index = {name: k for k, name in enumerate(names)}
        segments = np.array([(index[a], index[b]) for a, b in self.joint_edges if a in index and b in index], dtype=np.int64).reshape(-1, 2)
        # A URDF has many links at one place (flanges, frames of fixed joints): drawing them again only makes the
        # recording larger.
        moving = np.linalg.norm(positions[:, segments[:, 0]] - positions[:, segments[:, 1]], axis=2).max(axis=0, initial=0.0) > 1e-9
        segments = segments[moving]
        used = np.unique(segments) if len(segments) else np.arange(positions.shape[1])
        _, tool = self.kinematics.forward(joints)
        return RobotPoses(positions[:, used], np.searchsorted(used, segments).reshape(-1, 2), tool)

    def tool_path(self, joints: np.ndarray) -> np.ndarray:
        """``(T, 3)`` the tool frame's origin along ``joints (T, n)``."""
        return self.kinematics.forward(joints)[1]


def log_robot(rec, path: str, poses: RobotPoses, colour: tuple[int, ...], radius: float = 0.012) -> None:
    """Log ``poses`` to the recording stream ``rec`` under ``path`` on the ``step`` timeline: ``path/links``
    (segments of ``radius`` m), ``path/joints`` (link origins) and ``path/tool`` (the tool tip), in ``colour``."""
    rr = require_rerun()
    steps, count = poses.links.shape[:2]
    time = [rr.TimeColumn(STEP_TIMELINE, sequence=np.arange(steps))]
    segments = poses.links[:, poses.segments]
    rec.send_columns(
        f"{path}/links",
        indexes=time,
        columns=rr.LineStrips3D.columns(strips=segments.reshape(-1, 2, 3)).partition(np.full(steps, len(poses.segments))),
    )
    rec.log(f"{path}/links", rr.LineStrips3D.from_fields(colors=[colour], radii=[radius]), static=True)
    rec.send_columns(f"{path}/joints", indexes=time, columns=rr.Points3D.columns(positions=poses.links.reshape(-1, 3)).partition(np.full(steps, count)))
    rec.log(f"{path}/joints", rr.Points3D.from_fields(colors=[colour], radii=[1.6 * radius]), static=True)
    log_tool(rec, f"{path}/tool", poses.tool, colour, 2.5 * radius)


def log_tool(rec, path: str, positions: np.ndarray, colour: tuple[int, ...], radius: float) -> None:
    """The tool tip at ``positions (T, 3)`` (m) as the point ``path`` at each step of the ``step`` timeline."""
    rr = require_rerun()
    time = [rr.TimeColumn(STEP_TIMELINE, sequence=np.arange(len(positions)))]
    rec.send_columns(path, indexes=time, columns=rr.Points3D.columns(positions=positions))
    rec.log(path, rr.Points3D.from_fields(colors=[colour], radii=[radius]), static=True)
