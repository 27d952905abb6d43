"""Scripted experts: a smooth Cartesian path through a task's waypoints, turned into joints by seeded IK.

The path is the polyline through the waypoints, traversed segment by segment with a quintic (minimum-jerk)
time law, so velocity and acceleration are zero at every waypoint and the tool never leaves the polyline
(no overshoot into an obstacle). Segment durations are proportional to segment lengths, so timing changes
continuously with the waypoints. The tool's orientation turns from each waypoint's to the next one's along the
shortest rotation (quaternion slerp) with the same time law; most tasks keep the tool pointing down throughout.
Each of the 100 samples is solved by IK seeded with the previous solution (the first with the task's home pose),
which keeps the joint trajectory on one IK branch and makes it vary smoothly with the task parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from nfmp.errors import NfmpError
from nfmp.sim.robot import IK_TOLERANCE
from nfmp.sim.tasks.base import HOME_SEED, TOOL_DOWN, Task

TRAJECTORY_STEPS = 100
"""Samples per demonstration, on ``t = linspace(0, 1, 100)``."""
ORIENTATION_TOLERANCE = np.radians(0.1)
"""Largest accepted angle (rad) between the tool orientation IK reaches and the one asked for."""


class ExpertError(NfmpError, RuntimeError):
    """The scripted expert could not produce a valid, successful demonstration for a scene."""


@dataclass
class ExpertMotion:
    """A planned expert demonstration.

    Attributes:
        trajectory: joint angles ``(T, 6)`` rad at ``linspace(0, 1, T)``.
        tcp_path: commanded tool centre point positions ``(T, 3)`` m.
        tool_orientations: commanded tool orientations ``(T, 4)`` xyzw.
        waypoints: the Cartesian waypoints ``(K, 3)`` m.
        waypoint_times: normalised times ``(K,)`` at which the path is at each waypoint.
        max_ik_error: largest IK position error (m) over the samples.
        max_orientation_error: largest angle (rad) between the reached and the commanded tool orientation.
    """

    trajectory: np.ndarray
    tcp_path: np.ndarray
    tool_orientations: np.ndarray
    waypoints: np.ndarray
    waypoint_times: np.ndarray
    max_ik_error: float
    max_orientation_error: float


def _time_law(waypoints: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each of ``steps`` samples on [0, 1] lies on the polyline through ``waypoints`` ``(K, 3)``: its segment
    ``(steps,)`` (index of the segment's first waypoint), the minimum-jerk fraction ``(steps,)`` of that segment
    covered, and the waypoint times ``(K,)`` (first 0, last 1)."""
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    if np.any(lengths <= 0):
        raise ExpertError("consecutive waypoints coincide; the path is undefined")
    times = np.concatenate([[0.0], np.cumsum(lengths) / lengths.sum()])
    times[-1] = 1.0
    t = np.linspace(0.0, 1.0, steps)
    segment = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(lengths) - 1)
    tau = (t - times[segment]) / (times[segment + 1] - times[segment])
    return segment, tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2), times


