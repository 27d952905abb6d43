"""Task C, pick and place around a wall: scenes, both experts, the success check, distractors, generation."""

import pytest

pybullet = pytest.importorskip("pybullet")

import numpy as np  # noqa: E402

from nfmp.data import load_dataset, write_dataset  # noqa: E402
from nfmp.errors import ConfigError  # noqa: E402
from nfmp.sim.execute import execute_scene, execute_trajectories  # noqa: E402
from nfmp.sim.experts import home_joints, minimum_jerk_path  # noqa: E402
from nfmp.sim.generate import generate_dataset  # noqa: E402
from nfmp.sim.tasks.pick_place_wall import CONTAINER_NAME, WALL_NAME  # noqa: E402

SCENE = {"boxes": 3.0, "offset": 0.0}


def _path(task, parameters, mode):
    return minimum_jerk_path(task.waypoints(parameters, mode))[0]



def test_both_experts_go_around_opposite_ends_and_succeed(pick_place):
    task, world = pick_place
    wall_ends = (0.70 - 0.12, 0.70 + 0.12)
    for mode, passes in zip(task.modes, (lambda x: x < wall_ends[0] - 0.08, lambda x: x > wall_ends[1] + 0.08)):
        path = _path(task, SCENE, mode)
        crossing = path[np.argmin(np.abs(path[:, 1]))]  # where the path crosses the wall's line y = 0
        assert passes(crossing[0]), (mode, crossing)
        assert crossing[2] < 0.70 + 0.22  # below the wall's top: it must go around
        result = execute_scene(task, world, mode, SCENE, path)
        assert result.success, result.reasons
        assert result.details["cube_offset_mm"] < 5 and result.details["cube_below_rim_mm"] > 30


def test_success_check_fails_a_path_through_the_wall(pick_place, replay_fails):
    task, world = pick_place
    near = task.waypoints(SCENE, "near")
    straight = minimum_jerk_path(near[[0, 1, 4, 5]])[0]  # lift, straight over y = 0 at carrying height, lower
    replay_fails(task, world, straight, SCENE, f"touched {WALL_NAME}")
    # the mean of the two right motions (what an explicit field learns from both) runs into the wall too
    mean = (_path(task, SCENE, "near") + _path(task, SCENE, "far")) / 2
    replay_fails(task, world, mean, SCENE, f"touched {WALL_NAME}")


def test_success_check_fails_a_drop_outside_the_container(pick_place, replay_fails):
    task, world = pick_place
    other = {"boxes": 3.0, "offset": -0.15}  # the container 15 cm nearer the robot than where the cube is released
    result = replay_fails(task, world, _path(task, other, "far"), {"boxes": 3.0, "offset": 0.15}, "not inside it")
    assert result.details["cube_offset_mm"] == pytest.approx(300, abs=5)
    # released 6 cm from the centre: the cube catches the container's wall on the way down
    replay_fails(task, world, _path(task, {"boxes": 3.0, "offset": 0.06}, "far"), SCENE, f"cube touched {CONTAINER_NAME}")


def test_success_check_fails_a_motion_that_starts_away_from_the_cube(pick_place, replay_fails):
    task, world = pick_place
    path = _path(task, SCENE, "far")
    path[:10] += np.linspace([0.03, 0.0, 0.0], [0.0, 0.0, 0.0], 10)
    replay_fails(task, world, path, SCENE, "from the cube (a grasp needs 10 mm)")


def test_a_path_out_of_reach_fails_without_a_replay(pick_place, replay_fails):
    task, world = pick_place
    path = _path(task, SCENE, "far")
    path[50:] += (1.5, 0.0, 0.0)
    replay_fails(task, world, path, SCENE, "IK cannot follow the path")


def test_boxes_are_whole_numbers():
    from nfmp.sim.tasks import get_task

    task = get_task("pick-place-wall")
    with pytest.raises(ConfigError, match="whole number"):
        task.validate({"boxes": 2.5, "offset": 0.0})
    with pytest.raises(ConfigError, match="not made of whole numbers"):
        task.grid(4)
    assert [p["boxes"] for p in task.grid(3)] == [1.0] * 3 + [3.0] * 3 + [5.0] * 3
    drawn = {p["boxes"] for p in task.sample(200, 0)}
    assert drawn == {1.0, 2.0, 3.0, 4.0, 5.0}
    test = task.named_sets()["test"]
    assert len(test) == 12 and {p["boxes"] for p in test} == {2.0, 4.0}


