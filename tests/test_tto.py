"""Test-time optimisation recovers known scenes and their motions; prediction works at any time resolution."""

import dataclasses

import numpy as np
import pytest
import torch

from nfmp.auto import resolved_config
from nfmp.config import preset, with_overrides
from nfmp.errors import ConfigError, DatasetError
from nfmp.metrics import joint_error
from nfmp.eval.oracle import fit_hull_to_motion
from nfmp.methods import NFMPMethod
from nfmp.motions import best_trajectories
from nfmp.predict import decode_motion, predict, render_scenes
from nfmp.tto import test_time_optimise as optimise_scenes

DEG = 180.0 / np.pi


def test_tto_recovers_a_scene_rendered_from_a_known_mixture(trained_run):
    model = trained_run.model
    codes = model.embeddings.detach()
    mixtures = torch.zeros(3, len(codes))
    mixtures[0, [0, 1]] = torch.tensor([0.6, 0.4])
    mixtures[1, [4, 5, 7]] = torch.tensor([0.5, 0.3, 0.2])
    mixtures[2, [2, 5]] = torch.tensor([0.5, 0.5])  # neighbours on the grid: the interpolation region
    targets = mixtures @ codes
    scenes = np.stack(render_scenes(trained_run, targets))
    result = optimise_scenes(model, scenes, dataclasses.replace(trained_run.config.tto, steps=300))
    expected_motion = best_trajectories(decode_motion(model, targets, 100)[0])
    found_motion = best_trajectories(decode_motion(model, result.embeddings, 100)[0])
    motion_error = joint_error(found_motion, expected_motion) * DEG
    recovered = np.stack(render_scenes(trained_run, result.embeddings)).astype(np.float64)
    pixel_rmse = np.sqrt(((recovered - scenes.astype(np.float64)) ** 2).mean(axis=(1, 2, 3)))
    assert np.allclose(result.weights.sum(axis=1), 1.0, atol=1e-5)
    assert (pixel_rmse < 3.0).all(), pixel_rmse  # out of 255; measured 1.3-2.0
    assert (motion_error < 0.6).all(), motion_error  # degrees; measured 0.1-0.4
    # the scene error TTO reports is the one of its final embedding
    assert result.reconstruction_error.shape == (3,) and (result.reconstruction_error < 1e-3).all()


def own_demo_errors(run, train_set) -> tuple[np.ndarray, np.ndarray]:
    """TTO (the run's own config) on the training scenes: ``(N,)`` whether each scene's largest weight is its own
    demo, and ``(N,)`` the joint error (deg) of its decoded motion to its own demo."""
    result = optimise_scenes(run.model, train_set.scenes(), run.config.tto)
    solutions, _ = decode_motion(run.model, result.embeddings, 100)
    assert all(s.trajectories.shape == (1, 100, 3) and s.costs.tolist() == [0.0] for s in solutions)
    errors = joint_error(best_trajectories(solutions), train_set.trajectories(100)) * DEG
    return result.weights.argmax(axis=1) == np.arange(len(train_set)), errors


def test_tto_on_training_scenes_finds_their_own_demo(trained_run, synthetic_train):
    own, errors = own_demo_errors(trained_run, synthetic_train)
    assert own.sum() >= 8
    # The paper's TTO can leave one training scene far off its demo (10-33 deg in 2 of 10 seed and thread runs,
    # own demo found or not); the 8th smallest error stays at 1.36 deg or less (BENCHMARKS.md, "Test limits").
    assert (errors < 2.0).sum() >= 8, errors


def test_the_uniform_start_is_the_mean_embedding(trained_run, synthetic_train):
    config = dataclasses.replace(trained_run.config.tto, init="uniform", steps=1, lr=1e-12)
    result = optimise_scenes(trained_run.model, synthetic_train.scenes()[:2], config)
    np.testing.assert_allclose(result.weights, 1.0 / len(synthetic_train), atol=1e-6)


def test_prediction_at_any_resolution_and_scene_checks(trained_run, synthetic_test):
    scenes = synthetic_test.scenes()[:2]
    fine = predict(trained_run, scenes, steps=250)
    assert fine.trajectories.shape == (2, 250, 3) and fine.times.shape == (250,)
    coarse = predict(trained_run, scenes, steps=50)
    # the same field sampled at two resolutions agrees where the samples coincide (t = 0 and t = 1)
    np.testing.assert_allclose(fine.trajectories[:, [0, -1]], coarse.trajectories[:, [0, -1]], atol=2e-3)
    with pytest.raises(DatasetError, match="trained on 32x32"):
        predict(trained_run, np.zeros((1, 16, 16, 3), np.uint8))



