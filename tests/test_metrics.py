"""Scoring helpers: which unseen scenes lie inside the training scenes' hull, and per-scene scores."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from nfmp.data.synthetic import grid_dataset
from nfmp.eval.runner import score
from nfmp.methods import METHODS
from nfmp.metrics import inside_convex_hull, joint_error, same_scenes

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])


def test_the_hull_holds_its_inside_and_boundary_and_nothing_beyond():
    points = np.array([[0.5, 0.5], [1.0, 1.0], [0.0, 0.3], [1.001, 0.5], [0.5, -0.001], [2.0, 2.0]])
    assert inside_convex_hull(points, SQUARE).tolist() == [True, True, True, False, False, False]


def test_a_flat_hull_is_the_segment_or_point_it_spans():
    segment = np.array([[0.0, 0.0], [1.0, 1.0]])
    assert inside_convex_hull(np.array([[0.25, 0.25], [0.5, 0.6], [1.5, 1.5]]), segment).tolist() == [True, False, False]
    point = np.array([[2.0, 3.0]])
    assert inside_convex_hull(np.array([[2.0, 3.0], [2.0, 3.1]]), point).tolist() == [True, False]


def test_the_hull_test_agrees_with_a_delaunay_triangulation_and_ignores_units():
    vertices = np.random.default_rng(0).uniform(size=(60, 3))
    points = np.random.default_rng(1).uniform(size=(200, 3))
    expected = Delaunay(vertices).find_simplex(points) >= 0
    assert 0 < expected.sum() < len(points)
    assert (inside_convex_hull(points, vertices) == expected).all()
    scale = np.array([1000.0, 1.0, 0.001])  # millimetres, metres, kilometres: the same scenes
    assert (inside_convex_hull(points * scale, vertices * scale) == expected).all()


def test_same_scenes_are_the_training_scenes_up_to_rounding():
    training = np.array([[0.55, -0.2], [0.7, 0.0], [0.85, 0.2]])
    tested = np.array([[0.55, -0.2], [0.7 + 1e-9, 0.0], [0.7, 0.001], [0.85, -0.2]])
    assert same_scenes(tested, training).tolist() == [True, True, False, False]


@pytest.mark.parametrize(
    ("points", "vertices"),
    [(np.zeros((3, 2)), np.zeros((4, 3))), (np.zeros(2), SQUARE), (np.zeros((1, 2)), np.zeros((0, 2))), (np.array([[np.nan, 0.0]]), SQUARE)],
)
def test_bad_hull_input_is_refused(points, vertices):
    with pytest.raises(ValueError, match="expected points|finite"):
        inside_convex_hull(points, vertices)


def test_per_scene_scores_are_the_set_scores_scene_by_scene(tmp_path):
    train, unseen = grid_dataset(3), grid_dataset(4)
    method = METHODS["tp-interp"].from_preset("demo")
    method.fit(train, tmp_path / "run", seed=0, show_progress=False)
    whole = score(method, unseen, task=None)
    scenes = score(method, unseen, task=None, per_scene=True)
    assert "scenes" not in whole
    assert len(scenes["scenes"]) == len(unseen)
    steps = method.dataset.trajectory_steps
    predicted = method.predict(unseen.scenes(), unseen.task_parameter_matrix(), steps).trajectories
    expected = np.degrees(joint_error(predicted, unseen.trajectories(steps)))
    assert [s["joint_error_deg"] for s in scenes["scenes"]] == pytest.approx(expected.tolist(), rel=1e-12)
    assert scenes["joint_error_deg"] == whole["joint_error_deg"] == pytest.approx(expected.mean(), rel=1e-12)
