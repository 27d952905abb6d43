"""The dataset format round-trips exactly and every kind of bad input is refused with a message naming the file; the
dataset summary a fitted model keeps round-trips through its JSON and refuses malformed data."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
from PIL import Image

from nfmp.data import DatasetSummary, Demonstration, DemonstrationSet, Trajectory, load_dataset, resample_trajectory, write_dataset
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import CheckpointError, DatasetError


def _assert_same(a: DemonstrationSet, b: DemonstrationSet):
    assert (a.task, a.scene_modality, a.joint_names, a.units) == (b.task, b.scene_modality, b.joint_names, b.units)
    assert a.task_parameter_bounds == b.task_parameter_bounds and a.metadata == b.metadata
    for x, y in zip(a.demos, b.demos, strict=True):
        assert x.name == y.name and x.task_parameters == y.task_parameters
        assert np.array_equal(x.scene, y.scene)
        assert len(x.trajectories) == len(y.trajectories)
        for p, q in zip(x.trajectories, y.trajectories):
            assert np.array_equal(p.values, q.values) and np.array_equal(p.times, q.times)


@pytest.mark.parametrize("fmt", ["csv", "npy"])
def test_write_then_read_round_trips_exactly(tmp_path, fmt):
    dataset = grid_dataset(3, size=16)
    first = dataset.demos[0].trajectories[0]
    first.values += np.random.default_rng(0).normal(size=first.values.shape) * 1e-7
    write_dataset(dataset, tmp_path / "data", trajectory_format=fmt)
    _assert_same(dataset, load_dataset(tmp_path / "data"))


def test_uneven_times_and_any_length_are_resampled(tmp_path):
    stamps = np.array([0.0, 0.5, 2.0, 4.0])  # seconds, uneven
    values = np.stack([stamps, -stamps], axis=1)
    demo = Demonstration("a", np.zeros((4, 4, 3), np.uint8), [Trajectory(values, stamps / 4.0)])
    dataset = DemonstrationSet("t", "rgb", ["p", "q"], "rad", [demo])
    write_dataset(dataset, tmp_path / "d")
    loaded = load_dataset(tmp_path / "d")
    _assert_same(dataset, loaded)
    resampled = loaded.trajectories(5)
    np.testing.assert_allclose(resampled[0, :, 0], [0.0, 1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(resampled[0, :, 1], [0.0, -1.0, -2.0, -3.0, -4.0])


def test_csv_time_column_in_any_unit_is_normalised(tmp_path):
    dataset = grid_dataset(3, size=8)
    root = tmp_path / "d"
    write_dataset(dataset, root)
    path = root / "demo_000" / "trajectory.csv"
    path.write_text("t,joint_1,joint_2,joint_3\n10,0,0,0\n12,1,2,3\n14,2,4,6\n")
    loaded = load_dataset(root)
    np.testing.assert_array_equal(loaded.demos[0].trajectories[0].times, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(loaded.trajectories(5)[0, :, 2], [0, 1.5, 3, 4.5, 6])


def test_resample_identity_on_the_same_grid():
    values = np.random.default_rng(0).normal(size=(100, 3))
    assert np.array_equal(resample_trajectory(np.linspace(0, 1, 100), values, 100), values)


@pytest.fixture
def written(tmp_path):
    root = tmp_path / "data"
    write_dataset(grid_dataset(3, size=8), root)
    return root


def _manifest(root):
    return json.loads((root / "manifest.json").read_text())


def _rewrite_manifest(root, change):
    manifest = _manifest(root)
    change(manifest)
    (root / "manifest.json").write_text(json.dumps(manifest))


def _expect(root, *fragments):
    with pytest.raises(DatasetError) as info:
        load_dataset(root)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_missing_folder(tmp_path):
    _expect(tmp_path / "nowhere", "nowhere", "does not exist")


def test_missing_manifest(written):
    (written / "manifest.json").unlink()
    _expect(written, "manifest.json", "missing")


def test_manifest_not_json(written):
    (written / "manifest.json").write_text("{not json")
    _expect(written, "manifest.json", "not valid JSON")


def test_manifest_missing_key(written):
    _rewrite_manifest(written, lambda m: m.pop("joint_names"))
    _expect(written, "joint_names")


def test_unknown_modality(written):
    _rewrite_manifest(written, lambda m: m.update(scene_modality="lidar"))
    _expect(written, "lidar")


def test_missing_scene_file(written):
    (written / "demo_004" / "scene.png").unlink()
    _expect(written, "demo_004/scene.png", "does not exist")


def test_unreadable_image(written):
    (written / "demo_002" / "scene.png").write_bytes(b"\x89PNG garbage")
    _expect(written, "demo_002/scene.png", "unreadable image")


def test_scene_of_another_size(written):
    Image.fromarray(np.zeros((9, 8, 3), np.uint8)).save(written / "demo_003" / "scene.png")
    _expect(written, "demo_003", "[9, 8, 3]", "must match")


def test_missing_trajectory(written):
    (written / "demo_001" / "trajectory.csv").unlink()
    _expect(written, "demo_001/trajectory.csv", "does not exist")


def test_nan_in_trajectory(written):
    path = written / "demo_005" / "trajectory.csv"
    lines = path.read_text().splitlines()
    lines[3] = "0.0202,nan,0.1,0.2"
    path.write_text("\n".join(lines) + "\n")
    _expect(written, "demo_005/trajectory.csv", "NaN", "row(s) [3]")


def test_mismatched_joint_count(written):
    _rewrite_manifest(written, lambda m: m.update(joint_names=["a", "b"]))
    _expect(written, "trajectory.csv", "do not match the manifest's joint_names ['a', 'b']", "missing ['a', 'b']")


def test_ragged_csv_row(written):
    path = written / "demo_000" / "trajectory.csv"
    lines = path.read_text().splitlines()
    lines[2] = "0.01,0.2"
    path.write_text("\n".join(lines) + "\n")
    _expect(written, "demo_000/trajectory.csv", "line 3")


def test_non_increasing_time(written):
    path = written / "demo_000" / "trajectory.csv"
    path.write_text("t,joint_1,joint_2,joint_3\n0,0,0,0\n0,1,1,1\n")
    _expect(written, "demo_000/trajectory.csv", "strictly increasing")


def test_wrong_npy_shape_and_pickled_npy(written):
    target = written / "demo_000" / "trajectory.npy"
    np.save(target, np.zeros((5, 3, 2)))
    _rewrite_manifest(written, lambda m: m["demos"][0].update(trajectory="demo_000/trajectory.npy"))
    _expect(written, "trajectory.npy", "2-D")
    np.save(target, np.array([{"evil": 1}], dtype=object), allow_pickle=True)
    _expect(written, "trajectory.npy", "not a readable .npy")


def test_path_outside_dataset_is_refused(written, tmp_path):
    shutil.copy(written / "demo_000" / "scene.png", tmp_path / "outside.png")
    _rewrite_manifest(written, lambda m: m["demos"][0].update(scene="../outside.png"))
    _expect(written, "outside the dataset folder")


def test_task_parameters_must_match_declared_names(written):
    _rewrite_manifest(written, lambda m: m["demos"][1].update(task_parameters={"x": 0.5}))
    _expect(written, "demo_001", "task parameters")


def test_duplicate_demo_names(written):
    _rewrite_manifest(written, lambda m: m["demos"][1].update(name="demo_000"))
    _expect(written, "duplicate demo names")


def test_the_dataset_summary_round_trips_through_the_json_a_run_stores():
    dataset = grid_dataset(2, size=8)
    summary = DatasetSummary.of(dataset, 16)
    stored = json.loads(json.dumps(summary.to_dict()))
    assert list(stored) == ["task", "scene_modality", "joint_names", "units", "scene_signature", "demo_names", "trajectory_steps", "task_parameter_bounds"]
    assert stored["scene_signature"] == [8, 8, 3] and stored["task_parameter_bounds"] == {"x": [0.0, 1.0], "y": [0.0, 1.0]}
    assert DatasetSummary.from_dict(stored, "run") == summary and summary.task_parameter_names == ["x", "y"]
    limited = DatasetSummary.of(dataclasses.replace(dataset, joint_limits={j: (-3.0, 3.0) for j in dataset.joint_names}, max_joint_step=0.1), 16)
    assert list(limited.to_dict())[-2:] == ["joint_limits", "max_joint_step"]
    assert DatasetSummary.from_dict(json.loads(json.dumps(limited.to_dict())), "run") == limited


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.pop("units"), r"lacks \['units'\]"),
        (lambda d: d.update(colour="red"), r"unknown entries \['colour'\]"),
        (lambda d: d.update(trajectory_steps="16"), "malformed entries: trajectory_steps"),
        (lambda d: d.update(joint_names=["a", 2]), "malformed entries: joint_names"),
        (lambda d: d.update(task_parameter_bounds={"x": [0.0]}), "malformed entries: task_parameter_bounds"),
        (lambda d: d.update(max_joint_step=True), "malformed entries: max_joint_step"),
    ],
)
def test_a_malformed_dataset_summary_is_refused_naming_the_entry(change, message):
    stored = DatasetSummary.of(grid_dataset(2, size=8), 16).to_dict()
    change(stored)
    with pytest.raises(CheckpointError, match=message):
        DatasetSummary.from_dict(stored, "run")
    with pytest.raises(CheckpointError, match="must be an object, got list"):
        DatasetSummary.from_dict([], "run")
