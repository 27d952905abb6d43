"""The UR10 arm with a Robotiq 2F-85 gripper rigidly on ``tool0``: model assembly, joints, FK and IK.

The two URDFs (example-robot-data, airo-models) are merged into one URDF written to a temporary file, with the
gripper fixed to ``tool0`` by a fixed joint. A massless ``tcp`` link marks the tool centre point that waypoints
and IK refer to, and a task may add rigid :class:`HeldObject` links (the peg) to the gripper. One multibody means
contacts name the link that touched, and the arm's position control carries the gripper without constraints.

The gripper's fingers are scripted: all its revolute joints are set to one opening angle (following the URDF
``mimic`` multipliers) and held there by position motors.
"""

from __future__ import annotations

import os
import re
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nfmp.sim import assets
from nfmp.sim.quiet import quiet_output

ARM_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
GRIPPER_PREFIX = "gripper_"
TCP_LINK = "tcp"
FINGERTIP_OFFSET = 0.163
"""Distance (m) along the approach axis from the gripper base to the fingertips of the 2F-85."""
FINGER_OPEN = 0.0
"""``finger_joint`` angle (rad) of a fully open 2F-85 (pads 85 mm apart); 0.8 is closed."""
ARM_FORCES = (330.0, 330.0, 150.0, 54.0, 54.0, 54.0)
"""Motor force limits (N m) of the six arm joints, from the UR10 URDF effort limits."""
POSITION_GAIN = 0.3
VELOCITY_GAIN = 1.0
"""PyBullet position-motor gains used for replay."""
ARM_RGBA = (0.62, 0.66, 0.74, 1.0)
GRIPPER_RGBA = (0.22, 0.22, 0.25, 1.0)
"""Render colours: the .dae materials come out black in TinyRenderer, so the links are recoloured."""
IK_TOLERANCE = 1e-4
"""Largest accepted IK position error (m); orientation is solved alongside."""
IK_ROUNDS = 20


@dataclass(frozen=True)
class HeldObject:
    """A box rigidly held by the gripper, added to the robot as a link.

    Attributes:
        name: link name.
        size: full box extents ``(3,)`` in metres, in the gripper frame (z = approach axis).
        centre: box centre ``(3,)`` in the gripper base frame, metres.
        rgba: colour ``(4,)`` in [0, 1].
    """

    name: str
    size: tuple[float, float, float]
    centre: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class RobotConfig:
    """How the robot is assembled.

    Attributes:
        base_position: UR10 base position ``(3,)`` in the world, metres.
        tcp_offset: tool centre point distance (m) from the gripper base along the approach axis.
        finger_angle: scripted ``finger_joint`` angle (rad), 0 open .. 0.8 closed.
        held: objects rigidly held by the gripper.
    """

    base_position: tuple[float, float, float]
    tcp_offset: float = FINGERTIP_OFFSET
    finger_angle: float = FINGER_OPEN
    held: tuple[HeldObject, ...] = ()


def build_urdf(config: RobotConfig) -> str:
    """The merged UR10 + 2F-85 (+ held objects + ``tcp``) URDF text, with absolute mesh paths."""
    ur10_path = assets.ur10_urdf_path()
    share = assets.ur10_package_root(ur10_path)
    robot = _parse_urdf(ur10_path)
    for mesh in robot.iter("mesh"):
        filename = mesh.get("filename", "")
        if filename.startswith(assets.PACKAGE_PREFIX):
            mesh.set("filename", str(share / filename[len(assets.PACKAGE_PREFIX) :]))

    gripper_path = assets.gripper_urdf_path()
    gripper = _parse_urdf(gripper_path)
    for mesh in gripper.iter("mesh"):
        filename = mesh.get("filename", "")
        if not os.path.isabs(filename):
            mesh.set("filename", str((gripper_path.parent / filename).resolve()))
    for element in gripper:
        if element.tag in ("link", "joint"):
            element.set("name", GRIPPER_PREFIX + element.get("name"))
        if element.tag == "joint":
            for tag in ("parent", "child"):
                element.find(tag).set("link", GRIPPER_PREFIX + element.find(tag).get("link"))
            mimic = element.find("mimic")
            if mimic is not None:
                mimic.set("joint", GRIPPER_PREFIX + mimic.get("joint"))
        if element.tag in ("link", "joint", "material"):
            robot.append(element)

    _add_fixed_joint(robot, "tool0", GRIPPER_PREFIX + "base_link", (0.0, 0.0, 0.0))
    _add_fixed_link(robot, GRIPPER_PREFIX + "base_link", TCP_LINK, (0.0, 0.0, config.tcp_offset))
    for held in config.held:
        _add_fixed_link(robot, GRIPPER_PREFIX + "base_link", held.name, held.centre, box=held)
    return ET.tostring(robot, encoding="unicode")


