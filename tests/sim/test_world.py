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


def _box_column(image: np.ndarray, empty: np.ndarray) -> float:
    """The column of the centroid of the pixels where ``image`` differs from ``empty``, weighted by how much."""
    difference = np.abs(image.astype(float) - empty.astype(float)).max(axis=-1)
    return float((difference * np.arange(image.shape[1])).sum() / difference.sum())


def test_supersampled_image_follows_a_sub_pixel_move_that_one_ray_misses(peg):
    """At 128 px a pixel spans about 7 mm of table: a box moved sideways by 1 mm at a time moves by about a seventh
    of a pixel in the image. With one ray per pixel its edges move in whole pixels, so its steps are uneven; with 4x4
    rays averaged (the default) every step moves its centroid by what the pinhole camera says, within 0.02 px
    (measured: 0.139-0.150 px against 0.146; one ray: 0.07-0.24 px)."""
    task, world = peg
    world.robot.reset(home_joints(task, world.robot))
    steps = 0.001 * np.arange(8)
    columns = {}
    for supersampling in (1, 4):
        camera = CameraConfig(supersampling=supersampling)
        task.build(world, {"x": 0.7, "y": 1.5})  # out of view: the table and the robot alone
        empty = render(world.client, camera)
        columns[supersampling] = []
        for y in steps:
            task.build(world, {"x": 0.7, "y": float(y)})
            columns[supersampling].append(_box_column(render(world.client, camera), empty))
    aliased, smooth = np.diff(columns[1]), np.diff(columns[4])
    camera = CameraConfig()
    focal = camera.image_size / 2 / np.tan(np.radians(camera.fov_deg) / 2)
    depth = np.linalg.norm(np.subtract(camera.eye, (0.7, 0.0, 0.75)))
    expected = focal * 0.001 / depth  # px per mm, about 0.15
    assert np.abs(smooth - expected).max() < 0.02
    assert np.abs(aliased - expected).max() > 0.05


def test_supersampling_is_checked():
    from nfmp.errors import ConfigError
    from nfmp.sim.camera import check_supersampling

    assert check_supersampling(4, 128) == 4
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ConfigError, match="supersampling"):
            check_supersampling(bad, 128)
    with pytest.raises(ConfigError, match="4096"):
        check_supersampling(8, 1024)