def test_tto_options_change_at_inference(trained_run, synthetic_test):
    method = NFMPMethod.load(trained_run.path)
    method.configure_inference(["tto.steps=4", "tto.pixels_per_scene=256"])
    prediction = method.predict(synthetic_test.scene_list()[:2], None, 20)
    assert prediction.tto.loss_history.shape == (4, 2) and method.run.config.tto.pixels_per_scene == 256
    assert prediction.trajectories.shape == (2, 20, 3) and len(prediction.solutions) == 2


def test_a_scenes_result_does_not_depend_on_the_rest_of_the_batch(trained_run, synthetic_test):
    """Each scene samples from its own generator seeded from its content and is computed one row at a time: alone,
    in a batch, at another position, split across batches or with two starts, its result is bit for bit the same."""
    model, config = trained_run.model, trained_run.config.tto
    scenes = synthetic_test.scene_list()[:5]
    together = optimise_scenes(model, scenes, config)
    alone = optimise_scenes(model, scenes[2:3], config)
    reversed_order = optimise_scenes(model, scenes[::-1], config)
    split = optimise_scenes(model, scenes, config, batch_size=2)
    for other, order in ((alone, [2]), (reversed_order, [4, 3, 2, 1, 0]), (split, [0, 1, 2, 3, 4])):
        assert np.array_equal(together.weights[order], other.weights)
        assert np.array_equal(together.reconstruction_error[order], other.reconstruction_error)
        assert torch.equal(together.embeddings[order], other.embeddings)
    # another seed draws other samples: the weights move (so the check above is not vacuous)
    reseeded = optimise_scenes(model, scenes, dataclasses.replace(config, seed=1))
    assert np.abs(together.weights - reseeded.weights).max() > 1e-3


def test_leave_one_out_keeps_a_training_scene_off_its_own_embedding(trained_run, synthetic_train):
    model, config = trained_run.model, trained_run.config.tto
    scenes = synthetic_train.scene_list()[:3]
    result = optimise_scenes(model, scenes, config, leave_out=[0, 1, 2])
    assert (result.weights[np.arange(3), [0, 1, 2]] == 0.0).all()
    assert np.allclose(result.weights.sum(axis=1), 1.0, atol=1e-5)
    own = optimise_scenes(model, scenes, config)
    assert (result.reconstruction_error > own.reconstruction_error).all()


def test_the_oracle_hull_recovers_the_motion_of_a_known_mixture(trained_run):
    """fit_hull_to_motion, the benchmarks' bound on what TTO could reach, finds hull weights for a known motion."""
    model = trained_run.model
    codes = model.embeddings.detach()
    mixtures = torch.zeros(2, len(codes))
    mixtures[0, [0, 1]] = torch.tensor([0.6, 0.4])
    mixtures[1, [2, 5, 7]] = torch.tensor([0.5, 0.3, 0.2])
    target = best_trajectories(decode_motion(model, mixtures @ codes, 100)[0])
    fitted = fit_hull_to_motion(model, target)
    error = joint_error(best_trajectories(decode_motion(model, fitted, 100)[0]), target) * DEG
    nearest = min(joint_error(best_trajectories(decode_motion(model, codes[i : i + 1].expand(2, -1), 100)[0]), target).min() for i in range(len(codes))) * DEG
    assert (error < 1.0).all(), error  # degrees; measured 0.07 and 0.38 (AMD EPYC)
    assert nearest > 5 * error.max(), (nearest, error)  # the closest training demo's motion: measured 6.2 degrees off


# The blend objective: convex weights whose blend of the training renders, blurred, matches the scene.


def _blend(config):
    return dataclasses.replace(config, objective="blend")


def test_blend_recovers_a_known_blend_of_the_training_renders(trained_run):
    model = trained_run.model
    renders = np.stack(render_scenes(trained_run, model.embeddings.detach())).astype(np.float64)
    mixtures = np.zeros((3, len(renders)))
    mixtures[0, [0, 1]] = [0.6, 0.4]
    mixtures[1, [4, 5, 7]] = [0.5, 0.3, 0.2]
    mixtures[2, 8] = 1.0
    scenes = np.tensordot(mixtures, renders, 1).round().astype(np.uint8)
    result = optimise_scenes(model, scenes, _blend(trained_run.config.tto))
    assert np.allclose(result.weights.sum(axis=1), 1.0, atol=1e-6) and (result.weights >= 0).all()
    assert np.abs(result.weights - mixtures).max() < 0.03, result.weights.round(3)  # uint8 rounding only
    assert result.loss_history.shape == (1, 3) and (result.loss_history < 1e-5).all()


