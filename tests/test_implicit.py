"""The implicit motion field (:mod:`nfmp.motions.implicit`): distance targets, extraction of several modes, training
on scenes with two right motions, and a run that round-trips."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from nfmp.cli import main
from nfmp.config import ModelConfig, with_overrides
from nfmp.data import Trajectory
from nfmp.data.synthetic import TWO_WAY_IMPLICIT, expert_motion, grid_dataset, make_dataset
from nfmp.errors import ConfigError, DatasetError
from nfmp.metrics import match_modes
from nfmp.motions import ImplicitMotion, ImplicitOptions, motion_modality
from nfmp.motions.implicit import distance_costs
from nfmp.predict import load_run, predict
from nfmp.scenes import scene_modality
from nfmp.train import train


def test_the_target_cost_is_zero_on_the_demos_and_the_clipped_distance_elsewhere():
    rng = np.random.default_rng(0)
    paths = [np.cumsum(rng.normal(0, 0.02, (50, 2)), axis=0), np.cumsum(rng.normal(0, 0.02, (80, 2)), axis=0) + 0.3]
    on = np.concatenate([np.concatenate([p, np.linspace(0, 1, len(p))[:, None]], 1) for p in paths])
    assert distance_costs(on, paths, time_scale=0.5, clip=1.0) == pytest.approx(0.0, abs=1e-12)
    queries = np.concatenate([rng.uniform(-0.5, 0.8, (200, 2)), rng.uniform(0, 1, (200, 1))], axis=1)
    lifted = [np.concatenate([p, 0.5 * np.linspace(0, 1, len(p))[:, None]], 1) for p in paths]
    brute = np.min(np.linalg.norm((queries * [1, 1, 0.5])[:, None] - np.concatenate(lifted)[None], axis=-1), axis=1)
    np.testing.assert_allclose(distance_costs(queries, paths, 0.5, clip=10.0), brute, rtol=0, atol=1e-12)
    clipped = distance_costs(queries, paths, 0.5, clip=0.1)
    np.testing.assert_allclose(clipped, np.minimum(brute, 0.1), rtol=0, atol=1e-12)
    assert (clipped == 0.1).any() and (clipped < 0.1).any()


class TwoValleys(ImplicitMotion):
    """An implicit modality whose cost is known: the distance to the nearer of two paths that leave the origin,
    bend to y = +0.4 or y = -0.4 at mid-time and come back to (1, 0)."""

    @staticmethod
    def valley(t: torch.Tensor, side: float) -> torch.Tensor:
        return torch.stack([t, side * 0.4 * torch.sin(torch.pi * t)], dim=-1)

    def cost(self, q, t, z, mask=None):
        return torch.minimum(*(torch.linalg.norm(q - self.valley(t, side), dim=-1) for side in (1.0, -1.0)))


def _two_valleys(**settings) -> TwoValleys:
    config = ModelConfig(motion=ImplicitOptions(**settings))
    modality = TwoValleys(2, 4, config)
    times = torch.linspace(0, 1, 50)
    bent = [torch.stack([times, side * 0.15 * torch.sin(torch.pi * times)], -1) for side in (1.0, -1.0)]
    modality.start_paths = torch.stack([*bent, bent[0] * 1.02, bent[1] * 0.98, bent[0] * 1.5])  # alike pairs per side
    modality.start_scene = torch.tensor([0, 0, 1, 1, 2])
    return modality


def test_extraction_finds_both_valleys_of_a_known_cost_from_two_starts():
    modality = _two_valleys(smoothness=0.0)
    (solutions,) = modality.decode(torch.zeros(1, 4), steps=60)
    assert len(solutions.trajectories) == 2 and solutions.costs.max() < 2e-3
    times = torch.linspace(0, 1, 60)
    found = sorted(solutions.trajectories, key=lambda path: path[30, 1])
    for path, side in zip(found, (-1.0, 1.0)):
        assert np.abs(path - TwoValleys.valley(times, side).numpy()).max() < 0.01


def test_extraction_holds_the_start_of_its_starting_trajectory_unless_told_otherwise():
    times = torch.linspace(0, 1, 40)
    user = torch.stack([times, 0.05 + 0.1 * torch.sin(torch.pi * times)], -1).numpy()[None]  # starts 5 cm off the valley
    (held,) = _two_valleys(smoothness=0.0).decode(torch.zeros(1, 4), steps=40, init=user)
    (moved,) = _two_valleys(smoothness=0.0, hold_start=False).decode(torch.zeros(1, 4), steps=40, init=user)
    assert np.array_equal(held.trajectories[0][0], user[0, 0].astype(np.float32).astype(np.float64))
    assert abs(moved.trajectories[0][0, 1]) < 0.01  # the start slid into the valley
    for path in (held.trajectories[0], moved.trajectories[0]):
        assert np.abs(path[5:] - TwoValleys.valley(times, 1.0).numpy()[5:]).max() < 0.01


def test_extraction_from_a_user_trajectory_follows_its_side_and_checks_its_shape():
    modality = _two_valleys(smoothness=0.0)
    times = torch.linspace(0, 1, 40)
    user = torch.stack([times, -0.05 * torch.sin(torch.pi * times)], -1).numpy()[None]
    (solutions,) = modality.decode(torch.zeros(1, 4), steps=40, init=user)
    assert len(solutions.trajectories) == 1 and solutions.trajectories[0][20, 1] < -0.35
    with pytest.raises(ConfigError, match=r"init must be .*\(1, 40, 2\)"):
        modality.decode(torch.zeros(1, 4), steps=40, init=user[:, :30])
    with pytest.raises(ConfigError, match="init must be finite"):
        modality.decode(torch.zeros(1, 4), steps=40, init=np.full_like(user, np.nan))


def test_the_default_starts_are_the_trajectories_of_the_most_alike_scenes_without_near_copies():
    """Scene 2's one trajectory (bent 1.5x as far) costs the least, but its scene misses a mode: scenes are scored by
    their worst trajectory, so scene 0 or 1 (one trajectory per side each) comes first."""
    times = torch.linspace(0, 1, 30)

    def starts(scenes: int) -> torch.Tensor:
        modality = _two_valleys(start_scenes=scenes)
        return modality.default_starts(torch.zeros(1, 4), times, modality.start_candidates(times))

    one, two = starts(1), starts(2)
    assert len(one) == 2 and one[0, 15, 1] * one[1, 15, 1] < 0  # one per side
    assert len(two) == 2  # the second scene's trajectories are near copies of the first's: skipped
    assert len(starts(3)) == 3


def test_implicit_settings_are_checked_and_overridable(small_config):
    config = with_overrides(small_config, ["model.motion.name=implicit", "model.motion.noise_scales=0.01,0.05"])
    assert config.model.motion.noise_scales == (0.01, 0.05) and motion_modality("implicit") is ImplicitMotion
    with pytest.raises(ConfigError, match="noise_scales"):
        with_overrides(small_config, ["model.motion.name=implicit", "model.motion.noise_scales=-1"])
    with pytest.raises(ConfigError, match="clip"):
        with_overrides(small_config, ["model.motion.name=implicit", "model.motion.clip=0"])


UNSEEN = [(0.3, 0.6), (0.7, 0.2)]


def train_two_way(run_dir, config, seed: int = 0):
    """The small implicit model on the two-way 3x3 grid (600 steps), trained with ``seed`` into ``run_dir``."""
    changes = ["model.motion.name=implicit", "train.steps=600", "model.motion.samples_per_scene=8000", f"train.seed={seed}", *TWO_WAY_IMPLICIT]
    train(grid_dataset(3, sides=(-1, 1)), with_overrides(config, changes), run_dir, show_progress=False)
    return load_run(run_dir)


def two_way_errors(run) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Over the :data:`UNSEEN` scenes: the mean per-step joint distance (rad) from each side's expert to the mode
    matched to it (:func:`nfmp.metrics.match_modes`), the same to the mode matched to the other side, and the
    number of modes found."""
    result = predict(run, make_dataset(UNSEEN, sides=(-1, 1)).scene_list())
    right, wrong, counts = [], [], []
    for solutions, (x, y) in zip(result.solutions, UNSEEN):
        counts.append(len(solutions.costs))
        steps = solutions.trajectories.shape[1]
        distances, assigned = match_modes(solutions.trajectories, np.stack([expert_motion(x, y, steps, side) for side in (-1, 1)]))
        if (assigned < 0).any():
            right.extend(distances.min(axis=1))
            wrong.extend(distances.min(axis=1))
            continue
        right.extend(distances[[0, 1], assigned])
        wrong.extend(distances[[0, 1], assigned[::-1]])
    return np.array(right), np.array(wrong), counts


