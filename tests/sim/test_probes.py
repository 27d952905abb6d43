"""The probe scenes of the out-of-distribution benchmark are what they claim to be."""

import pytest

from nfmp.errors import ConfigError
from nfmp.sim.probes import beyond_range, distractor_scenes
from nfmp.sim.tasks import get_task


@pytest.mark.parametrize("task_name", ["peg-in-hole", "wall-avoidance"])
def test_distractor_scenes_stay_inside_the_bounds_and_show_their_cubes(task_name):
    bounds = get_task(task_name).bounds()
    images, parameters = distractor_scenes(task_name, 3, seed=0, image_size=64)
    plain, _ = distractor_scenes(task_name, 3, seed=0, image_size=64, distractors=0)
    assert all(low <= scene[n] <= high for scene in parameters for n, (low, high) in bounds.items())
    assert any((a != b).any() for a, b in zip(images, plain))  # the cubes show (a wall may hide some)


@pytest.mark.parametrize("task_name", ["peg-in-hole", "wall-avoidance", "pick-place-wall", "tilted-box"])
def test_beyond_range_puts_one_parameter_its_share_of_the_range_past_the_bounds(task_name):
    task = get_task(task_name)
    for spec in task.parameters:
        for side in "+-":
            try:
                scenes = beyond_range(task_name, f"{side}{spec.name}", 0.25, 3, seed=2)
            except ConfigError as err:  # a side the simulator cannot build (a wall below 1 cm, 0 blocks)
                assert "can build" in str(err)
                continue
            past = spec.low - 0.25 * (spec.high - spec.low) if side == "-" else spec.high + 0.25 * (spec.high - spec.low)
            for scene in scenes:
                assert scene[spec.name] == pytest.approx(past) or (spec.integer and abs(scene[spec.name] - past) < 1)
                assert task.validate(scene, outside_range=True) == scene
                assert all(p.low <= scene[p.name] <= p.high for p in task.parameters if p.name != spec.name)
    with pytest.raises(ConfigError, match="has the parameters"):
        beyond_range(task_name, "nothing", 0.25, 1)


def test_beyond_range_rounds_whole_numbers_outwards():
    assert {p["boxes"] for p in beyond_range("pick-place-wall", "boxes", 0.25, 3, seed=1)} == {6.0}
    assert {p["gap"] for p in beyond_range("tilted-box", "-gap", 0.25, 2)} == {0.0}
