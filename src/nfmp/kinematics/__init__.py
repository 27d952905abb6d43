"""Motions in the tool's own space: a robot description, forward and inverse kinematics, and the tool-pose
representation a method learns instead of joint angles.

- :mod:`nfmp.kinematics.pose` (numpy only): a tool pose as 9 numbers, its position and the first two columns of
  its rotation matrix (a continuous rotation representation that interpolates well), and back;
- :mod:`nfmp.kinematics.description` (numpy only): :class:`RobotDescription`, a URDF and the tool frame, checked
  without loading a kinematics library;
- :mod:`nfmp.kinematics.chain` (Pinocchio, the ``kinematics`` extra): :class:`Kinematics`, forward kinematics and
  seeded, limited inverse kinematics of the dataset's joints;
- :mod:`nfmp.kinematics.tool_space` : :class:`ToolSpace`, what a method fitted in tool space remembers, turning a
  joint dataset into tool poses and predicted tool paths back into joints.

Importing this package does not import Pinocchio; :class:`Kinematics` does when it is built.
"""

from nfmp.kinematics.description import RobotDescription, read_robot_description
from nfmp.kinematics.pose import TOOL_POSE_NAMES, feature_poses, pose_features

__all__ = ["TOOL_POSE_NAMES", "RobotDescription", "feature_poses", "pose_features", "read_robot_description"]
