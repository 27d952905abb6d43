"""The robot of a URDF drawn along a joint trajectory, one pose per step of the ``step`` timeline, and the tool tip.

The link poses come from Pinocchio's forward kinematics (:meth:`nfmp.kinematics.chain.Kinematics.link_poses`). The
simulator's robot (the dataset's URDF is :func:`nfmp.sim.robot.kinematic_urdf`'s and the ``sim`` extra is installed)
is drawn with its links' collision meshes (:func:`nfmp.sim.robot.link_meshes`: the UR10's STL, the 2F-85's OBJ; the
UR10's visual meshes are COLLADA, which Rerun does not read), each an ``Asset3D`` moved by a ``Transform3D`` per step.
Any other URDF is a stick figure: segments from each link's origin to its children's and the link origins as points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nfmp.kinematics import RobotDescription
from nfmp.view import require_rerun

if TYPE_CHECKING:
    from nfmp.sim.robot import LinkMesh

STEP_TIMELINE = "step"
"""The timeline of a trajectory's time steps (sequence 0 .. T-1)."""


@dataclass(frozen=True)
class RobotPoses:
    """A robot along a trajectory of T steps.

    Attributes:
        links: ``(T, L, 3)`` the link origins (m, the URDF's root frame) that a segment ends at.
        segments: ``(E, 2)`` indices into the L links: each joint's parent and child link, where they are apart.
        tool: ``(T, 3)`` the tool frame's origin (m).
        meshes: the M links drawn with a mesh (none for a stick figure).
        mesh_rotations: ``(T, M, 3, 3)`` those links' rotations (the URDF's root frame).
        mesh_positions: ``(T, M, 3)`` those links' origins (m).
    """

    links: np.ndarray
    segments: np.ndarray
    tool: np.ndarray
    meshes: tuple[LinkMesh, ...] = ()
    mesh_rotations: np.ndarray | None = None
    mesh_positions: np.ndarray | None = None


class RobotFigure:
    """Forward kinematics of ``description`` over the dataset's ``joint_names``, for drawing (needs Pinocchio,
    the ``kinematics`` extra)."""

    def __init__(self, description: RobotDescription, joint_names: list[str]) -> None:
        from nfmp.kinematics.chain import Kinematics

        self.kinematics = Kinematics(description, joint_names)
        self.joint_edges = [(j.find("parent").get("link"), j.find("child").get("link")) for j in description.tree().findall("joint")]
        self.meshes = simulated_meshes(description)

    def poses(self, joints: np.ndarray) -> RobotPoses:
        """The robot at the rows of ``joints (T, n)``."""
        names, rotations, positions = self.kinematics.link_poses(joints)
        index = {name: k for k, name in enumerate(names)}
        segments = np.array([(index[a], index[b]) for a, b in self.joint_edges if a in index and b in index], dtype=np.int64).reshape(-1, 2)
        # A URDF has many links at one place (flanges, frames of fixed joints): drawing them again only makes the
        # recording larger.
        moving = np.linalg.norm(positions[:, segments[:, 0]] - positions[:, segments[:, 1]], axis=2).max(axis=0, initial=0.0) > 1e-9
        segments = segments[moving]
        used = np.unique(segments) if len(segments) else np.arange(positions.shape[1])
        _, tool = self.kinematics.forward(joints)
        meshed = [index[mesh.link] for mesh in self.meshes]
        return RobotPoses(positions[:, used], np.searchsorted(used, segments).reshape(-1, 2), tool, self.meshes, rotations[:, meshed], positions[:, meshed])

    def tool_path(self, joints: np.ndarray) -> np.ndarray:
        """``(T, 3)`` the tool frame's origin along ``joints (T, n)``."""
        return self.kinematics.forward(joints)[1]


def simulated_meshes(description: RobotDescription) -> tuple[LinkMesh, ...]:
    """The collision meshes of the simulator's robot where ``description`` is its kinematic URDF (it has every link
    of them) and the ``sim`` extra has the model files; none otherwise."""
    try:
        from nfmp.sim.assets import SimDependencyError
        from nfmp.sim.robot import RobotConfig, link_meshes
    except ImportError:
        return ()
    try:
        meshes = link_meshes(RobotConfig(base_position=(0.0, 0.0, 0.0)))
    except SimDependencyError:
        return ()
    links = {link.get("name") for link in description.tree().findall("link")}
    return tuple(meshes) if meshes and all(mesh.link in links for mesh in meshes) else ()


def log_robot(rec, path: str, poses: RobotPoses, colour: tuple[int, ...], radius: float = 0.012, meshes: bool = True) -> None:
    """Log ``poses`` to the recording stream ``rec`` under ``path`` on the ``step`` timeline: with ``meshes`` and poses
    that have them, each as ``path/meshes/<link>`` (its pose per step) with ``path/meshes/<link>/mesh`` (the file, at
    its origin and scale); otherwise ``path/links`` (segments of ``radius`` m) and ``path/joints`` (link origins); and
    ``path/tool`` (the tool tip), in ``colour``."""
    rr = require_rerun()
    steps, count = poses.links.shape[:2]
    time = [rr.TimeColumn(STEP_TIMELINE, sequence=np.arange(steps))]
    if meshes and poses.meshes:
        for k, mesh in enumerate(poses.meshes):
            link = f"{path}/meshes/{rr.escape_entity_path_part(mesh.link)}"
            rec.send_columns(link, indexes=time, columns=rr.Transform3D.columns(translation=poses.mesh_positions[:, k], mat3x3=poses.mesh_rotations[:, k]))
            rec.log(f"{link}/mesh", rr.Transform3D(translation=mesh.origin[:3, 3], mat3x3=mesh.origin[:3, :3], scale=mesh.scale), static=True)
            rec.log(f"{link}/mesh", rr.Asset3D(path=mesh.path, albedo_factor=colour), static=True)
        log_tool(rec, f"{path}/tool", poses.tool, colour, 2.5 * radius)
        return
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
