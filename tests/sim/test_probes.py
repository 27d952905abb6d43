"""The probe scenes of the out-of-distribution benchmark are what they claim to be."""

import numpy as np
import pytest

from nfmp.sim.probes import PEG_BEYOND, WALL_BEYOND, distractor_scenes, out_of_range_scenes
from nfmp.sim.tasks import get_task


@pytest.mark.parametrize(("task_name", "beyond"), [("peg-in-hole", PEG_BEYOND), ("wall-avoidance", WALL_BEYOND)])
def test_out_of_range_scenes_leave_the_bounds_and_distractor_scenes_stay_inside(task_name, beyond):
    bounds = get_task(task_name).bounds()
    images, parameters = out_of_range_scenes(task_name, 4, seed=0, image_size=32)
    assert len(images) == 4 and all(i.shape == (32, 32, 3) and i.dtype == np.uint8 for i in images)
    for scene in parameters:
        outside = [max(low - scene[n], scene[n] - high) for n, (low, high) in bounds.items()]
        assert max(outside) >= beyond - 1e-9, scene
    _, far = out_of_range_scenes(task_name, 3, seed=1, image_size=16, beyond=(0.3, 0.3))
    assert [max(max(low - s[n], s[n] - high) for n, (low, high) in bounds.items()) for s in far] == pytest.approx([0.3] * 3)
    images, parameters = distractor_scenes(task_name, 3, seed=0, image_size=64)
    plain, _ = distractor_scenes(task_name, 3, seed=0, image_size=64, distractors=0)
    assert all(low <= scene[n] <= high for scene in parameters for n, (low, high) in bounds.items())
    assert any((a != b).any() for a, b in zip(images, plain))  # the cubes show (a wall may hide some)
