import pytest

pybullet = pytest.importorskip("pybullet")

import numpy as np  # noqa: E402

from nfmp.sim.camera import CameraConfig, render  # noqa: E402
from nfmp.sim.experts import home_joints  # noqa: E402
from nfmp.sim.robot import ARM_JOINT_NAMES, TCP_LINK  # noqa: E402


def test_robot_has_six_arm_joints_and_a_gripper(peg):
    task, world = peg
    robot = world.robot
    assert len(robot.arm_joints) == 6
    names = [world.client.getJointInfo(robot.body, j)[1].decode() for j in robot.arm_joints]
    assert names == list(ARM_JOINT_NAMES)
    links = set(robot.link_names.values())
    assert {"tool0", "gripper_base_link", "gripper_left_inner_finger_pad", "gripper_right_inner_finger_pad", "peg", TCP_LINK} <= links


def test_gripper_is_rigid_on_tool0(walls):
    task, world = walls
    robot, client = world.robot, world.client
    tool0 = next(i for i, n in robot.link_names.items() if n == "tool0")
    for q in ([0.0, -1.2, 1.8, -2.17, -1.57, 0.0], [0.4, -1.0, 1.5, -2.0, -1.57, 0.6]):
        robot.reset(q)
        flange = np.array(client.getLinkState(robot.body, tool0, computeForwardKinematics=True)[4])
        tcp, orientation = robot.tcp_pose()
        axis = np.array(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)[:, 2]
        assert np.allclose(tcp, flange + robot.config.tcp_offset * axis, atol=1e-6)


def test_scene_image_is_deterministic_and_sees_the_box(peg):
    task, world = peg
    camera = CameraConfig(image_size=64)
    world.robot.reset(home_joints(task, world.robot))
    task.build(world, {"x": 0.7, "y": 0.0})
    first, second = render(world.client, camera), render(world.client, camera)
    assert first.shape == (64, 64, 3) and first.dtype == np.uint8
    assert first.tobytes() == second.tobytes()
    task.build(world, {"x": 0.7, "y": 0.2})
    moved = render(world.client, camera)
    assert np.abs(moved.astype(int) - first.astype(int)).sum(axis=2).astype(bool).sum() > 20