WORLD_LINK = "simulation_world"
"""The root link :func:`kinematic_urdf` adds: the simulator's world frame."""


def kinematic_urdf(config: RobotConfig) -> str:
    """The robot's kinematic tree as a URDF a dataset can carry: :func:`build_urdf` without meshes (no paths of this
    machine), rooted at a :data:`WORLD_LINK` link with the URDF's root at ``config.base_position``, so that tool poses by
    forward kinematics are in the simulator's world frame."""
    robot = ET.fromstring(build_urdf(config))
    for link in robot.findall("link"):
        for element in link.findall("visual") + link.findall("collision"):
            link.remove(element)
    for element in robot.findall("material") + robot.findall("transmission") + robot.findall("gazebo"):
        robot.remove(element)
    children = {joint.find("child").get("link") for joint in robot.findall("joint")}
    root = next(link.get("name") for link in robot.findall("link") if link.get("name") not in children)
    robot.insert(0, ET.Element("link", name=WORLD_LINK))
    _add_fixed_joint(robot, WORLD_LINK, root, config.base_position)
    return ET.tostring(robot, encoding="unicode")


RERUN_MESH_SUFFIXES = (".stl", ".obj", ".glb", ".gltf")
"""Mesh file types a viewer such as Rerun reads (the UR10's visual COLLADA ``.dae`` files are not among them)."""


@dataclass(frozen=True)
class LinkMesh:
    """One link's collision mesh in :func:`build_urdf`'s robot.

    Attributes:
        link: the link's name (as in :func:`kinematic_urdf`).
        path: the mesh file (absolute).
        origin: ``(4, 4)`` the mesh's pose in the link frame (the ``<collision><origin>``).
        scale: ``(3,)`` the mesh's scale per axis (the ``<mesh scale>``, 1 without one).
    """

    link: str
    path: Path
    origin: np.ndarray
    scale: np.ndarray


def link_meshes(config: RobotConfig, suffixes: tuple[str, ...] = RERUN_MESH_SUFFIXES) -> list[LinkMesh]:
    """The collision meshes of :func:`build_urdf`'s links whose files end in one of ``suffixes`` (the UR10's STL, the
    2F-85's OBJ), one per link at most (its first)."""
    meshes = []
    for link in ET.fromstring(build_urdf(config)).findall("link"):
        for collision in link.findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is None or Path(mesh.get("filename", "")).suffix.lower() not in suffixes:
                continue
            origin = collision.find("origin")
            xyz, rpy = ((0.0,) * 3, (0.0,) * 3) if origin is None else (_floats(origin.get("xyz")), _floats(origin.get("rpy")))
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = _rpy_matrix(rpy), xyz
            meshes.append(LinkMesh(link.get("name"), Path(mesh.get("filename")), pose, np.array(_floats(mesh.get("scale"), 1.0))))
            break
    return meshes


def _floats(text: str | None, default: float = 0.0) -> tuple[float, float, float]:
    """A URDF triple such as ``xyz="0 0 0.1"``; ``default`` three times without one."""
    return (default,) * 3 if text is None else tuple(float(v) for v in text.split())


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """``(3, 3)`` the rotation of URDF roll, pitch, yaw (rad): ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], [-sp, cp * sr, cp * cr]])


def arm_joint_limits() -> tuple[dict[str, tuple[float, float]], dict[str, float]]:
    """The UR10's position limits ``{joint: (low, high)}`` (rad) and velocity limits ``{joint: rad/s}`` from its URDF."""
    urdf = _parse_urdf(assets.ur10_urdf_path())
    joints = {joint.get("name"): joint.find("limit") for joint in urdf.iter("joint") if joint.find("limit") is not None}
    positions = {name: (float(joints[name].get("lower")), float(joints[name].get("upper"))) for name in ARM_JOINT_NAMES}
    return positions, {name: float(joints[name].get("velocity")) for name in ARM_JOINT_NAMES}


