"""Trajectory metrics (DESIGN.md §5).

- joint error: for each time step the L2 norm over joints of ``q_pred - q_true``, averaged over the steps
  (the paper's and the authors' metric); in degrees for angle trajectories.
- per-joint mean absolute error, so that no one confuses the two.

A scene with several demonstrated trajectories (more than one right motion) is scored against the one nearest
the prediction in joint error (:func:`nearest_trajectories`); with one trajectory per scene that is the plain error.
Where a method gives several modes, :func:`match_modes` pairs them one to one with the demonstrated trajectories.
Whether a test scene is a training scene is :func:`same_scenes` of their task parameters, whether it asks a method
to interpolate or to extrapolate :func:`inside_convex_hull` of its task parameters among the training scenes'.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment, linprog

_TO_DEGREES = {"rad": 180.0 / np.pi, "deg": 1.0}


def unit_factor(units: str) -> tuple[float, str]:
    """Factor and suffix for reporting errors: radians and degrees in ``deg``, anything else in its own unit."""
    if units in _TO_DEGREES:
        return _TO_DEGREES[units], "deg"
    return 1.0, units


def joint_error(predicted: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """Per trajectory, the mean over time of the L2 norm over joints: ``(S, T, n), (S, T, n) -> (S,)``."""
    _check_shapes(predicted, expected)
    return np.linalg.norm(predicted - expected, axis=-1).mean(axis=-1)


def match_modes(modes: np.ndarray, expected: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint error ``(E, K)`` of each of ``expected (E, T, n)`` to each of ``modes (K, T, n)``, and for each
    expected trajectory the mode matched to it ``(E,)``: one to one, the pairing of least total error (``-1``
    for an expected trajectory left without a mode when ``K < E``)."""
    distances = np.array([[joint_error(mode[None], trajectory[None])[0] for mode in modes] for trajectory in expected])
    assigned = np.full(len(expected), -1)
    rows, columns = linear_sum_assignment(distances)
    assigned[rows] = columns
    return distances, assigned


def joint_mae(predicted: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """Per trajectory and joint, the mean absolute error over time: ``(S, T, n), (S, T, n) -> (S, n)``."""
    _check_shapes(predicted, expected)
    return np.abs(predicted - expected).mean(axis=1)


def _check_shapes(predicted: np.ndarray, expected: np.ndarray) -> None:
    if predicted.shape != expected.shape or predicted.ndim != 3:
        raise ValueError(f"expected two (S, T, n) arrays of the same shape, got {predicted.shape} and {expected.shape}")


def nearest_trajectories(predicted: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
    """For each predicted ``(T, n)`` of ``predicted (S, T, n)``, the trajectory of its scene's group
    ``groups[s] (K_s, T, n)`` with the lowest joint error to it: ``(S, T, n)``."""
    if len(groups) != len(predicted):
        raise ValueError(f"got {len(predicted)} predictions for {len(groups)} scenes")
    chosen = []
    for prediction, group in zip(predicted, groups):
        _check_shapes(np.broadcast_to(prediction, group.shape), group)
        chosen.append(group[joint_error(np.broadcast_to(prediction, group.shape), group).argmin()])
    return np.stack(chosen)


SAME_SCENE_TOLERANCE = 1e-6
"""Task parameters closer than this (per parameter, in the task's units) name the same scene."""


def same_scenes(points: np.ndarray, training: np.ndarray) -> np.ndarray:
    """``(M,)`` bools: which of the ``(M, m)`` task parameters ``points`` are those of one of the ``(N, m)``
    ``training`` scenes (within :data:`SAME_SCENE_TOLERANCE`; a test grid shares some scenes with a training grid)."""
    gaps = np.abs(np.asarray(points, dtype=np.float64)[:, None, :] - np.asarray(training, dtype=np.float64)[None, :, :]).max(axis=-1)  # (M, N)
    return gaps.min(axis=1) < SAME_SCENE_TOLERANCE


def inside_convex_hull(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Whether each of ``points (M, m)`` lies in the convex hull of ``vertices (N, m)`` (its boundary included):
    ``(M,)`` bools.

    Each point is tested exactly, as the feasibility of convex weights over the vertices that reproduce it (a
    linear programme), so a hull of fewer than ``m + 1`` vertices or of vertices on one line or plane is handled as
    the flat set it is. Coordinates are scaled by the vertices' range per dimension first, so that parameters in
    different units weigh alike.
    """
    points, vertices = np.asarray(points, dtype=np.float64), np.asarray(vertices, dtype=np.float64)
    if points.ndim != 2 or vertices.ndim != 2 or points.shape[1] != vertices.shape[1] or len(vertices) == 0:
        raise ValueError(f"expected points (M, m) and at least one vertex (N, m), got {points.shape} and {vertices.shape}")
    if not (np.isfinite(points).all() and np.isfinite(vertices).all()):
        raise ValueError("points and vertices must be finite")
    low, span = vertices.min(axis=0), np.ptp(vertices, axis=0)
    scale = np.where(span > 0, span, 1.0)
    points, vertices = (points - low) / scale, (vertices - low) / scale
    equalities = np.vstack([vertices.T, np.ones(len(vertices))])  # (m + 1, N): sum_j w_j v_j = p, sum_j w_j = 1
    costs = np.zeros(len(vertices))
    return np.array([linprog(costs, A_eq=equalities, b_eq=np.append(point, 1.0), bounds=(0, None), method="highs").status == 0 for point in points])
