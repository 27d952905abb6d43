"""Task D, placement into a tilted box: the 6-D expert, the success check, scene sets, depth cameras and rendering."""

import pytest

pybullet = pytest.importorskip("pybullet")

import dataclasses  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from nfmp.errors import ConfigError  # noqa: E402
from nfmp.sim.depth_render import projection_matrix, render_depth, render_depth_views, view_matrix  # noqa: E402
from nfmp.sim.execute import execute_scene  # noqa: E402
from nfmp.sim.experts import (  # noqa: E402
    follow_path,
    home_joints,
    minimum_jerk_orientations,
    minimum_jerk_path,
    plan_expert,
)
from nfmp.sim.world import Box  # noqa: E402

EXTREMES = [{"yaw": -30.0, "gap": 1.0}, {"yaw": 30.0, "gap": 5.0}, {"yaw": 0.0, "gap": 3.0}]
SCENE = {"yaw": 15.0, "gap": 4.0}



def _joints(task, world, waypoints, orientations):
    """The expert's path law and IK through other ``waypoints`` ``(K, 3)`` / ``orientations`` ``(K, 4)``."""
    path, turns = minimum_jerk_path(waypoints)[0], minimum_jerk_orientations(waypoints, orientations)
    return follow_path(world.robot, path, home_joints(task, world.robot), turns)[0]



def test_expert_reaches_every_waypoint_pose_and_succeeds(tilted):
    task, world = tilted
    robot = world.robot
    step_limit = 2.0944 * 5.0 / 99  # the UR10's slowest joint speed over one of 100 rows replayed in 5 s
    for parameters in EXTREMES:
        motion = plan_expert(task, robot, parameters)
        assert motion.trajectory.shape == (100, 6)
        assert np.abs(np.diff(motion.trajectory, axis=0)).max() < step_limit / 2
        goals = Rotation.from_quat(task.tool_orientations(parameters))
        for point, goal, time in zip(motion.waypoints, goals, motion.waypoint_times):
            robot.reset(motion.trajectory[round(time * 99)])  # at rest at a waypoint: the nearest sample is on it
            position, orientation = robot.tcp_pose()
            assert np.linalg.norm(position - point) < 1e-3
            assert np.degrees((goal.inv() * Rotation.from_quat(orientation)).magnitude()) < 0.1
        # the approach axis (tool z) ends along the box's inward axis
        axis = task.box_pose(parameters)[1].apply([0.0, 0.0, -1.0])
        assert np.allclose(Rotation.from_quat(robot.tcp_pose()[1]).apply([0.0, 0.0, 1.0]), axis, atol=1e-3)
        result = execute_scene(task, world, "expert", parameters, motion.trajectory)
        assert result.success, result.reasons
        assert result.details["cube_below_rim_mm"] == pytest.approx(60, abs=1)
        assert abs(result.details["cube_offset_x_mm"]) < 1 and abs(result.details["cube_offset_y_mm"]) < 1


def test_a_motion_into_the_rim_or_the_lid_fails_by_contact(tilted, replay_fails):
    task, world = tilted
    waypoints, orientations = task.waypoints(SCENE), task.tool_orientations(SCENE)
    rotation = task.box_pose(SCENE)[1]
    along, across = rotation.apply([0.0, 1.0, 0.0]), rotation.apply([1.0, 0.0, 0.0])
    shifted = waypoints + np.outer([0.0, 1.0, 1.0], 0.04 * along)  # 4 cm along the opening: the fingers hit the rim
    result = replay_fails(task, world, _joints(task, world, shifted, orientations), SCENE, "touched box (gripper_")
    assert result.details["box_contact_steps"] > 0
    at_lid = waypoints + np.outer([0.0, 1.0, 1.0], 0.07 * across)  # aimed at the lid beside the opening
    replay_fails(task, world, _joints(task, world, at_lid, orientations), SCENE, "touched box (cube")


def test_a_motion_that_stops_short_of_the_opening_fails(tilted, replay_fails):
    task, world = tilted
    # ends at the pre-place pose
    short = _joints(task, world, task.waypoints(SCENE)[:2], task.tool_orientations(SCENE)[:2])
    result = replay_fails(task, world, short, SCENE, "below the rim (needs 30 mm)")
    assert result.details["cube_below_rim_mm"] == pytest.approx(-(15 + 120), abs=1)
    assert result.details["box_contact_steps"] == 0