def test_blend_finds_each_training_scenes_own_demo_and_leave_one_out_keeps_off_it(trained_run, synthetic_train):
    model, config = trained_run.model, _blend(trained_run.config.tto)
    result = optimise_scenes(model, synthetic_train.scenes(), config)
    assert (result.weights.argmax(axis=1) == np.arange(len(synthetic_train))).all()
    assert result.weights.max(axis=1).min() > 0.9, result.weights.max(axis=1)  # measured 0.957-0.978
    left_out = optimise_scenes(model, synthetic_train.scene_list()[:3], config, leave_out=[0, 1, 2])
    assert (left_out.weights[np.arange(3), [0, 1, 2]] == 0.0).all() and np.allclose(left_out.weights.sum(axis=1), 1.0)
    assert (left_out.reconstruction_error > result.reconstruction_error[:3]).all()


def test_blend_generalises_to_unseen_scenes_better_than_the_field_objective(trained_run, synthetic_test):
    """Between training boxes no hull embedding draws the box, but a blend of blurred renders moves its blur."""
    model = trained_run.model
    truth = synthetic_test.trajectories(100)
    errors = {}
    for objective in ("field", "blend"):
        # the blur the limit was measured with: this task's 32-pixel boxes are a third of the image wide, and half
        # the benchmark tasks' default blur, 0.16, suits them better (0.53x measured with 0.16)
        config = dataclasses.replace(trained_run.config.tto, objective=objective, blur=0.08)
        found = optimise_scenes(model, synthetic_test.scenes(), config).embeddings
        errors[objective] = (joint_error(best_trajectories(decode_motion(model, found, 100)[0]), truth) * DEG).mean()
    assert errors["blend"] < 0.5 * errors["field"], errors  # measured 0.25-0.29x (0.76-0.92 against 2.6-3.7 deg; training seeds 0-2, 1-2 threads)


def test_blend_results_do_not_depend_on_the_batch_and_other_modalities_are_refused(trained_run, synthetic_test):
    model, modality, config = trained_run.model, trained_run.modality, _blend(trained_run.config.tto)
    scenes = synthetic_test.scene_list()[:5]
    together = optimise_scenes(model, scenes, config)
    for other, order in ((optimise_scenes(model, scenes[2:3], config), [2]), (optimise_scenes(model, scenes[::-1], config), [4, 3, 2, 1, 0])):
        assert np.array_equal(together.weights[order], other.weights)
        assert torch.equal(together.embeddings[order], other.embeddings)
        assert np.array_equal(together.reconstruction_error[order], other.reconstruction_error)
    fresh = preset("demo")  # model.scene.name auto: the dataset's modality decides
    with pytest.raises(ConfigError, match="'sdf' scene modality has none: use 'field' or 'auto'"):
        resolved_config(fresh.replace(tto=config), "sdf")
    auto = dataclasses.replace(config, objective="auto")
    assert resolved_config(fresh.replace(tto=auto), "sdf").tto.objective == "field"
    assert resolved_config(fresh.replace(tto=auto), modality.name).tto.objective == "blend"
    with pytest.raises(ConfigError, match="tto.objective 'auto' is resolved when a run is trained"):
        optimise_scenes(model, scenes, auto)


def test_vertices_motion_blends_the_training_motions_with_the_tto_weights(trained_run, synthetic_test):
    config = dataclasses.replace(trained_run.config.tto, objective="blend", motion="vertices")
    found = predict(trained_run, synthetic_test.scene_list(), 50, tto=config)
    vertices = best_trajectories(decode_motion(trained_run.model, trained_run.model.embeddings.detach(), 50)[0])
    np.testing.assert_allclose(found.trajectories, np.tensordot(found.tto.weights, vertices, 1), rtol=0, atol=1e-12)
    at_embedding = predict(trained_run, synthetic_test.scene_list(), 50, tto=dataclasses.replace(config, motion="embedding"))
    np.testing.assert_array_equal(at_embedding.tto.weights, found.tto.weights)
    assert np.abs(at_embedding.trajectories - found.trajectories).max() > 1e-3


def test_auto_motion_blends_vertices_only_for_the_blend_objective_and_an_explicit_field():
    assert resolved_config(preset("demo"), "rgb").tto.motion == "vertices"
    field = preset("demo").replace(tto=dataclasses.replace(preset("demo").tto, objective="field"))
    assert resolved_config(field, "rgb").tto.motion == "embedding"
    implicit = with_overrides(preset("demo"), ["model.motion.name=implicit"])
    assert resolved_config(implicit, "rgb").tto.motion == "embedding"
    with pytest.raises(ConfigError, match="tto.motion must be one of"):
        with_overrides(preset("demo"), ["tto.motion=mean"]).validate()