@pytest.fixture(scope="module")
def two_scenes(pick_place):
    """Two random scenes with two distractors each, 64 px images."""
    return generate_dataset("pick-place-wall", grid=None, random=2, seed=3, image_size=64, distractors=2, world=pick_place[1])


def test_generation_is_deterministic_and_distractors_replay(pick_place, two_scenes, tmp_path):
    task, world = pick_place
    first = two_scenes
    again = generate_dataset("pick-place-wall", grid=None, random=2, seed=3, image_size=64, distractors=2, world=world)
    assert np.array_equal(first.scenes(), again.scenes())
    groups = first.trajectory_groups(100)
    assert all(np.array_equal(a, b) for a, b in zip(groups, again.trajectory_groups(100)))
    assert [g.shape for g in groups] == [(2, 100, 3)] * 2 and first.units == "m"
    assert first.metadata["modes"] == ["near", "far"]
    assert first.metadata["distractors"] == 2
    assert all(len(items) == 2 for items in first.metadata["distractor_objects"].values())
    for demo, group in zip(first.demos, groups):  # distractors never change the expert ...
        assert all(np.array_equal(path, _path(task, demo.task_parameters, mode)) for path, mode in zip(group, task.modes))
    task.build(world, first.demos[0].task_parameters)
    world.robot.reset(task.image_pose(home_joints(task, world.robot)))
    assert not np.array_equal(world.render(), first.demos[0].scene)  # ... but they are in the image
    write_dataset(first, tmp_path / "d")
    loaded = load_dataset(tmp_path / "d")
    report = execute_trajectories("pick-place-wall", loaded, world=world)  # every mode of every scene
    assert report.success_rate == 1.0 and len(report.scenes) == 4
    # a path through a distractor's place fails (it is rebuilt from the metadata)
    item = loaded.metadata["distractor_objects"][loaded.demos[0].name][0]
    path = _path(task, loaded.demos[0].task_parameters, "far")
    path[40:60] = (item["x"], item["y"], 0.70 + 0.02)
    one = execute_trajectories("pick-place-wall", _first(loaded), path[None], world=world)
    assert any("distractor_1" in reason for reason in one.scenes[0].reasons), one.scenes[0].reasons


def _first(dataset):
    import dataclasses

    return dataclasses.replace(dataset, demos=dataset.demos[:1])


def test_position_trajectories_of_the_wrong_shape_are_refused(pick_place):
    task, world = pick_place
    dataset = generate_dataset("pick-place-wall", grid=None, random=1, seed=0, image_size=32, world=world)
    with pytest.raises(ConfigError, match=r"\(S, T, 3\)"):
        execute_trajectories("pick-place-wall", dataset, np.zeros((1, 100, 6)), world=world)


def test_mode_scores_credit_both_experts_and_fault_their_mean(pick_place, two_scenes):
    from nfmp.eval.multi_valued import nearest_modes, score_modes

    world = pick_place[1]
    experts = two_scenes.trajectory_groups(100)
    perfect = score_modes([group[::-1] for group in experts], two_scenes, world, 100)  # far first: the order is free
    assert perfect["both_found"] == perfect["both_succeed"] == perfect["success_best"] == 1.0
    assert perfect["position_error_mm"] == 0.0 and perfect["modes"] == 2.0
    assert perfect["scenes"][0]["assigned"] == [1, 0]
    mean = score_modes([group.mean(axis=0, keepdims=True) for group in experts], two_scenes, world, 100)
    assert mean["both_found"] == mean["success_best"] == 0.0 and mean["position_error_mm"] > 50
    assert any("touched wall" in reason for reason in mean["scenes"][0]["reasons"][0])
    # the nearest training scene of a scene is itself
    assert all(np.array_equal(a, b) for a, b in zip(nearest_modes(two_scenes, two_scenes, 100), experts))