def test_the_expert_of_another_tilt_fails(tilted, replay_fails):
    task, world = tilted
    other = plan_expert(task, world.robot, {"yaw": 15.0, "gap": 2.0}).trajectory
    replay_fails(task, world, other, SCENE, "touched box")


def test_gap_is_a_whole_number_and_scene_sets():
    from nfmp.sim.tasks import get_task

    task = get_task("tilted-box")
    with pytest.raises(ConfigError, match="whole number"):
        task.validate({"yaw": 0.0, "gap": 2.5})
    with pytest.raises(ConfigError, match="outside its bounds"):
        task.validate({"yaw": 31.0, "gap": 2.0})
    assert [task.pitch({"gap": float(g)}) for g in range(1, 6)] == [10.0, 17.5, 25.0, 32.5, 40.0]
    sets = task.named_sets()
    train, test = ({(p["yaw"], p["gap"]) for p in sets[name]} for name in ("train", "test"))
    assert len(sets["train"]) == len(train) == 9 and len(sets["test"]) == len(test) == 12
    assert not train & test
    assert train == {(p["yaw"], p["gap"]) for p in task.grid(3)}
    assert {gap for _, gap in test} == {1.0, 2.0, 3.0, 4.0, 5.0}


def test_stand_carries_the_box_and_bounds_hold_the_scene(tilted):
    task, world = tilted
    client = world.client
    bounds = task.fusion_bounds()
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    for parameters in task.grid(5):
        scene = task.build(world, parameters)
        box, stand = scene.bodies["box"], scene.bodies["stand"]
        # the box rests on the plate (lower edge) and on the support's top edge, without sinking into either
        touching = client.getClosestPoints(box, stand, 0.002)
        assert all(pt[8] > -0.001 for pt in touching) and len(touching) >= 2
        origin, rotation = task.box_pose(parameters)
        edges = rotation.inv().apply(np.array([pt[5] for pt in touching]) - origin)
        assert np.allclose(sorted({round(x, 2) for x in edges[:, 0]}), [-0.10, 0.07], atol=0.005)
        assert not client.getClosestPoints(box, scene.bodies["table"], 0.005)
        for body in (box, stand):
            corner_low, corner_high = client.getAABB(body)
            low, high = np.minimum(low, corner_low), np.maximum(high, corner_high)
    assert np.all(low - bounds[0] >= 0.019) and np.all(bounds[1] - high >= 0.019)
    assert np.all(low - bounds[0] <= 0.025) and np.all(bounds[1] - high <= 0.025)


def test_rendered_depth_lies_on_the_faces_of_a_box(tilted):
    task, world = tilted
    size, centre = np.array([0.2, 0.1, 0.15]), np.array([0.78, 0.05, 0.95])
    rotation = Rotation.from_euler("ZY", [25.0, -20.0], degrees=True)
    world.clear_objects()
    world.add_object((Box(tuple(size)),), (1.0, 0.0, 0.0, 1.0), centre, rotation.as_quat())
    world.robot.reset(task.image_pose(home_joints(task, world.robot)))
    cameras = task.depth_cameras()
    cameras.append(dataclasses.replace(cameras[0], cx=cameras[0].cx + 25.0, cy=cameras[0].cy - 17.0))  # off-centre
    for view in render_depth_views(world.client, cameras):
        assert view.depth.dtype == np.float32 and view.depth.shape == (240, 320)
        points = view.points()
        points = points[(np.linalg.norm(points - centre, axis=1) < 0.3) & (points[:, 2] > 0.75)]  # above the table
        excess = np.abs(rotation.inv().apply(points - centre)) - size / 2
        distance = np.linalg.norm(np.maximum(excess, 0), axis=1) + np.minimum(excess.max(axis=1), 0)
        assert len(points) > 3000 and np.abs(distance).max() < 0.001, (len(points), np.abs(distance).max())