def _parse_urdf(path: Path) -> ET.Element:
    """Parse a URDF, declaring XML namespace prefixes it uses without declaring (airo-models uses ``drake:``)."""
    text = path.read_text()
    undeclared = sorted(set(re.findall(r"<\/?([A-Za-z_][\w.-]*):", text)) - set(re.findall(r"xmlns:([\w.-]+)=", text)))
    if undeclared:
        declarations = " ".join(f'xmlns:{prefix}="urn:nfmp:{prefix}"' for prefix in undeclared)
        text = re.sub(r"<robot\b", f"<robot {declarations}", text, count=1)
    return ET.fromstring(text)


def _add_fixed_link(robot: ET.Element, parent: str, child: str, xyz: tuple, box: HeldObject | None = None) -> None:
    """Append link ``child`` (a box if ``box`` is given, else massless) fixed to ``parent`` at offset ``xyz``."""
    link = ET.SubElement(robot, "link", name=child)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "mass", value="0.05" if box else "0.001")
    ET.SubElement(inertial, "inertia", ixx="1e-5", iyy="1e-5", izz="1e-5", ixy="0", ixz="0", iyz="0")
    if box is not None:
        size = " ".join(f"{v:.6g}" for v in box.size)
        visual = ET.SubElement(link, "visual")
        ET.SubElement(ET.SubElement(visual, "geometry"), "box", size=size)
        material = ET.SubElement(visual, "material", name=f"{child}_colour")
        ET.SubElement(material, "color", rgba=" ".join(f"{v:.6g}" for v in box.rgba))
        collision = ET.SubElement(link, "collision")
        ET.SubElement(ET.SubElement(collision, "geometry"), "box", size=size)
    _add_fixed_joint(robot, parent, child, xyz)


def _add_fixed_joint(robot: ET.Element, parent: str, child: str, xyz: tuple) -> None:
    joint = ET.SubElement(robot, "joint", name=f"{parent}-{child}", type="fixed")
    ET.SubElement(joint, "origin", xyz=" ".join(f"{v:.6g}" for v in xyz), rpy="0 0 0")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)


