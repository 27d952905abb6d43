"""Bad input is refused with a message that names the file or option, exit code 2 and no traceback (issue 12,
first part: damaged and non-finite weights, CSV columns by name, output and option checks)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import torch

from nfmp.checkpoint import load_checkpoint, save_checkpoint
from nfmp.cli import main
from nfmp.data import load_dataset, write_dataset
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import CheckpointError, ConfigError, DatasetError, UnsafeOutputError
from nfmp.predict import load_run, predict
from nfmp.predictions import write_predictions


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    write_dataset(grid_dataset(2, size=16, steps=20), root / "train")
    assert main(["train", str(root / "train"), "--out", str(root / "run"), "--steps", "2", "--quiet", "--set", "train.pixels_per_scene=16", "--set", "tto.steps=2"]) == 0
    return root


def _scene(folders) -> str:
    return str(folders / "train" / "demo_000" / "scene.png")


def test_a_damaged_model_is_refused_not_turned_into_nan(folders, tmp_path, capsys):
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    data = bytearray((folders / "run" / "model.safetensors").read_bytes())
    start = 8 + struct.unpack("<Q", bytes(data[:8]))[0]  # tensors begin after the JSON header
    middle = (start + len(data)) // 2
    data[middle : middle + 4000] = b"\xff" * min(4000, len(data) - middle)
    (damaged / "model.safetensors").write_bytes(bytes(data))
    out = tmp_path / "p.csv"
    assert main(["predict", str(damaged), "--scene", _scene(folders), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "model.safetensors" in err and "damaged" in err and "Traceback" not in err
    assert not out.exists()


def test_non_finite_weights_are_refused_with_the_tensor_named(folders, tmp_path):
    tensors, meta = load_checkpoint(folders / "run" / "model.safetensors")
    tensors["model.embeddings"] = torch.full_like(tensors["model.embeddings"], float("nan"))
    save_checkpoint(tmp_path / "model.safetensors", tensors, meta)  # a valid digest of NaN weights
    with pytest.raises(CheckpointError, match="'model.embeddings' has NaN or infinite values"):
        load_run(tmp_path / "model.safetensors")


def test_non_finite_trajectories_are_never_written(tmp_path):
    trajectories = np.zeros((2, 5, 3))
    trajectories[1, 2, 0] = np.nan
    for suffix in (".csv", ".json", ".npy"):
        with pytest.raises(UnsafeOutputError, match="scene_b"):
            write_predictions(tmp_path / f"p{suffix}", trajectories, np.linspace(0, 1, 5), ["scene_a", "scene_b"], ["a", "b", "c"], "rad")
    assert list(tmp_path.iterdir()) == []


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in rows) + "\n")


def test_csv_columns_are_matched_by_name(tmp_path):
    dataset = grid_dataset(2, size=8, steps=5)
    write_dataset(dataset, tmp_path / "d")
    values = dataset.demos[0].trajectories[0].values
    times = np.linspace(0.0, 1.0, 5)
    _csv(tmp_path / "d" / "demo_000" / "trajectory.csv", ["time", "joint_3", "joint_1", "joint_2"], np.column_stack([times, values[:, [2, 0, 1]]]))
    np.testing.assert_array_equal(load_dataset(tmp_path / "d").demos[0].trajectories[0].values, values)
    path = tmp_path / "d" / "demo_001" / "trajectory.csv"
    path.write_text("\ufeff" + path.read_text())  # a spreadsheet's byte-order mark
    np.testing.assert_array_equal(load_dataset(tmp_path / "d").demos[1].trajectories[0].values, dataset.demos[1].trajectories[0].values)
    _csv(path, ["t", "joint_1", "joint_2", "elbow"], np.column_stack([times, values]))
    with pytest.raises(DatasetError, match=r"demo_001/trajectory.csv: .*missing \['joint_3'\], unexpected \['elbow'\]"):
        load_dataset(tmp_path / "d")


def test_option_and_output_checks_come_before_any_work(folders, tmp_path, capsys):
    out = tmp_path / "p.csv"
    for steps in ("0", "1"):
        assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(out), "--steps", steps]) == 2
        assert f"--steps must be at least 2, got {steps}" in capsys.readouterr().err
    assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(out), "--set", "tto.starts=9"]) == 2
    assert "tto.starts is 9 but the model has only 4 training scenes" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["train", str(folders / "train"), "--out", str(tmp_path / "file"), "--steps", "1", "--quiet"]) == 2
    assert "file: exists and is not a folder" in capsys.readouterr().err
    assert main(["train", str(folders / "train"), "--out", str(tmp_path / "file"), "--method", "nearest", "--quiet"]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert not out.exists()


def test_a_test_set_of_other_joints_and_float_images_are_refused(folders, tmp_path, capsys):
    other = grid_dataset(2, size=16, steps=20)
    other.joint_names = ["a", "b", "c"]
    write_dataset(other, tmp_path / "other")
    assert main(["evaluate", str(folders / "run"), "--data", str(tmp_path / "other")]) == 2
    assert "differ from the training joints" in capsys.readouterr().err
    with pytest.raises(DatasetError, match="uint8"):
        predict(load_run(folders / "run"), np.zeros((1, 16, 16, 3), np.float32))
    with pytest.raises(ConfigError, match="at least 2 time steps"):
        predict(load_run(folders / "run"), grid_dataset(2, size=16).scene_list(), steps=1)


def test_writing_a_dataset_never_leaves_a_mix(tmp_path, monkeypatch):
    import nfmp.data.folder as folder

    write_dataset(grid_dataset(3, size=8, steps=5), tmp_path / "d")
    with pytest.raises(DatasetError, match="already exists and is not an empty folder"):
        write_dataset(grid_dataset(2, size=8, steps=5), tmp_path / "d")
    before = load_dataset(tmp_path / "d")

    calls = []

    def killed(*args):  # the writer dies on the third trajectory
        calls.append(args)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return original(*args)

    original = folder._write_trajectory
    monkeypatch.setattr(folder, "_write_trajectory", killed)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(grid_dataset(2, size=8, steps=5), tmp_path / "d", overwrite=True)
    monkeypatch.undo()
    after = load_dataset(tmp_path / "d")  # the old dataset, whole
    assert [d.name for d in after.demos] == [d.name for d in before.demos] and len(after) == 9
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]  # no partial folder left
    write_dataset(grid_dataset(2, size=8, steps=5), tmp_path / "d", overwrite=True)
    assert len(load_dataset(tmp_path / "d")) == 4 and not (tmp_path / "d" / "demo_008").exists()  # no stale demos


def test_motion_limits_name_the_scene_the_joint_and_scale_with_resolution():
    from nfmp.safety import MotionLimits

    limits = MotionLimits({"a": (-1.0, 1.0), "b": (-1.0, 1.0)}, max_joint_step=0.05)
    slow = np.stack([np.linspace(0, 0.9, 100), np.zeros(100)], axis=1)  # 0.009 per step of 100 rows
    assert limits.violations(slow[None], ["a", "b"], ["s"]) == []
    fine = np.stack([np.linspace(0, 0.9, 1000), np.zeros(1000)], axis=1)
    assert limits.violations(fine[None], ["a", "b"], ["s"]) == []  # the same motion at another resolution
    outside = slow.copy()
    outside[50, 1] = 1.5
    jump = slow.copy()
    jump[60:, 0] += 0.08
    found = limits.violations(np.stack([outside, jump]), ["a", "b"], ["s0", "s1"])
    assert any(f.startswith("s0: b reaches") and "outside its limits" in f for f in found)
    assert any(f.startswith("s1: a moves") and "max_joint_step" in f for f in found)
    with pytest.raises(UnsafeOutputError, match="--force"):
        limits.enforce(outside[None], ["a", "b"], ["s0"], force=False)
    assert limits.enforce(outside[None], ["a", "b"], ["s0"], force=True)


def _limited(joint_limits, max_step=None):
    dataset = grid_dataset(2, size=16, steps=20)
    dataset.joint_limits, dataset.max_joint_step = joint_limits, max_step
    return dataset


def test_declared_limits_round_trip_and_must_hold_for_the_demos(tmp_path):
    loose = {name: (-3.0, 3.0) for name in ("joint_1", "joint_2", "joint_3")}
    write_dataset(_limited(loose, 0.5), tmp_path / "d")
    loaded = load_dataset(tmp_path / "d")
    assert loaded.joint_limits == loose and loaded.max_joint_step == 0.5
    with pytest.raises(DatasetError, match="joint_limits names"):
        write_dataset(_limited({"joint_1": (-3.0, 3.0)}), tmp_path / "e")
    with pytest.raises(DatasetError, match="demo 'demo_000': joint_2 reaches"):
        write_dataset(_limited(loose | {"joint_2": (0.0, 3.0)}), tmp_path / "e")
    with pytest.raises(DatasetError, match="max_joint_step"):
        write_dataset(_limited(loose, 0.001), tmp_path / "e")


def test_predict_refuses_trajectories_outside_the_limits_unless_forced(tmp_path, capsys):
    limits = {name: (-3.0, 3.0) for name in ("joint_1", "joint_2", "joint_3")}
    write_dataset(_limited(limits), tmp_path / "train")
    manifest = json.loads((tmp_path / "train" / "manifest.json").read_text())
    assert main(["train", str(tmp_path / "train"), "--out", str(tmp_path / "run"), "--method", "nearest", "--quiet"]) == 0
    # the run remembers the limits; tighten them as a robot with a narrower workspace would
    from nfmp.checkpoint import load_checkpoint as read

    tensors, meta = read(tmp_path / "run" / "model.safetensors")
    assert meta["dataset"]["joint_limits"]["joint_1"] == [-3.0, 3.0]
    meta["dataset"]["joint_limits"]["joint_1"] = [-3.0, 0.0]
    save_checkpoint(tmp_path / "run" / "model.safetensors", tensors, meta)
    scene, out = str(tmp_path / "train" / manifest["demos"][3]["scene"]), tmp_path / "p.csv"
    assert main(["predict", str(tmp_path / "run"), "--scene", scene, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "joint_1 reaches" in err and "nothing written" in err and not out.exists()
    assert main(["predict", str(tmp_path / "run"), "--scene", scene, "--out", str(out), "--force"]) == 0
    assert "warning (--force)" in capsys.readouterr().err and out.exists()


def test_an_unwritable_output_is_an_error_message_not_a_traceback(folders, tmp_path, capsys):
    (tmp_path / "a_file").write_text("")  # a path under a file cannot be created, even by root
    assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(tmp_path / "a_file" / "p.csv")]) == 2
    err = capsys.readouterr().err
    assert "a_file" in err and "Traceback" not in err


def test_the_npy_sidecar_never_replaces_another_file(folders, tmp_path, capsys):
    (tmp_path / "p.json").write_text('{"mine": 1}')
    assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(tmp_path / "p.npy")]) == 2
    assert "not an nfmp prediction sidecar" in capsys.readouterr().err and json.loads((tmp_path / "p.json").read_text()) == {"mine": 1}
    assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(tmp_path / "q.npy")]) == 0
    assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(tmp_path / "q.npy")]) == 0  # its own sidecar


def test_one_scene_and_another_task_are_warned_about(folders, tiny_config, tmp_path, capsys):
    from nfmp.train import train

    with pytest.warns(UserWarning, match="one scene"):
        train(grid_dataset(1, size=16, steps=20), tiny_config(steps=1), tmp_path / "one", show_progress=False)
    other = grid_dataset(2, size=16, steps=20)
    other.task = "another-task"
    write_dataset(other, tmp_path / "other")
    assert main(["evaluate", str(folders / "run"), "--data", str(tmp_path / "other")]) == 0
    assert "was trained on task 'synthetic-reach'" in capsys.readouterr().err


def test_a_failed_checkpoint_write_leaves_no_tmp(tmp_path, monkeypatch):
    from pathlib import Path

    import nfmp.checkpoint as checkpoint

    def full_disk(*args, **kwargs):
        Path(args[1]).write_bytes(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint, "save_file", full_disk)
    with pytest.raises(OSError):
        save_checkpoint(tmp_path / "m.safetensors", {"w": torch.zeros(2)}, {})
    assert list(tmp_path.iterdir()) == []


def test_predict_can_write_real_time_and_says_its_units(folders, tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(out), "--steps", "11", "--duration", "5"]) == 0
    content = json.loads(out.read_text())
    assert content["time_unit"] == "s" and content["units"] == "rad" and content["times"][-1] == pytest.approx(5.0)
    assert main(["predict", str(folders / "run"), "--scene", _scene(folders), "--out", str(out), "--duration", "-1"]) == 2
    assert "--duration must be a positive number" in capsys.readouterr().err