def test_depth_noise_and_dropout(tilted):
    task, world = tilted
    task.build(world, SCENE)
    camera = task.depth_cameras()[5]
    clean = render_depth(world.client, camera)
    noisy = render_depth(world.client, camera, noise_mm=2.0, dropout=0.25, rng=np.random.default_rng(0))
    measured = clean > 0
    assert measured.mean() > 0.9
    assert (noisy[measured] == 0).mean() == pytest.approx(0.25, abs=0.01)
    kept = measured & (noisy > 0)
    assert 1000 * np.std(noisy[kept] - clean[kept]) == pytest.approx(2.0, rel=0.05)
    with pytest.raises(ValueError, match="random generator"):
        render_depth(world.client, camera, noise_mm=1.0)


def test_depth_cameras_see_the_opening_but_not_the_parked_arm(tilted):
    task, world = tilted
    client, robot = world.client, world.robot
    home = home_joints(task, robot)
    cameras = task.depth_cameras()
    assert len(cameras) == 8 and {(c.width, c.height) for c in cameras} == {(320, 240)}
    for parameters in (EXTREMES[0], EXTREMES[1]):
        scene = task.build(world, parameters)
        robot.reset(task.image_pose(home))
        inside = 0
        origin, rotation = task.box_pose(parameters)
        for camera in cameras:
            segments = client.getCameraImage(
                camera.width, camera.height, viewMatrix=view_matrix(camera), projectionMatrix=projection_matrix(camera),
                renderer=client.ER_TINY_RENDERER,
            )[4]
            seen = set(np.unique(segments).tolist())
            assert robot.body not in seen and {scene.bodies["box"], scene.bodies["stand"]} <= seen
        for view in render_depth_views(client, cameras):
            local = rotation.inv().apply(view.points() - origin)
            # the floor and walls inside the box (floor's top at 15 mm, lid's inner face at 125 mm), through the opening
            within = (np.abs(local[:, :2]) < (0.08, 0.09)).all(axis=1) & (local[:, 2] > 0.014) & (local[:, 2] < 0.124)
            inside += int(within.sum())
        assert inside > 1000  # the fusion sees the opening open


def test_generated_surface_scenes_match_the_true_scene(tilted, tmp_path):
    """A generated tilted-box scene is a fused surface in the task's box: its mesh lies on the true boxes, the
    cameras saw into the opening, and the dataset reads back exactly."""
    from nfmp.data import load_dataset
    from nfmp.eval.surface import opening_probes, surface_errors
    from nfmp.codecs.depth import read_cameras
    from nfmp.codecs.fusion import mesh_signed_distance
    from nfmp.sim.generate import generate
    from nfmp.sim.geometry import body_boxes, union_distance

    task, world = tilted
    dataset = generate("tilted-box", tmp_path / "d", grid=None, random=1, seed=3, depth_noise_mm=1.0, world=world, depth_views_dir=tmp_path / "views")
    assert dataset.scene_modality == "sdf" and dataset.metadata["depth_noise_mm"] == 1.0 and len(dataset.metadata["depth_cameras"]) == 8
    scene, parameters = dataset.demos[0].scene, dataset.demos[0].task_parameters
    assert np.array_equal(scene.bounds, task.fusion_bounds()) and len(scene.points) == 50000
    boxes = body_boxes(world.client, list(task.build(world, parameters).bodies.values()))
    errors = surface_errors(scene.mesh, boxes, task.fusion_bounds())
    # measured 0.39 and 4.7 mm with 1 mm noise (0.31-0.58 and 4.7-5.3 over three scenes and noise 0-2 mm)
    assert errors["accuracy_mm"] < 1.0 and errors["completeness_mm"] < 8, errors
    exact = union_distance(boxes, scene.points.astype(np.float64))
    assert np.median(np.abs(scene.distances - exact)) < 0.001  # measured 0.34 mm (0.21-0.54)
    assert (mesh_signed_distance(scene.mesh)(opening_probes(task, parameters)) > 0).all()  # the opening and inside are free
    again = load_dataset(tmp_path / "d").demos[0].scene
    assert np.array_equal(again.points, scene.points) and np.array_equal(again.distances, scene.distances)
    # the depth views it fused, as a folder nfmp fuse reads (depth in whole mm)
    views, bounds = read_cameras(tmp_path / "views" / dataset.demos[0].name / "cameras.json")
    assert len(views) == 8 and np.allclose(bounds, task.fusion_bounds())
    assert all(v.camera.to_dict("")["width"] == v.depth.shape[1] for v in views) and max(v.depth.max() for v in views) > 0.5
