"""A tool pose as 9 numbers: its position and the first two columns of its rotation matrix.

The two columns (the tool's x and y axes in the robot's base frame) are the continuous 6-D rotation representation
of Zhou et al. (CVPR 2019): unlike Euler angles or quaternions it has no wrap-around or double cover, so a network
fits it and a blend of two poses lies between them. Any 6 numbers map back to a rotation by Gram-Schmidt
orthonormalisation (:func:`feature_poses`).
"""

from __future__ import annotations

import numpy as np

TOOL_POSE_NAMES = (
    "tool_x",
    "tool_y",
    "tool_z",
    "tool_x_axis_x",
    "tool_x_axis_y",
    "tool_x_axis_z",
    "tool_y_axis_x",
    "tool_y_axis_y",
    "tool_y_axis_z",
)
"""The columns of a tool-pose trajectory: position (m) in the robot's base frame, then the tool's x and y axes."""


def pose_features(rotations: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` and positions ``(..., 3)`` -> tool-pose features ``(..., 9)``."""
    rotations = np.asarray(rotations, dtype=np.float64)
    return np.concatenate([np.asarray(positions, dtype=np.float64), rotations[..., :, 0], rotations[..., :, 1]], axis=-1)


def feature_poses(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool-pose features ``(..., 9)`` -> rotation matrices ``(..., 3, 3)`` (Gram-Schmidt on the two axes) and
    positions ``(..., 3)``; raise ``ValueError`` where the two axes are (nearly) parallel or zero."""
    features = np.asarray(features, dtype=np.float64)
    if features.shape[-1] != len(TOOL_POSE_NAMES):
        raise ValueError(f"tool-pose features have {len(TOOL_POSE_NAMES)} columns, got shape {features.shape}")
    x_axis, y_axis = features[..., 3:6], features[..., 6:9]
    x_norm = np.linalg.norm(x_axis, axis=-1, keepdims=True)
    y_axis = y_axis - np.sum(x_axis * y_axis, axis=-1, keepdims=True) / np.maximum(x_norm**2, 1e-300) * x_axis
    y_norm = np.linalg.norm(y_axis, axis=-1, keepdims=True)
    if np.any(x_norm < 1e-9) or np.any(y_norm < 1e-9):
        raise ValueError("tool-pose features hold a zero or degenerate rotation (the two axes are parallel)")
    x_axis, y_axis = x_axis / x_norm, y_axis / y_norm
    rotations = np.stack([x_axis, y_axis, np.cross(x_axis, y_axis)], axis=-1)
    return rotations, features[..., :3].copy()
