"""nfmp import robomimic on HDF5 files in robomimic's layout written with h5py: demos, filter masks, options, bad
input (naming file, demo and key; nothing written) and import -> train -> predict."""

from __future__ import annotations

import json

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

from nfmp.cli import main  # noqa: E402
from nfmp.data import load_dataset  # noqa: E402
from nfmp.data.synthetic import expert_motion, grid_points, render_scene  # noqa: E402
from nfmp.interop.robomimic import RobomimicImportConfig, import_robomimic  # noqa: E402


def _file(path, lengths=(20, 20, 20, 20), width=3, broken=None):
    """A robomimic file: ``data/demo_<k>`` with ``obs/agentview_image`` (N, 32, 32, 3) and ``obs/robot0_joint_pos``
    (N, width), ``actions``; masks ``train`` (demos 0, 1, 3) and ``valid`` (demo 2)."""
    with h5py.File(path, "w") as handle:
        data = handle.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Reach", "env_type": 1, "env_kwargs": {}})
        data.attrs["total"] = sum(lengths)
        for k, ((x, y), length) in enumerate(zip(grid_points(2), lengths)):
            demo = data.create_group(f"demo_{k}")
            demo.attrs["num_samples"] = length
            motion = expert_motion(x, y, steps=max(length, 2))[:length]
            image = render_scene(x, y, 32)
            demo.create_dataset("obs/agentview_image", data=np.repeat(image[None], length, axis=0))
            demo.create_dataset("obs/robot0_joint_pos", data=motion[:, :width] if k != broken else motion[:, :width - 1])
            demo.create_dataset("actions", data=np.zeros((length, 7)))
        handle.create_dataset("mask/train", data=np.array([b"demo_0", b"demo_1", b"demo_3"]))
        handle.create_dataset("mask/valid", data=np.array([b"demo_2"]))
    return path


def test_robomimic_file_imports_with_filter_and_trains(tmp_path):
    source = _file(tmp_path / "low_dim.hdf5")
    out = tmp_path / "train"
    assert main([
        "import", "robomimic", str(source), "--image-key", "agentview_image", "--state-key", "robot0_joint_pos", "--filter", "train",
        "--joint-names", "j1,j2,j3", "--out", str(out), "--quiet",
    ]) == 0
    dataset = load_dataset(out)
    assert [d.name for d in dataset.demos] == ["demo_0", "demo_1", "demo_3"] and dataset.task == "Reach"
    assert dataset.joint_names == ["j1", "j2", "j3"] and dataset.metadata["imported"]["filter"] == "train"
    x, y = grid_points(2)[3]
    np.testing.assert_array_equal(dataset.demos[2].trajectories[0].values, expert_motion(x, y, steps=20))
    np.testing.assert_array_equal(dataset.demos[2].scene, render_scene(x, y, 32))
    assert main(["train", str(out), "--out", str(tmp_path / "run"), "--steps", "2", "--quiet", "--set", "train.pixels_per_scene=64"]) == 0
    assert main(["predict", str(tmp_path / "run"), "--scene", str(out / "demo_1/scene.png"), "--out", str(tmp_path / "p.json"), "--set", "tto.steps=2", "--force"]) == 0
    predicted = json.loads((tmp_path / "p.json").read_text())
    assert predicted["joint_names"] == ["j1", "j2", "j3"] and np.array(predicted["trajectories"]).shape == (1, 100, 3)


def test_robomimic_degrees_and_episode_selection(tmp_path):
    source = _file(tmp_path / "f.hdf5")
    import_robomimic(source, tmp_path / "o", RobomimicImportConfig("agentview_image", "robot0_joint_pos", units="deg", episodes="1:3", scene_frame=4), progress=False)
    dataset = load_dataset(tmp_path / "o")
    assert [d.name for d in dataset.demos] == ["demo_1", "demo_2"] and dataset.joint_names == ["joint_0", "joint_1", "joint_2"]
    x, y = grid_points(2)[1]
    np.testing.assert_allclose(dataset.demos[0].trajectories[0].values, np.radians(expert_motion(x, y, steps=20)))


@pytest.mark.parametrize(
    ("make", "config", "message"),
    [
        ({}, RobomimicImportConfig("agentview_image", "robot0_eef_pos"), "data/demo_0: has no obs key 'robot0_eef_pos'; available: agentview_image, robot0_joint_pos"),
        ({}, RobomimicImportConfig("frontview_image", "robot0_joint_pos"), "has no obs key 'frontview_image'; available: agentview_image, robot0_joint_pos"),
        ({}, RobomimicImportConfig("agentview_image", "robot0_joint_pos", filter="test"), "has no filter mask 'test'; available: train, valid"),
        ({"lengths": (20, 0, 20, 20)}, RobomimicImportConfig("agentview_image", "robot0_joint_pos"), "data/demo_1/obs/robot0_joint_pos: the demo has no steps"),
        ({"broken": 2}, RobomimicImportConfig("agentview_image", "robot0_joint_pos"), "data/demo_2: obs/robot0_joint_pos has 2 values per step, demo_0's has 3"),
        ({}, RobomimicImportConfig("agentview_image", "robot0_joint_pos", scene_frame=30), "has 20 frames; --scene-frame 30 is not one of them"),
    ],
)
def test_bad_robomimic_input_is_refused_and_nothing_written(tmp_path, make, config, message):
    source = _file(tmp_path / "f.hdf5", **make)
    with pytest.raises(Exception) as caught:
        import_robomimic(source, tmp_path / "out", config, progress=False)
    assert message in str(caught.value) and str(source) in str(caught.value)
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out*"))


def test_not_an_hdf5_file(tmp_path, capsys):
    (tmp_path / "f.hdf5").write_text("not hdf5")
    assert main(["import", "robomimic", str(tmp_path / "f.hdf5"), "--image-key", "a", "--state-key", "b", "--out", str(tmp_path / "o")]) == 2
    assert "not a readable HDF5 file" in capsys.readouterr().err
