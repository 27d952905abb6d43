"""Re-planning: TTO warm-started from given hull weights, the Replanner along a moving scene, ``nfmp replan``."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from nfmp.cli import main
from nfmp.data import write_dataset
from nfmp.data.synthetic import make_dataset
from nfmp.errors import ConfigError
from nfmp.eval.figures import save_png
from nfmp.metrics import joint_error
from nfmp.replan import ReplanConfig, Replanner
from nfmp.tto import test_time_optimise as optimise_scenes


@pytest.fixture(scope="module")
def moving():
    """12 frames of the synthetic scene whose target moves 0.04 per frame (of a [0, 1] range) between grid points."""
    return make_dataset([(0.15 + 0.04 * k, 0.3 + 0.02 * k) for k in range(12)], prefix="frame")


def test_a_warm_start_gives_its_weights_back_and_stays_on_a_training_scene(trained_run, synthetic_train):
    model, config = trained_run.model, trained_run.config.tto
    scenes = synthetic_train.scene_list()[:3]
    mixture = np.full((3, len(synthetic_train)), 0.5 / (len(synthetic_train) - 1))
    mixture[np.arange(3), [4, 0, 8]] = 0.5
    still = optimise_scenes(model, scenes, dataclasses.replace(config, steps=1, lr=1e-12), start_weights=mixture)
    np.testing.assert_allclose(still.weights, mixture, atol=1e-6)  # softmax(log w) = w
    own = torch.eye(len(synthetic_train))[:3]  # each training scene starting exactly on its own demo
    stayed = optimise_scenes(model, scenes, dataclasses.replace(config, steps=10), start_weights=own)
    assert (stayed.weights.argmax(axis=1) == [0, 1, 2]).all() and (stayed.weights[np.arange(3), [0, 1, 2]] > 0.99).all()
    assert stayed.loss_history.shape == (10, 3)
    sampled = optimise_scenes(model, scenes, dataclasses.replace(config, steps=10), start_weights=own, error_samples=4096)
    np.testing.assert_array_equal(sampled.weights, stayed.weights)  # only the final error is estimated
    np.testing.assert_allclose(sampled.reconstruction_error, stayed.reconstruction_error, rtol=0.25)
    with pytest.raises(ConfigError, match="error_samples must be >= 0"):
        optimise_scenes(model, scenes, config, error_samples=-1)


@pytest.mark.parametrize(
    "weights, change, message",
    [
        (np.full((2, 9), 1 / 9), {}, r"shape \(1, 9\)"),
        (np.full((1, 9), np.nan), {}, "finite and non-negative"),
        (np.eye(9)[:1] * 2 - 1 / 9, {}, "finite and non-negative"),
        (np.eye(9)[:1] * 0.5, {}, "must sum to 1"),
        (np.eye(9)[:1], {"starts": 2}, "set tto.starts to 1"),
        (None, {}, "give start_weights too"),
    ],
)
def test_bad_warm_starts_are_refused(trained_run, synthetic_train, weights, change, message):
    config = dataclasses.replace(trained_run.config.tto, **change)
    with pytest.raises(ConfigError, match=message):
        optimise_scenes(trained_run.model, synthetic_train.scene_list()[:1], config, start_weights=weights, recheck=True)


def test_the_replanner_follows_a_moving_scene_as_well_as_cold_tto_and_faster(trained_run, moving):
    scenes, experts = moving.scene_list(), moving.trajectories(100)
    # 4 % of the range a frame, 6x the 2 mm of peg-in-hole: the cold lr keeps up (the default 0.03 measured 6.4 deg)
    planner = Replanner(trained_run, ReplanConfig(steps=5, pixels_per_scene=256, lr=0.1, recheck=True))
    cold = []
    for scene in scenes:
        planner.reset()
        cold.append(planner.plan(scene))
    planner.reset()
    warm = [planner.plan(scene) for scene in scenes]
    assert {f.start for f in cold} == {"cold"} and warm[0].start == "cold" and {f.start for f in warm[1:]} <= {"warm", "demo"}
    cold_error = np.degrees(joint_error(np.stack([f.trajectory for f in cold]), experts)).mean()
    warm_error = np.degrees(joint_error(np.stack([f.trajectory for f in warm]), experts)).mean()
    assert warm_error < 1.1 * cold_error + 0.05, (warm_error, cold_error)  # degrees; measured 2.87 against 3.81 (AMD EPYC)
    assert all(f.prediction.tto.loss_history.shape == (5, 1) for f in warm[1:]) and cold[0].prediction.tto.loss_history.shape == (120, 1)
    assert np.median([f.seconds for f in warm[1:]]) < np.median([f.seconds for f in cold])
    assert warm[3].prediction.trajectories.shape == (1, 100, 3) and warm[3].prediction.tto.weights.shape == (1, 9)


def test_with_the_blend_objective_every_frame_is_solved_exactly_on_one_basis(trained_run, moving):
    blend = dataclasses.replace(trained_run, config=trained_run.config.replace(tto=dataclasses.replace(trained_run.config.tto, objective="blend")))
    scenes = moving.scene_list()[:4]
    planner = Replanner(blend)
    warm = [planner.plan(scene) for scene in scenes]
    cold = optimise_scenes(blend.model, scenes, blend.config.tto)
    assert [f.start for f in warm] == ["cold", "warm", "warm", "warm"]
    assert np.array_equal(np.concatenate([f.prediction.tto.weights for f in warm]), cold.weights)  # warm or cold alike
    assert planner._basis is not None and planner._basis.shape[0] == len(blend.model.embeddings)


def test_after_a_jump_the_recheck_restarts_from_the_best_demo_and_bad_options_are_refused(trained_run, moving, synthetic_train):
    far = synthetic_train.scene_list()[8]  # the grid's far corner, (1, 1); the frames start at (0.15, 0.3)
    for recheck, start in ((True, "demo"), (False, "warm")):
        planner = Replanner(trained_run, ReplanConfig(recheck=recheck))
        planner.plan(moving.scene_list()[0])
        frame = planner.plan(far)
        assert frame.start == start and (frame.prediction.tto.weights.argmax() == 8) == recheck
    for bad in ({"steps": 0}, {"pixels_per_scene": 0}, {"lr": 0.0}, {"error_pixels": -1}):
        with pytest.raises(ConfigError, match="replan steps"):
            ReplanConfig(**bad)
    with pytest.raises(ConfigError, match="at least 2 time steps"):
        Replanner(trained_run, time_steps=1)


def test_replan_cli_on_a_dataset_and_on_images(trained_run_dir, moving, tmp_path, capsys):
    write_dataset(moving, tmp_path / "frames")
    assert main(["replan", str(trained_run_dir), "--frames", str(tmp_path / "frames"), "--out", str(tmp_path / "t.npy"), "--steps", "3"]) == 0
    out = capsys.readouterr().out
    assert "frame_000: cold" in out and "frame_011: " in out and "12 frames, 1 cold" in out
    assert "latency median" in out and "p95" in out and "joint error mean" in out
    assert np.load(tmp_path / "t.npy").shape == (12, 100, 3)
    (tmp_path / "images").mkdir()
    for k, scene in enumerate(moving.scene_list()[:3]):
        save_png(scene, tmp_path / "images" / f"{k:02d}.png")
    assert main(["replan", str(trained_run_dir), "--frames", str(tmp_path / "images"), "--out", str(tmp_path / "t.json")]) == 0
    out = capsys.readouterr().out
    assert "00.png: cold" in out and "02.png: " in out and "joint error" not in out
    written = json.loads((tmp_path / "t.json").read_text())
    assert np.array(written["trajectories"]).shape == (3, 100, 3) and [s["scene"] for s in written["scenes"]] == ["00.png", "01.png", "02.png"]


def test_replan_cli_refuses_missing_and_empty_folders(trained_run_dir, tmp_path, capsys):
    assert main(["replan", str(trained_run_dir), "--frames", str(tmp_path / "nowhere")]) == 2
    assert "no such folder of frames" in capsys.readouterr().err
    assert main(["replan", str(trained_run_dir), "--frames", str(tmp_path)]) == 2
    assert "neither a dataset folder" in capsys.readouterr().err
    assert main(["replan", str(trained_run_dir), "--frames", str(tmp_path), "--steps", "0"]) == 2
    assert "replan steps" in capsys.readouterr().err
