import pytest

pybullet = pytest.importorskip("pybullet")

import numpy as np  # noqa: E402

from nfmp.sim.experts import TRAJECTORY_STEPS, minimum_jerk_path, plan_expert  # noqa: E402

WAYPOINT_TOLERANCE = 0.002
"""The planned joint trajectory passes within 2 mm of every waypoint (forward kinematics of the nearest sample)."""


@pytest.mark.parametrize("fixture", ["peg", "walls"])
def test_expert_reaches_every_waypoint(fixture, request):
    task, world = request.getfixturevalue(fixture)
    for parameters in task.grid(2):
        motion = plan_expert(task, world.robot, parameters)
        assert motion.trajectory.shape == (TRAJECTORY_STEPS, 6)
        reached = world.robot.tcp_positions(motion.trajectory)
        distances = np.linalg.norm(reached[:, None, :] - motion.waypoints[None], axis=2).min(axis=0)
        assert distances.max() < WAYPOINT_TOLERANCE, distances
        assert np.linalg.norm(reached[-1] - motion.waypoints[-1]) < 1e-3


def test_minimum_jerk_path_stays_on_the_polyline():
    waypoints = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 0.0]])
    points, times = minimum_jerk_path(waypoints, 101)
    assert np.allclose(points[0], waypoints[0]) and np.allclose(points[-1], waypoints[-1])
    assert np.allclose(times, [0.0, 1 / 3, 1.0])
    on_first = points[:, 1] == 0.0
    assert np.all((points[on_first, 0] >= 0) & (points[on_first, 0] <= 1))
    assert np.allclose(points[~on_first, 0], 1.0)


@pytest.mark.parametrize("fixture", ["peg", "walls"])
def test_trajectory_is_smooth_in_the_task_parameters(fixture, request):
    """A 1 mm parameter step moves the joints by under 0.5 degree, 10 mm by about ten times that (no jumps to
    another IK branch); the grid corners differ by tens of degrees."""
    task, world = request.getfixturevalue(fixture)
    centre = {p.name: (p.low + p.high) / 2 for p in task.parameters}
    base = plan_expert(task, world.robot, centre).trajectory
    for p in task.parameters:
        changes = []
        for step in (0.001, 0.01):
            nudged = plan_expert(task, world.robot, centre | {p.name: centre[p.name] + step}).trajectory
            changes.append(np.degrees(np.abs(nudged - base).max()))
        assert changes[0] < 0.5, (p.name, changes)
        assert 5.0 < changes[1] / changes[0] < 15.0, (p.name, changes)
    corners = task.grid(2)
    low = plan_expert(task, world.robot, corners[0]).trajectory
    high = plan_expert(task, world.robot, corners[-1]).trajectory
    per_joint = np.degrees(np.abs(high - low).max(axis=0))
    assert per_joint.max() > 20.0 and (per_joint > 10.0).sum() >= 4, per_joint
