"""A robot description: the URDF text and the tool frame that tool poses refer to (no kinematics library needed).

A dataset names one in its manifest (``"robot": {"urdf": "robot.urdf", "tool_frame": "tcp"}``, the URDF beside the
manifest or at an absolute path) or ``nfmp train --robot URDF --tool-frame FRAME`` gives one; a run fitted in tool
space keeps the text, so that prediction needs no file of the training machine. :meth:`RobotDescription.check`
reads the XML and refuses, naming the file, a description that does not parse, a tool frame it does not have, or
dataset joints it lacks, before anything is trained.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from nfmp.errors import DatasetError

MOVING_JOINT_TYPES = ("revolute", "prismatic")
"""URDF joint types a dataset column may name (one coordinate each; ``continuous`` joints are not supported)."""


@dataclass(frozen=True)
class RobotDescription:
    """A URDF and its tool frame.

    Attributes:
        urdf: the URDF text (only its links and joints are used: no mesh is read).
        tool_frame: the link (or joint) whose pose the tool poses are, in the URDF's root frame.
        source: where the text came from, for messages (a path, or ``run.json``).
    """

    urdf: str
    tool_frame: str
    source: str = "robot description"

    def tree(self) -> ET.Element:
        """The parsed URDF root; :class:`DatasetError` naming :attr:`source` when it is not a URDF."""
        try:
            root = ET.fromstring(self.urdf)
        except ET.ParseError as err:
            raise DatasetError(self.source, f"the robot description is not valid XML ({err})") from None
        if root.tag != "robot":
            raise DatasetError(self.source, f"the robot description's root element is <{root.tag}>, not <robot>")
        return root

    def check(self, joint_names: list[str]) -> None:
        """Refuse a description without :attr:`tool_frame`, or lacking (or fixing) one of ``joint_names``."""
        root = self.tree()
        links = [link.get("name") for link in root.findall("link")]
        joints = {joint.get("name"): joint.get("type") for joint in root.findall("joint")}
        if self.tool_frame not in links and self.tool_frame not in joints:
            shown = ", ".join(links[-8:])
            raise DatasetError(self.source, f"has no frame {self.tool_frame!r} for the tool (its last links: {shown})")
        missing = [name for name in joint_names if name not in joints]
        if missing:
            raise DatasetError(self.source, f"has no joint(s) {missing} of the dataset (it has {sorted(joints)})")
        unmoving = [f"{name} ({joints[name]})" for name in joint_names if joints[name] not in MOVING_JOINT_TYPES]
        if unmoving:
            raise DatasetError(self.source, f"joint(s) {unmoving} are not revolute or prismatic; a dataset column needs one")

    def to_dict(self) -> dict:
        """The JSON a run stores (the whole text)."""
        return {"urdf": self.urdf, "tool_frame": self.tool_frame}

    @classmethod
    def from_dict(cls, data: object, where: str) -> RobotDescription:
        """Read :meth:`to_dict` output; :class:`DatasetError` naming ``where`` when it is malformed."""
        if not isinstance(data, dict) or not isinstance(data.get("urdf"), str) or not isinstance(data.get("tool_frame"), str):
            raise DatasetError(where, "the robot description must be {\"urdf\": text, \"tool_frame\": name}")
        return cls(data["urdf"], data["tool_frame"], where)


def read_robot_description(path: str | os.PathLike, tool_frame: str) -> RobotDescription:
    """Read a URDF file; :class:`DatasetError` naming it when it is missing, unreadable or not a URDF."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "robot description (URDF) does not exist" if not path.exists() else "is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(path, f"cannot read the robot description ({err})") from None
    description = RobotDescription(text, str(tool_frame), str(path))
    description.tree()
    return description
