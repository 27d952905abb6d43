"""The ``centroid`` objective: reading a scene by the centroid of its changed pixels, and choosing it by
leave-one-out at training (issue 28)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nfmp.auto import with_data_objective
from nfmp.blend import blend_weights
from nfmp.config import with_overrides
from nfmp.data import Demonstration, DemonstrationSet, Trajectory
from nfmp.data.synthetic import grid_dataset, make_dataset, render_scene
from nfmp.errors import CheckpointError, ConfigError
from nfmp.predict import load_run, predict
from nfmp.scenes.centroid import CentroidReading
from nfmp.scenes.image import gaussian_blur, image_to_values
from nfmp.train import train
from nfmp.tto import test_time_optimise as optimise

STEP = 12  # px between neighbouring training squares


def square_scene(row: float, column: float, size: int = 48, side: int = 6) -> np.ndarray:
    """A grey image with a red square whose top-left corner is at (``row``, ``column``) px, anti-aliased by area
    coverage so that a fractional position moves its centroid exactly."""
    coverage_rows = np.clip(np.minimum(np.arange(size) + 1, row + side) - np.maximum(np.arange(size), row), 0, 1)
    coverage_cols = np.clip(np.minimum(np.arange(size) + 1, column + side) - np.maximum(np.arange(size), column), 0, 1)
    cover = coverage_rows[:, None] * coverage_cols[None, :]
    image = (1 - cover[..., None]) * np.array([120, 120, 120]) + cover[..., None] * np.array([220, 20, 20])
    return np.round(image).astype(np.uint8)


def grid_positions() -> np.ndarray:
    """``(9, 2)`` top-left corners (px) of the training squares: a 3 x 3 grid, :data:`STEP` apart."""
    return np.array([(10 + STEP * i, 10 + STEP * j) for i in range(3) for j in range(3)], dtype=float)


def centroid_px(row: float, column: float, side: int = 6) -> np.ndarray:
    return np.array([row + side / 2, column + side / 2])


def test_the_centroid_reading_places_a_square_between_training_positions_exactly():
    positions = grid_positions()
    reading = CentroidReading.fit(np.stack([square_scene(*p) for p in positions]))
    rng = np.random.default_rng(0)
    blend_errors, centroid_errors = [], []
    training = np.stack([square_scene(*p) for p in positions])
    blurred = lambda images: gaussian_blur(image_to_values(images).reshape(len(images), 48, 48, 3).permute(0, 3, 1, 2), 0.16 * 48).reshape(len(images), -1).double().numpy()  # noqa: E731
    basis = blurred(training)
    for truth in rng.uniform(10, 10 + 2 * STEP, size=(12, 2)):
        scene = square_scene(*truth)
        centroid = reading.scene_centroids(scene[None])[0]
        weights, loss = reading.weights(centroid)
        assert weights.min() >= 0 and weights.sum() == pytest.approx(1.0, abs=1e-9)
        assert loss < 1e-12
        # the most local combination: the corners of one triangle of the grid cell around the square
        assert (weights > 1e-9).sum() <= 3
        nearest = np.abs(positions - truth).max(axis=1) <= STEP + 1e-9
        assert weights[~nearest].sum() < 1e-9
        centroid_errors.append(np.abs(weights @ positions - truth).max())
        blend_errors.append(np.abs(blend_weights(basis, blurred(scene[None])[0])[0] @ positions - truth).max())
    # the changed pixels' centroid moves with the square, to the pixel its edge is counted in (0.06-0.22 px); the
    # blend of blurred images leans towards the nearest training square
    assert max(centroid_errors) < 0.3
    assert np.median(blend_errors) > 3 * np.median(centroid_errors)


def test_a_centroid_outside_the_training_hull_takes_the_hulls_nearest_point():
    positions = grid_positions()
    reading = CentroidReading.fit(np.stack([square_scene(*p) for p in positions]))
    outside = reading.scene_centroids(square_scene(4.0, 22.0)[None])[0]  # 6 px above the top row
    weights, loss = reading.weights(outside)
    assert weights.sum() == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(weights @ reading.centroids, [centroid_px(10.0, 22.0)[0] / 48, centroid_px(10.0, 22.0)[1] / 48], atol=1e-5)
    assert loss == pytest.approx((6 / 48) ** 2, rel=1e-4)
    allowed = np.arange(9) != 4
    assert reading.weights(outside, allowed)[0][4] == 0.0


def test_a_centroid_just_outside_a_nearly_straight_hull_edge_is_read_from_its_nearest_training_scenes():
    """The right column of training centroids with its middle one 0.05 px inside the chord of the other two (as
    perspective and rendering leave peg-in-hole's rows): a centroid 0.02 px outside that edge, between the top and
    the middle one, is read from those two (HULL_SLACK), not from the chord's ends, 24 px apart."""
    side = 48
    centroids = np.array([centroid_px(*p) for p in grid_positions()])
    centroids[5, 1] -= 0.05
    reading = CentroidReading(np.zeros((side, side, 3), np.uint8), centroids / side, np.ones(9, np.int64), np.full(9, 0.02))
    scene = np.array([19.0, 37.02]) / side
    weights, loss = reading.weights(scene)
    assert set(np.flatnonzero(weights > 1e-6)) == {2, 5}
    assert weights[2] == pytest.approx(0.5, abs=0.01)
    assert np.sqrt(loss) * side < 0.2  # px between the centroid and the weights' average (0.02 + the slack)


def test_scenes_without_changed_pixels_have_no_centroid():
    images = np.stack([square_scene(10.0, 10.0), square_scene(10.0, 22.0), square_scene(10.0, 34.0)])
    reading = CentroidReading.fit(images)
    assert np.isnan(reading.scene_centroids(np.full((1, 48, 48, 3), 120, np.uint8))).all()
    assert reading is not None and np.isfinite(reading.centroids).all()  # the median of three squares is the empty grey
    same = np.stack([square_scene(10.0, 10.0)] * 2 + [square_scene(10.0, 30.0)])
    assert CentroidReading.fit(same) is None  # the twins are the median: they have no centroid
    with pytest.raises(ConfigError, match="reading was fitted on"):
        reading.scene_centroids(np.zeros((1, 32, 32, 3), np.uint8))


def test_a_scene_whose_change_is_not_one_patch_of_a_known_size_is_left_to_the_blend():
    reading = CentroidReading.fit(np.stack([square_scene(*p) for p in grid_positions()]))
    assert reading.one_object and np.allclose(reading.areas, 36 / 48**2, rtol=0.2)
    beside = np.minimum(square_scene(16.0, 16.0), square_scene(36.0, 36.0))  # a second square: two patches
    lit = np.clip(square_scene(16.0, 16.0).astype(int) + 40, 0, 255).astype(np.uint8)  # brighter light: the whole image changed
    big = square_scene(16.0, 16.0, side=14)  # 5.4 times the training squares' area
    small = square_scene(16.0, 16.0, side=2)
    centroids = reading.scene_centroids(np.stack([square_scene(16.0, 16.0), beside, lit, big, small]))
    assert np.isfinite(centroids[0]).all() and np.isnan(centroids[1:]).all()
    # specks beside the square (together under a quarter of a training square: 9 px) are left out; a 4 x 4 px
    # object is not a speck
    specks, blob = square_scene(16.0, 16.0), square_scene(16.0, 16.0)
    specks[40:42, 40:42], specks[2, 44] = (20, 20, 220), (20, 20, 220)
    blob[38:42, 38:42] = (20, 20, 220)
    centroids = reading.scene_centroids(np.stack([specks, blob])) * 48
    assert centroids[0] == pytest.approx(centroid_px(16.0, 16.0)) and np.isnan(centroids[1]).all()


def test_the_reading_round_trips_and_a_malformed_one_is_refused():
    reading = CentroidReading.fit(np.stack([square_scene(*p) for p in grid_positions()]))
    tensors, meta = reading.to_state()
    back = CentroidReading.from_state(tensors, meta, "model.safetensors")
    assert np.array_equal(back.reference, reading.reference) and np.array_equal(back.centroids, reading.centroids)
    assert CentroidReading.from_state({}, {}, "model.safetensors") is None
    with pytest.raises(CheckpointError, match="model.safetensors.*centroid reading is malformed.*float64"):
        CentroidReading.from_state(tensors | {"reading.centroids": tensors["reading.centroids"].float()}, meta, "model.safetensors")
    with pytest.raises(CheckpointError, match="tolerance"):
        CentroidReading.from_state(tensors, {"centroid_reading": {"tolerance": 0.5}}, "model.safetensors")
    with pytest.raises(CheckpointError, match="reading.reference"):
        CentroidReading.from_state({"reading.centroids": tensors["reading.centroids"]}, meta, "model.safetensors")


def two_squares_dataset(separations: list[float]) -> DemonstrationSet:
    """Two squares moving apart symmetrically about the image centre (their centroid never moves), a motion that
    grows with their separation: what the centroid cannot read and the blend can."""
    demos = []
    for index, gap in enumerate(separations):
        image = np.minimum(square_scene(13.0, 13.0 - gap, size=32), square_scene(13.0, 13.0 + gap, size=32))  # both red on grey
        t = np.linspace(0, 1, 100)[:, None]
        demos.append(Demonstration(f"demo_{index:03d}", image, [Trajectory(np.hstack([t * gap / 10, -t, t**2]))], {"gap": gap}))
    return DemonstrationSet("two-squares", "rgb", ["j1", "j2", "j3"], "rad", demos, {"gap": (min(separations), max(separations))})


@pytest.mark.parametrize(
    ("dataset", "patches", "chosen"),
    [(lambda: grid_dataset(3), 1, "centroid"), (lambda: two_squares_dataset([0.0, 8.0, 16.0]), 2, "blend")],
    ids=["one-box", "two-squares"],
)
def test_auto_reads_by_the_centroid_where_one_object_moved(tmp_path, tiny_config, dataset, patches, chosen):
    result_dir = tmp_path / "run"
    train(dataset(), tiny_config(steps=2), result_dir, show_progress=False)
    run = load_run(result_dir)
    assert run.config.tto.objective == chosen and run.config.tto.motion == "vertices"
    assert run.reading is not None and run.reading.patches.max() == patches
    assert run.calibration is not None  # calibrated with the objective it chose
    implicit = with_overrides(tiny_config(steps=2), ["model.motion.name=implicit"])
    assert with_data_objective(implicit, "rgb", run.reading).tto.objective == "auto"  # resolved to blend later


def test_the_centroid_run_predicts_from_its_stored_reading_and_old_runs_are_told(tmp_path, tiny_config):
    config = with_overrides(tiny_config(steps=20), ["tto.objective=centroid"])
    train(grid_dataset(3), config, tmp_path / "run", show_progress=False)
    run = load_run(tmp_path / "run")
    test = make_dataset([(0.25, 0.75), (0.6, 0.4)])
    found = predict(run, test.scene_list())
    # the reading is the weights of the scene's centroid among the training centroids
    centroids = run.reading.scene_centroids(np.stack(test.scene_list()))
    np.testing.assert_allclose(found.tto.weights @ run.reading.centroids, centroids, atol=1e-6)
    two_boxes = np.minimum(render_scene(0.2, 0.2), render_scene(0.8, 0.8))  # no centroid of one object: the blend reads it
    blended = optimise(run.model, [two_boxes], dataclasses.replace(run.config.tto, objective="blend")).weights
    np.testing.assert_array_equal(predict(run, [two_boxes]).tto.weights, blended)
    run.reading = None  # a run from before nfmp kept centroids
    with pytest.raises(ConfigError, match="centroid.*does not keep"):
        predict(run, test.scene_list())
    same = [grid_dataset(3).demos[0]] * 2 + [grid_dataset(3).demos[1]]
    twins = dataclasses.replace(grid_dataset(3), demos=[dataclasses.replace(d, name=f"d{i}") for i, d in enumerate(same)])
    with pytest.raises(ConfigError, match="centroid.*median"):
        train(twins, config, tmp_path / "twins", show_progress=False)