@pytest.fixture(scope="module")
def two_way_dir(tmp_path_factory, small_config):
    run_dir = tmp_path_factory.mktemp("implicit") / "run"
    train_two_way(run_dir, small_config)
    return run_dir


@pytest.fixture(scope="module")
def two_way_run(two_way_dir):
    return load_run(two_way_dir)


def test_a_field_trained_on_two_way_scenes_returns_both_motions_of_an_unseen_scene(two_way_run):
    """Over seeds 0-2 and 1-2 threads (benchmarks/bench_test_spread.py --cases implicit): always two modes, the worst
    mean error of a side's expert to its matched mode 0.14-0.24 rad, the least to the other mode 0.57-0.63 rad (the
    two sides are 0.9-1.2 rad apart at mid-motion)."""
    right, wrong, counts = two_way_errors(two_way_run)
    assert counts == [2, 2]
    assert right.max() < 0.32 and wrong.min() > 0.45, (right, wrong)


def test_an_implicit_run_round_trips_with_its_start_paths(two_way_run, tmp_path):
    assert two_way_run.model.motion_field.start_paths.shape == (18, 100, 3)
    again = load_run(two_way_run.path)
    z = two_way_run.model.embeddings[:2]
    first, second = two_way_run.model.motion_field.decode(z, 50), again.model.motion_field.decode(z, 50)
    for a, b in zip(first, second):
        assert np.array_equal(a.trajectories, b.trajectories) and np.array_equal(a.costs, b.costs)