class Robot:
    """The assembled robot in one PyBullet client.

    Attributes:
        body: PyBullet body id.
        arm_joints: the six arm joint indices, in :data:`ARM_JOINT_NAMES` order.
        tcp_link: link index of the tool centre point.
        link_names: ``{link index: name}``, ``-1`` for the base.
    """

    def __init__(self, client, config: RobotConfig) -> None:
        self.client = client
        self.config = config
        handle, path = tempfile.mkstemp(suffix=".urdf", prefix="nfmp_ur10_")
        try:
            with os.fdopen(handle, "w") as file:
                file.write(build_urdf(config))
            with quiet_output():
                self.body = client.loadURDF(
                    path, basePosition=config.base_position, useFixedBase=True, flags=client.URDF_USE_INERTIA_FROM_FILE
                )
        finally:
            Path(path).unlink(missing_ok=True)
        joints = [client.getJointInfo(self.body, i) for i in range(client.getNumJoints(self.body))]
        names = {info[1].decode(): info[0] for info in joints}
        self.arm_joints = [names[name] for name in ARM_JOINT_NAMES]
        self.link_names = {-1: client.getBodyInfo(self.body)[0].decode()} | {info[0]: info[12].decode() for info in joints}
        self.tcp_link = next(i for i, n in self.link_names.items() if n == TCP_LINK)
        self._finger_targets = self._finger_targets_from_mimic(config.finger_angle)
        self._movable = [info[0] for info in joints if info[2] != client.JOINT_FIXED]
        self._arm_slots = [self._movable.index(j) for j in self.arm_joints]
        held = {h.name for h in config.held}
        for link, name in self.link_names.items():
            if name not in held:
                client.changeVisualShape(self.body, link, rgbaColor=GRIPPER_RGBA if name.startswith(GRIPPER_PREFIX) else ARM_RGBA)
        client.setJointMotorControlArray(
            self.body,
            list(self._finger_targets),
            client.POSITION_CONTROL,
            targetPositions=list(self._finger_targets.values()),
            forces=[100.0] * len(self._finger_targets),
        )

    def _finger_targets_from_mimic(self, angle: float) -> dict[int, float]:
        """``{joint index: angle}`` for every gripper revolute joint, from the URDF mimic multipliers."""
        gripper = _parse_urdf(assets.gripper_urdf_path())
        multipliers = {}
        for joint in gripper.iter("joint"):
            if joint.get("type") != "revolute":
                continue
            mimic = joint.find("mimic")
            multipliers[GRIPPER_PREFIX + joint.get("name")] = float(mimic.get("multiplier", 1.0)) if mimic is not None else 1.0
        by_name = {self.client.getJointInfo(self.body, i)[1].decode(): i for i in range(self.client.getNumJoints(self.body))}
        return {by_name[name]: m * angle for name, m in multipliers.items()}

    def reset(self, q: np.ndarray) -> None:
        """Teleport the arm to joint angles ``q`` ``(6,)`` rad, and the fingers to their scripted angle, at rest."""
        for joint, angle in zip(self.arm_joints, q):
            self.client.resetJointState(self.body, joint, float(angle), 0.0)
        for joint, angle in self._finger_targets.items():
            self.client.resetJointState(self.body, joint, angle, 0.0)

    def joint_positions(self) -> np.ndarray:
        """Current arm joint angles ``(6,)`` rad."""
        return np.array([s[0] for s in self.client.getJointStates(self.body, self.arm_joints)])

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current tool centre point: position ``(3,)`` m and orientation quaternion ``(4,)`` xyzw."""
        state = self.client.getLinkState(self.body, self.tcp_link, computeForwardKinematics=True)
        return np.array(state[4]), np.array(state[5])

    def tcp_positions(self, trajectory: np.ndarray) -> np.ndarray:
        """Forward kinematics of a joint trajectory ``(T, 6)``: tcp positions ``(T, 3)``. Leaves the arm at the end."""
        positions = []
        for q in trajectory:
            self.reset(q)
            positions.append(self.tcp_pose()[0])
        return np.array(positions)

    def solve_ik(self, position: np.ndarray, orientation: np.ndarray, seed: np.ndarray) -> tuple[np.ndarray, float]:
        """Joint angles ``(6,)`` putting the tcp at ``position`` ``(3,)`` with ``orientation`` ``(4,)`` xyzw.

        Starts from ``seed`` ``(6,)`` (so consecutive calls follow one IK branch) and refines until the position
        error is below :data:`IK_TOLERANCE` or :data:`IK_ROUNDS` rounds pass. Returns the angles and the
        remaining position error in metres. Leaves the arm at the solution.
        """
        q = np.asarray(seed, dtype=np.float64)
        error = np.inf
        for _ in range(IK_ROUNDS):
            self.reset(q)
            solution = self.client.calculateInverseKinematics(
                self.body,
                self.tcp_link,
                list(map(float, position)),
                list(map(float, orientation)),
                maxNumIterations=50,
                residualThreshold=1e-6,
            )
            q = np.array([solution[slot] for slot in self._arm_slots])
            self.reset(q)
            error = float(np.linalg.norm(self.tcp_pose()[0] - position))
            if error < IK_TOLERANCE:
                break
        return q, error

    def command(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Position-control the arm towards ``q`` ``(6,)`` rad with feed-forward velocity ``qd`` ``(6,)`` rad/s."""
        self.client.setJointMotorControlArray(
            self.body,
            self.arm_joints,
            self.client.POSITION_CONTROL,
            targetPositions=list(map(float, q)),
            targetVelocities=list(map(float, qd)),
            forces=list(ARM_FORCES),
            positionGains=[POSITION_GAIN] * 6,
            velocityGains=[VELOCITY_GAIN] * 6,
        )

