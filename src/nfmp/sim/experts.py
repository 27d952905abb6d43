"""Scripted experts: a smooth Cartesian path through a task's waypoints, turned into joints by seeded IK.

The path is the polyline through the waypoints, traversed segment by segment with a quintic (minimum-jerk)
time law, so velocity and acceleration are zero at every waypoint and the tool never leaves the polyline
(no overshoot into an obstacle). Segment durations are proportional to segment lengths, so timing changes
continuously with the waypoints. Each of the 100 samples is solved by IK seeded with the previous solution
(the first with the task's home pose), which keeps the joint trajectory on one IK branch and makes it vary
smoothly with the task parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.errors import NfmpError
from nfmp.sim.robot import IK_TOLERANCE
from nfmp.sim.tasks.base import HOME_SEED, TOOL_DOWN, Task

TRAJECTORY_STEPS = 100
"""Samples per demonstration, on ``t = linspace(0, 1, 100)``."""


class ExpertError(NfmpError, RuntimeError):
    """The scripted expert could not produce a valid, successful demonstration for a scene."""


@dataclass
class ExpertMotion:
    """A planned expert demonstration.

    Attributes:
        trajectory: joint angles ``(T, 6)`` rad at ``linspace(0, 1, T)``.
        tcp_path: commanded tool centre point positions ``(T, 3)`` m.
        waypoints: the Cartesian waypoints ``(K, 3)`` m.
        waypoint_times: normalised times ``(K,)`` at which the path is at each waypoint.
        max_ik_error: largest IK position error (m) over the samples.
    """

    trajectory: np.ndarray
    tcp_path: np.ndarray
    waypoints: np.ndarray
    waypoint_times: np.ndarray
    max_ik_error: float


def minimum_jerk_path(waypoints: np.ndarray, steps: int = TRAJECTORY_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Sample the polyline through ``waypoints`` ``(K, 3)`` at ``steps`` times in [0, 1].

    Returns positions ``(steps, 3)`` and the waypoint times ``(K,)`` (first 0, last 1).
    """
    waypoints = np.asarray(waypoints, dtype=np.float64)
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    if np.any(lengths <= 0):
        raise ExpertError("consecutive waypoints coincide; the path is undefined")
    times = np.concatenate([[0.0], np.cumsum(lengths) / lengths.sum()])
    times[-1] = 1.0
    t = np.linspace(0.0, 1.0, steps)
    segment = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(lengths) - 1)
    tau = (t - times[segment]) / (times[segment + 1] - times[segment])
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    points = waypoints[segment] + s[:, None] * (waypoints[segment + 1] - waypoints[segment])
    return points, times


def home_joints(task: Task, robot) -> np.ndarray:
    """The task's home pose ``(6,)`` rad: tool centre point at ``task.start_position()``, tool down."""
    q, error = robot.solve_ik(task.start_position(), np.array(TOOL_DOWN), np.array(HOME_SEED))
    if error > IK_TOLERANCE:
        raise ExpertError(f"{task.name}: IK cannot reach the home position ({1000 * error:.1f} mm off)")
    return q


def follow_path(robot, path: np.ndarray, seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles ``(T, 6)`` that put the tool centre point, pointing down, at each row of ``path`` ``(T, 3)`` m,
    each IK seeded with the previous solution (the first with ``seed`` ``(6,)``), and the position errors ``(T,)`` m."""
    orientation = np.array(TOOL_DOWN)
    q = np.asarray(seed, dtype=np.float64)
    trajectory = np.empty((len(path), len(q)))
    errors = np.empty(len(path))
    for i, target in enumerate(np.asarray(path, dtype=np.float64)):
        q, errors[i] = robot.solve_ik(target, orientation, q)
        trajectory[i] = q
    return trajectory, errors


def plan_expert(task: Task, robot, parameters: dict[str, float], steps: int = TRAJECTORY_STEPS, mode: str = "") -> ExpertMotion:
    """The expert's joint trajectory for (validated) ``parameters`` (and one of ``task.modes``); raise
    :class:`ExpertError` if IK fails.

    Leaves the robot at the final pose (callers reset it).
    """
    waypoints = task.waypoints(parameters, mode) if mode else task.waypoints(parameters)
    path, waypoint_times = minimum_jerk_path(waypoints, steps)
    trajectory, errors = follow_path(robot, path, home_joints(task, robot))
    worst = float(errors.max())
    if worst > IK_TOLERANCE:
        raise ExpertError(
            f"{task.name} {parameters}: IK misses the path by {1000 * worst:.1f} mm at t = "
            f"{np.argmax(errors) / (steps - 1):.2f}; the scene may be out of reach"
        )
    return ExpertMotion(trajectory, path, waypoints, waypoint_times, worst)
