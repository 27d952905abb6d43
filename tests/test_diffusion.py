"""The diffusion baselines: the training recipe on toy tasks whose answer is known (more demos lower the held-out
error; a two-mode dataset gives both modes), mode grouping, the methods' exact save/load round trips and their
refusals. Limits: see each test."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest
import torch
from torch import nn

from nfmp.data.synthetic import grid_dataset, surface_dataset
from nfmp.errors import CheckpointError, ConfigError, DatasetError
from nfmp.methods import DIFFUSION_PRESETS, DiffusionPolicy, DiffusionPolicy3D, NearestDemo, load_method
from nfmp.methods.diffusion.network import DiffusionPolicyNetwork
from nfmp.methods.diffusion.schedule import group_modes, sample
from nfmp.methods.diffusion.training import TrainingData, train

HORIZON = 16
TIMES = np.linspace(0.0, 1.0, HORIZON)
# The toy recipe: the presets' optimiser, schedule, EMA, noise and sampler, on a small U-Net and a short horizon.
TOY = dataclasses.replace(
    DIFFUSION_PRESETS["demo"], unet_width=16, step_embedding=16, trajectory_steps=HORIZON, steps=600, batch_size=32, lr=1e-3, warmup_steps=50
)
# A method config that trains in seconds: for round trips and refusals, not accuracy.
TINY = dataclasses.replace(
    DIFFUSION_PRESETS["demo"], image_size=72, crop_size=64, resnet_width=16, keypoints=4, scene_features=8, unet_width=8,
    step_embedding=8, steps=4, batch_size=4, validate_every=2, points=32, sampling_steps=3,
)  # fmt: skip


def bump(scale: np.ndarray, side: float = 1.0) -> np.ndarray:
    """Toy trajectories ``(N, HORIZON)``: a bump of height ``side * (0.3 + 0.6 * scale)``."""
    return side * (0.3 + 0.6 * scale)[:, None] * np.sin(np.pi * TIMES)[None]


def wave(scale: np.ndarray) -> np.ndarray:
    """Toy trajectories ``(N, HORIZON)`` that depend non-linearly on the conditioning ``scale (N,)``."""
    return 0.9 * np.sin(np.pi * TIMES[None] * (0.5 + scale[:, None]))


def fit_toy(conditions: np.ndarray, trajectories: np.ndarray, seed: int = 0) -> DiffusionPolicyNetwork:
    """The recipe on 1-D trajectories ``(N, HORIZON)`` conditioned on a scalar each (the 'scene' is the number)."""
    data = TrainingData(
        torch.from_numpy(trajectories[..., None]).float(), torch.zeros(len(trajectories), 1), torch.from_numpy(conditions[:, None]).float(),
        lambda scenes, generator: scenes,
    )  # fmt: skip
    return train(lambda: DiffusionPolicyNetwork(nn.Identity(), 1, 1, TOY), data, TOY, seed, "toy", False, lambda step, average: None)


def draw(network: DiffusionPolicyNetwork, conditions: np.ndarray, count: int) -> np.ndarray:
    """``count`` samples per condition: ``(M, count, HORIZON)``."""
    cond = network.condition(torch.from_numpy(conditions[:, None]).float(), torch.zeros(len(conditions), 1)).repeat_interleave(count, 0)
    return sample(network, cond, HORIZON, 1, TOY, torch.Generator().manual_seed(0)).view(len(conditions), count, HORIZON).numpy()


HELD_OUT = np.linspace(0.05, 0.95, 7)
RECIPE_LIMITS = {"ratio": 0.75, "error": 0.12, "nearest": 0.15, "median": 0.4}
"""Limits of the recipe tests, to be checked against their spread (benchmarks/bench_test_spread.py --cases
diffusion-count diffusion-modes)."""


def demo_count_errors(seed: int = 0) -> tuple[float, float]:
    """The recipe fitted with ``seed`` on 2 and on 9 demos of :func:`wave`: the ratio of their mean absolute errors on
    the held-out conditions (9 / 2) and the 9-demo error."""
    errors = {}
    for count in (2, 9):
        conditions = np.linspace(0.0, 1.0, count)
        errors[count] = np.abs(draw(fit_toy(conditions, wave(conditions), seed), HELD_OUT, 1)[:, 0] - wave(HELD_OUT)).mean()
    return float(errors[9] / errors[2]), float(errors[9])


def two_mode_errors(seed: int = 0) -> tuple[float, float]:
    """The recipe fitted with ``seed`` on an upward and a downward :func:`bump` per condition, 16 samples at each
    held-out condition: the worst (over conditions and the two experts) distance of an expert's nearest sample, and
    the worst median distance of a sample to its nearest expert (mean absolute)."""
    conditions = np.linspace(0.0, 1.0, 5)
    network = fit_toy(np.concatenate([conditions, conditions]), np.concatenate([bump(conditions), bump(conditions, -1.0)]), seed)
    nearest, median = [], []
    for condition, samples in zip(HELD_OUT, draw(network, HELD_OUT, 16)):
        experts = np.concatenate([bump(np.array([condition])), bump(np.array([condition]), -1.0)])
        distances = np.abs(samples[:, None] - experts[None]).mean(axis=-1)  # (samples, experts)
        nearest.append(distances.min(axis=0).max())
        median.append(np.median(distances.min(axis=1)))
    return float(max(nearest)), float(max(median))


def test_recipe_more_demos_lower_the_held_out_error():
    """Diffusion Policy's trend: more demos help, on 7 held-out conditions (trajectories of amplitude 0.9). The
    limits sit outside the spread over seeds 0-4 and 1-2 threads (BENCHMARKS.md, "Test limits")."""
    ratio, error = demo_count_errors()
    assert ratio < RECIPE_LIMITS["ratio"]
    assert error < RECIPE_LIMITS["error"]


def test_recipe_gives_both_modes_of_a_two_mode_dataset():
    """Every held-out condition of a dataset with an upward and a downward bump per condition gets both (bump heights
    0.3-0.9: the experts are 0.4-1.1 apart, their average 0.2-0.55 from each): each expert has a sample near it and
    the median sample is near one expert. Limits from the spread over seeds 0-4 and 1-2 threads."""
    nearest, median = two_mode_errors()
    assert nearest < RECIPE_LIMITS["nearest"]
    assert median < RECIPE_LIMITS["median"]


def test_group_modes_joins_near_samples_and_orders_by_share():
    up, down = np.ones((3, 5, 2)), -np.ones((2, 5, 2))
    samples = np.concatenate([down[:1], up, down[1:]]) + 0.01 * np.arange(5)[:, None, None]
    members, shares = group_modes(samples, 0.5)
    assert [m.tolist() for m in members] == [[1, 2, 3], [0, 4]]
    np.testing.assert_allclose(shares, [0.6, 0.4])
    assert len(group_modes(samples, 1e-6)[0]) == 5


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """``diffusion-policy`` on the 64 px synthetic grid and ``diffusion-policy-3d`` on its surface variant, a few
    steps each: ``{name: (method, run_dir, train_set)}``."""
    runs = {}
    for method, data in ((DiffusionPolicy(TINY), grid_dataset(3, size=64)), (DiffusionPolicy3D(TINY), surface_dataset([(0.2, 0.3), (0.8, 0.6)]))):
        run_dir = tmp_path_factory.mktemp(method.name) / "run"
        method.fit(data, run_dir, show_progress=False)
        runs[method.name] = (method, run_dir, data)
    return runs


@pytest.mark.parametrize("name", ["diffusion-policy", "diffusion-policy-3d"])
def test_save_load_round_trip_is_exact(fitted, name):
    method, run_dir, data = fitted[name]
    loaded = load_method(run_dir)
    assert type(loaded) is type(method)
    first = method.predict(data.scene_list(), None, 100)
    again = loaded.predict(data.scene_list(), None, 100)
    assert first.trajectories.shape == (len(data), 100, data.num_joints)
    np.testing.assert_array_equal(first.trajectories, again.trajectories)
    assert loaded.training["steps"] == TINY.steps and [step for step, _ in loaded.training["history"]] == [2, 4]


def test_samples_give_modes_with_costs_and_any_resolution(fitted):
    method, run_dir, data = fitted["diffusion-policy"]
    loaded = load_method(run_dir)
    loaded.configure_inference(["samples=5", "mode_distance=1e-6"])
    prediction = loaded.predict(data.scene_list()[:2], None, 37)
    assert prediction.trajectories.shape == (2, 37, 3)
    for solution, best in zip(prediction.solutions, prediction.trajectories):
        assert len(solution.costs) == 5 and np.all(np.diff(solution.costs) >= 0)
        np.testing.assert_array_equal(solution.trajectories[0], best)


@pytest.mark.parametrize("name", ["diffusion-policy", "diffusion-policy-3d"])
def test_a_scene_gets_the_same_samples_alone_or_anywhere_among_others(fitted, name):
    method, run_dir, data = fitted[name]
    scenes = data.scene_list()
    together = method.predict(scenes, None, 50).trajectories
    for index in (0, len(scenes) - 1):
        np.testing.assert_array_equal(method.predict([scenes[index]], None, 50).trajectories[0], together[index])
    np.testing.assert_array_equal(method.predict(scenes[::-1], None, 50).trajectories[::-1], together)
    # the run's seed is part of the noise's seed: a benchmark's seeds do not all draw the same noise
    reseeded = load_method(run_dir)
    reseeded.training["seed"] += 1
    assert not np.array_equal(reseeded.predict(scenes, None, 50).trajectories, together)


def test_a_constant_column_is_predicted_as_its_constant(tmp_path):
    data = grid_dataset(3, size=64)
    for demo in data.demos:
        demo.trajectories[0].values[:, 2] = 0.25
    method = DiffusionPolicy(TINY)
    method.fit(data, tmp_path / "run", show_progress=False)
    assert method.varying.tolist() == [True, True, False]
    np.testing.assert_array_equal(method.predict(data.scene_list(), None, 100).trajectories[..., 2], 0.25)


def test_refusals_are_clear_errors(fitted, tmp_path):
    method, run_dir, data = fitted["diffusion-policy"]
    surface = surface_dataset([(0.2, 0.3), (0.8, 0.6)])
    with pytest.raises(DatasetError, match="diffusion-policy reads rgb scenes, not 'sdf'"):
        DiffusionPolicy(TINY).fit(surface, tmp_path / "a", show_progress=False)
    with pytest.raises(DatasetError, match="diffusion-policy-3d reads sdf scenes, not 'rgb'"):
        DiffusionPolicy3D(TINY).fit(data, tmp_path / "b", show_progress=False)
    with pytest.raises(ConfigError, match="sampling_steps must be in 1..train_timesteps"):
        DiffusionPolicy(dataclasses.replace(TINY, sampling_steps=0))
    with pytest.raises(ConfigError, match="sampling_steps must be in 1..train_timesteps"):
        load_method(run_dir).configure_inference(["sampling_steps=0"])
    with pytest.raises(ConfigError, match="can change only .* not 'steps'"):
        load_method(run_dir).configure_inference(["steps=5"])
    with pytest.raises(ConfigError, match="crop_size must be >= 64"):
        DiffusionPolicy(dataclasses.replace(TINY, image_size=48, crop_size=48))
    with pytest.raises(ConfigError, match="trajectory_steps must be a multiple of 4"):
        DiffusionPolicy(dataclasses.replace(TINY, trajectory_steps=50))
    with pytest.raises(DatasetError, match="scenes"):
        method.predict([np.zeros((32, 32, 3), np.uint8)], None, 100)
    with pytest.raises(ConfigError, match="steps must be >= 2"):
        method.predict(data.scene_list(), None, 1)
    nearest = tmp_path / "nearest"
    NearestDemo().fit(data, nearest, show_progress=False)
    with pytest.raises(CheckpointError, match="holds a 'nearest' model, not a 'diffusion-policy' one"):
        DiffusionPolicy.load(nearest)


def test_a_damaged_normalisation_is_refused(fitted, tmp_path):
    from nfmp.runs import read_run, write_run

    _, run_dir, _ = fitted["diffusion-policy"]
    _, tensors, meta = read_run(run_dir)
    write_run(tmp_path / "run", {**tensors, "varying": tensors["varying"].float()}, meta)
    with pytest.raises(CheckpointError, match="'varying'"):
        load_method(tmp_path / "run")


def test_without_diffusers_training_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "diffusers", None)
    with pytest.raises(ConfigError, match=r"pip install 'nfmp\[diffusion\]'"):
        DiffusionPolicy(TINY).fit(grid_dataset(3, size=64), tmp_path / "run", show_progress=False)


def test_the_benchmark_budgets_them_and_runs_each_where_it_reads_the_scenes():
    from nfmp.eval.benchmark import BENCHMARK_PRESETS, BenchmarkConfig, methods_for

    quick = dataclasses.replace(BENCHMARK_PRESETS["quick"], methods=("nearest", "diffusion-policy", "diffusion-policy-3d"))
    assert quick.method("diffusion-policy").config.steps == 2000
    assert BenchmarkConfig(methods=("diffusion-policy",)).method("diffusion-policy").config.steps == DIFFUSION_PRESETS["demo"].steps
    longer = dataclasses.replace(quick, diffusion_overrides=("steps=7", "batch_size=4"))
    assert (longer.method("diffusion-policy").config.steps, longer.method("diffusion-policy-3d").config.batch_size) == (7, 4)
    with pytest.raises(ConfigError, match="steps and batch_size must be >= 1"):
        dataclasses.replace(quick, diffusion_overrides=("steps=0",)).validate()
    assert methods_for(quick, {"train": grid_dataset(2)}) == ["nearest", "diffusion-policy"]
    assert methods_for(quick, {"train": surface_dataset([(0.5, 0.5)])}) == ["nearest", "diffusion-policy-3d"]


def test_the_multi_valued_table_names_a_sampling_method():
    from nfmp.eval.multi_valued import METRICS, format_modes_table
    from nfmp.eval.statistics import seed_statistics

    scores = {"seed_0": {metric: 0.5 for metric in METRICS}}
    results = {name: {"test": scores, "test_distractors": scores} for name in ("diffusion-policy", "nearest")}
    report = {"datasets": {"test": 12}, "seeds": 1, "machine": "here", "results": results, "summary": seed_statistics(results, METRICS)}
    table = format_modes_table(report, "NFMP")
    assert "| Diffusion Policy, 16 samples | test | 50 | 50 | 50 | 0.5 |" in table
    assert "Diffusion Policy: trained on the same 18 demonstrations, 16 motions drawn per scene" in table