def test_predict_writes_every_mode_with_its_cost_where_asked(two_way_dir, tmp_path, capsys):
    scene = tmp_path / "scene.png"
    scene_modality("rgb").write(make_dataset([(0.4, 0.5)]).demos[0].scene, scene)
    base = ["predict", str(two_way_dir), "--scene", str(scene), "--steps", "30"]
    assert main([*base, "--out", str(tmp_path / "all.csv"), "--modes", "all"]) == 0
    assert "2 mode(s)" in capsys.readouterr().out
    rows = list(csv.DictReader((tmp_path / "all.csv").open()))
    assert [r["mode"] for r in rows[::30]] == ["0", "1"] and len(rows) == 60
    assert float(rows[0]["cost"]) <= float(rows[30]["cost"])
    assert main([*base, "--out", str(tmp_path / "all.json"), "--modes", "all"]) == 0
    content = json.loads((tmp_path / "all.json").read_text())
    modes = content["scenes"][0]["modes"]
    assert len(modes) == 2 and content["trajectories"][0] == modes[0]["trajectory"] and np.shape(modes[1]["trajectory"]) == (30, 3)
    assert main([*base, "--out", str(tmp_path / "best.csv")]) == 0
    assert "mode" not in (tmp_path / "best.csv").read_text().splitlines()[0]
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "all.npy"), "--modes", "all"]) == 2
    assert "all.npy" in capsys.readouterr().err and not (tmp_path / "all.npy").exists()


def test_a_scene_without_a_trajectory_or_with_trajectories_of_other_sizes_is_refused(tiny_config, tmp_path):
    config = with_overrides(tiny_config(), ["model.motion.name=implicit"])
    empty = grid_dataset(2, sides=(-1, 1))
    empty.demos[1].trajectories = []
    with pytest.raises(DatasetError, match="demo_001.*has no trajectory"):
        train(empty, config, tmp_path / "a", show_progress=False)
    mixed = grid_dataset(2, sides=(-1, 1))
    mixed.demos[2].trajectories[1] = Trajectory(mixed.demos[2].trajectories[1].values[:, :2])
    with pytest.raises(DatasetError, match="demo_002' trajectory 1.*2 columns but the dataset declares 3"):
        train(mixed, config, tmp_path / "b", show_progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_modes_are_matched_one_to_one_with_the_demonstrations():
    line = np.linspace(0, 1, 10)[:, None] * np.ones((1, 2))
    expected = np.stack([line, line + 1.0])
    modes = np.stack([line + 0.4, line + 0.1, line + 2.0])  # both demonstrations are nearest the second mode
    distances, assigned = match_modes(modes, expected)
    assert distances.shape == (2, 3) and distances[0, 1] == pytest.approx(0.1 * np.sqrt(2))
    assert assigned.tolist() == [1, 0]  # least total: 0.1 + 0.6 beats 0.4 + 0.9, and no mode serves both
    assert match_modes(modes[:1], expected)[1].tolist() in ([0, -1], [-1, 0])


def test_a_run_of_format_3_keeps_extracting_with_a_free_start(two_way_dir, tmp_path):
    """Runs written before ``hold_start`` existed moved the start too; they load with it off."""
    import shutil

    from nfmp.checkpoint import load_checkpoint, save_checkpoint

    folder = tmp_path / "v3"
    shutil.copytree(two_way_dir, folder)
    tensors, meta = load_checkpoint(folder / "model.safetensors")
    meta["run_version"] = 3
    model = meta["config"]["model"]  # back to the shape of format 3: every modality's section beside the names
    motion = model.pop("motion")
    model.update(scene_modality=model.pop("scene")["name"], motion_modality=motion.pop("name"), motion=model.pop("motion_field"), implicit=motion)
    del model["implicit"]["hold_start"]
    save_checkpoint(folder / "model.safetensors", tensors, meta)
    assert load_run(folder).model.motion_field.settings.hold_start is False
    assert load_run(two_way_dir).model.motion_field.settings.hold_start is True
