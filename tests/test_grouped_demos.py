"""Demonstrations grouped by scene: several trajectories for one scene load, train one embedding with an explicit
field (which learns their mean), and are scored against the nearest one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nfmp.config import with_overrides
from nfmp.data import Demonstration, DemonstrationSet, Trajectory, load_dataset, write_dataset
from nfmp.data.synthetic import expert_motion, grid_points, render_scene
from nfmp.errors import DatasetError
from nfmp.eval.evaluate import evaluate
from nfmp.metrics import joint_error
from nfmp.methods import METHODS, NFMPMethod

OFFSET = np.array([0.2, 0.0, 0.0])  # the second motion of every scene: the first one shifted on joint 1


def _grouped(grid: int = 2) -> DemonstrationSet:
    demos = []
    for i, (x, y) in enumerate(grid_points(grid)):
        motion = expert_motion(x, y, 20)
        demos.append(Demonstration(f"d{i}", render_scene(x, y, 16), [Trajectory(motion), Trajectory(motion + OFFSET)], {"x": x, "y": y}))
    return DemonstrationSet("two-ways", "rgb", ["joint_1", "joint_2", "joint_3"], "rad", demos, {"x": (0.0, 1.0), "y": (0.0, 1.0)})


def test_the_trajectories_list_round_trips_and_the_single_form_means_a_list_of_one(tmp_path):
    write_dataset(_grouped(), tmp_path / "data")
    manifest = json.loads((tmp_path / "data" / "manifest.json").read_text())
    assert manifest["demos"][0]["trajectories"] == ["d0/trajectory_0.csv", "d0/trajectory_1.csv"]
    loaded = load_dataset(tmp_path / "data")
    assert [len(d.trajectories) for d in loaded.demos] == [2, 2, 2, 2] and loaded.has_several_trajectories
    np.testing.assert_array_equal(loaded.demos[1].trajectories[1].values, _grouped().demos[1].trajectories[1].values)
    assert [g.shape for g in loaded.trajectory_groups(20)] == [(2, 20, 3)] * 4
    with pytest.raises(DatasetError, match="several trajectories"):
        loaded.trajectories(20)
    assert len(loaded.one_trajectory_per_demo()) == 8


@pytest.mark.parametrize(
    "entry, message",
    [
        ({"trajectory": "d0/trajectory_0.csv", "trajectories": ["d0/trajectory_1.csv"]}, "exactly one of"),
        ({"trajectories": []}, "non-empty list"),
        ({"trajectories": ["d0/missing.csv"]}, "does not exist"),
    ],
)
def test_bad_trajectory_lists_are_refused(tmp_path, entry, message):
    write_dataset(_grouped(), tmp_path / "data")
    path = tmp_path / "data" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["demos"][0].pop("trajectories")
    manifest["demos"][0].update(entry)
    path.write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=message):
        load_dataset(tmp_path / "data")


GROUPED_OPTIONS = ["train.trajectory_steps=20", "train.lr_networks=3e-3", "train.lr_embeddings=1e-2", "model.motion_field.hidden_width=32"]


def fit_grouped(folder, config, seed: int = 0) -> tuple[NFMPMethod, np.ndarray, np.ndarray]:
    """NFMP fitted on :func:`_grouped` with ``config`` (:data:`GROUPED_OPTIONS` applied): the method and, per scene,
    the joint error (rad) of its decoded motion to the mean of the scene's two trajectories and to the first one
    (also used by benchmarks/bench_test_spread.py)."""
    dataset = _grouped()
    method = NFMPMethod(with_overrides(config, GROUPED_OPTIONS))
    method.fit(dataset, folder, seed=seed, show_progress=False)
    groups = dataset.trajectory_groups(20)
    decoded = np.stack([s.best for s in method.run.model.motion_field.decode(method.run.model.embeddings, 20)])
    return method, joint_error(decoded, np.stack([g.mean(axis=0) for g in groups])), joint_error(decoded, np.stack([g[0] for g in groups]))


def test_an_explicit_field_learns_the_mean_of_a_scenes_trajectories_and_is_scored_on_the_nearest(tiny_config, tmp_path):
    method, to_mean, to_first = fit_grouped(tmp_path / "run", tiny_config(steps=500))
    assert method.run.model.embeddings.shape[0] == 4  # one embedding per scene, not per trajectory
    print("error to the mean", to_mean, "to the first", to_first)
    assert to_mean.max() < 0.04 and to_first.min() > 0.06  # pulled to their mean (0.1 rad from each); measured: at most 0.005 (BENCHMARKS.md)
    dataset = _grouped()
    groups = dataset.trajectory_groups(20)
    evaluation = evaluate(method, dataset)
    manual = np.minimum(*(joint_error(evaluation.trajectories, np.stack([g[k] for g in groups])) for k in (0, 1)))
    np.testing.assert_allclose(evaluation.joint_error, np.degrees(manual))


def test_baselines_take_every_trajectory_of_a_scene_as_a_demo(tmp_path):
    dataset = _grouped()
    nearest = METHODS["nearest"].from_preset("demo")
    nearest.fit(dataset, tmp_path / "nearest")
    assert nearest.dataset.demo_names[:2] == ["d0#0", "d0#1"]
    scores = evaluate(nearest, dataset)  # the nearest scene's first trajectory is one of the two demonstrated ones
    np.testing.assert_allclose(scores.joint_error, 0.0, atol=1e-9)