def minimum_jerk_path(waypoints: np.ndarray, steps: int = TRAJECTORY_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Sample the polyline through ``waypoints`` ``(K, 3)`` at ``steps`` times in [0, 1].

    Returns positions ``(steps, 3)`` and the waypoint times ``(K,)`` (first 0, last 1).
    """
    waypoints = np.asarray(waypoints, dtype=np.float64)
    segment, s, times = _time_law(waypoints, steps)
    points = waypoints[segment] + s[:, None] * (waypoints[segment + 1] - waypoints[segment])
    return points, times


def minimum_jerk_orientations(
    waypoints: np.ndarray, orientations: np.ndarray, steps: int = TRAJECTORY_STEPS
) -> np.ndarray:
    """The tool orientations ``(steps, 4)`` xyzw along :func:`minimum_jerk_path` of ``waypoints`` ``(K, 3)``:
    ``orientations`` ``(K, 4)`` xyzw at the waypoints, slerped with the same time law in between."""
    segment, s, _ = _time_law(np.asarray(waypoints, dtype=np.float64), steps)
    orientations = np.asarray(orientations, dtype=np.float64)
    return slerp(orientations[segment], orientations[segment + 1], s)


def slerp(start: np.ndarray, end: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(N, 4)`` the ``fraction`` ``(N,)`` of the way along the shortest rotation from ``start``
    ``(N, 4)`` to ``end`` ``(N, 4)`` (unit quaternions).

    Where the two coincide the result is ``start`` bit for bit (not a renormalised copy), so the IK of a path that
    keeps one orientation, and every dataset planned with it, stays exactly what it was before orientations were
    interpolated.
    """
    dot = np.sum(start * end, axis=1)
    end = np.where(dot[:, None] < 0, -end, end)
    angle = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    turning = angle > 1e-12
    sine = np.where(turning, np.sin(angle), 1.0)
    weight_start = np.where(turning, np.sin((1.0 - fraction) * angle) / sine, 1.0)
    weight_end = np.where(turning, np.sin(fraction * angle) / sine, 0.0)
    return weight_start[:, None] * start + weight_end[:, None] * end


def home_joints(task: Task, robot) -> np.ndarray:
    """The task's home pose ``(6,)`` rad: tool centre point at ``task.start_position()``, tool down."""
    q, error = robot.solve_ik(task.start_position(), np.array(TOOL_DOWN), np.array(HOME_SEED))
    if error > IK_TOLERANCE:
        raise ExpertError(f"{task.name}: IK cannot reach the home position ({1000 * error:.1f} mm off)")
    return q


def follow_path(
    robot, path: np.ndarray, seed: np.ndarray, orientations: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles ``(T, 6)`` that put the tool centre point at each row of ``path`` ``(T, 3)`` m with the tool
    orientation of the same row of ``orientations`` ``(T, 4)`` xyzw (None: pointing down, :data:`TOOL_DOWN`), each
    IK seeded with the previous solution (the first with ``seed`` ``(6,)``), and the position errors ``(T,)`` m."""
    path = np.asarray(path, dtype=np.float64)
    orientations = np.tile(TOOL_DOWN, (len(path), 1)) if orientations is None else np.asarray(orientations, float)
    q = np.asarray(seed, dtype=np.float64)
    trajectory = np.empty((len(path), len(q)))
    errors = np.empty(len(path))
    for i, (target, orientation) in enumerate(zip(path, orientations)):
        q, errors[i] = robot.solve_ik(target, orientation, q)
        trajectory[i] = q
    return trajectory, errors


def orientation_errors(robot, trajectory: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """Angles ``(T,)`` rad between the tool orientation of each row of ``trajectory`` ``(T, 6)`` (forward
    kinematics) and the same row of ``orientations`` ``(T, 4)`` xyzw. Leaves the arm at the last row."""
    reached = []
    for q in trajectory:
        robot.reset(q)
        reached.append(robot.tcp_pose()[1])
    return (Rotation.from_quat(np.asarray(orientations)).inv() * Rotation.from_quat(np.array(reached))).magnitude()


def plan_expert(task: Task, robot, parameters: dict[str, float], steps: int = TRAJECTORY_STEPS, mode: str = "") -> ExpertMotion:
    """The expert's joint trajectory for (validated) ``parameters`` (and one of ``task.modes``); raise
    :class:`ExpertError` if IK misses a position or an orientation.

    Leaves the robot at the final pose (callers reset it).
    """
    waypoints = task.waypoints(parameters, mode) if mode else task.waypoints(parameters)
    path, waypoint_times = minimum_jerk_path(waypoints, steps)
    orientations = minimum_jerk_orientations(waypoints, task.tool_orientations(parameters, mode), steps)
    trajectory, errors = follow_path(robot, path, home_joints(task, robot), orientations)
    turned = orientation_errors(robot, trajectory, orientations)
    worst, worst_turn = float(errors.max()), float(turned.max())
    if worst > IK_TOLERANCE or worst_turn > ORIENTATION_TOLERANCE:
        at = int(np.argmax(errors)) if worst > IK_TOLERANCE else int(np.argmax(turned))
        raise ExpertError(
            f"{task.name} {parameters}: IK misses the path by {1000 * worst:.1f} mm or the tool orientation by "
            f"{np.degrees(worst_turn):.2f} deg at t = {at / (steps - 1):.2f}; the scene may be out of reach"
        )
    return ExpertMotion(trajectory, path, orientations, waypoints, waypoint_times, worst, worst_turn)
