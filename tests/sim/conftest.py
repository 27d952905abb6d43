"""Shared simulator fixtures: one world per task for the whole session (loading the robot takes ~0.5 s)."""

import pytest


def _world(task_name):
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    task = get_task(task_name)
    world = World(task.robot_config())
    yield task, world
    world.close()


@pytest.fixture(scope="session")
def peg():
    """``(task, world)`` for peg-in-hole."""
    pytest.importorskip("pybullet")
    yield from _world("peg-in-hole")


@pytest.fixture(scope="session")
def walls():
    """``(task, world)`` for wall avoidance."""
    pytest.importorskip("pybullet")
    yield from _world("wall-avoidance")


@pytest.fixture(scope="session")
def pick_place():
    """``(task, world)`` for pick and place around a wall."""
    pytest.importorskip("pybullet")
    yield from _world("pick-place-wall")


@pytest.fixture(scope="session")
def tilted():
    """``(task, world)`` for placement into a tilted box."""
    pytest.importorskip("pybullet")
    yield from _world("tilted-box")


@pytest.fixture(scope="session")
def replay_fails():
    """``replay_fails(task, world, trajectory, parameters, expected)``: replay ``trajectory`` in the scene of
    ``parameters``, assert that it fails with a reason containing ``expected``, and return the result."""
    from nfmp.sim.execute import execute_scene

    def check(task, world, trajectory, parameters, expected):
        result = execute_scene(task, world, "probe", parameters, trajectory)
        assert not result.success
        assert any(expected in reason for reason in result.reasons), result.reasons
        return result

    return check
