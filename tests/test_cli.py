"""The command line end to end on a tiny run, and its error messages."""

import json

import numpy as np
import pytest

from nfmp.cli import main
from nfmp.data import write_dataset
from nfmp.data.synthetic import grid_dataset


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    write_dataset(grid_dataset(3, size=16, steps=30), root / "train")
    write_dataset(grid_dataset(4, size=16, steps=30), root / "test")
    return root


def _train(folders, name, *extra):
    return main(
        ["train", str(folders / "train"), "--out", str(folders / name), "--preset", "demo", "--steps", "4", "--quiet",
         "--set", "train.pixels_per_scene=32", "--set", "tto.steps=3", "--set", "train.checkpoint_every=2", *extra]
    )


@pytest.fixture(scope="module")
def run_dir(folders):
    assert _train(folders, "run") == 0
    return folders / "run"


def test_validate(folders, capsys):
    assert main(["validate", str(folders / "train")]) == 0
    out = capsys.readouterr().out
    assert "valid" in out and "demos: 9" in out and "task parameters: x [0, 1]" in out


def test_validate_reports_the_problem(folders, tmp_path, capsys):
    assert main(["validate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "manifest.json" in err and "missing" in err


@pytest.mark.parametrize("suffix", [".csv", ".json", ".npy"])
def test_predict_writes_each_format(run_dir, folders, tmp_path, suffix, capsys):
    scenes = [str(folders / "test" / f"demo_00{i}" / "scene.png") for i in (1, 2)]
    out = tmp_path / f"pred{suffix}"
    assert main(["predict", str(run_dir), "--scene", scenes[0], "--scene", scenes[1], "--out", str(out), "--steps", "12"]) == 0
    assert "reconstruction MSE" in capsys.readouterr().out
    if suffix == ".json":
        content = json.loads(out.read_text())
        assert np.asarray(content["trajectories"]).shape == (2, 12, 3)
        assert len(content["scenes"]) == 2 and "reconstruction_mse" in content["scenes"][0]
        assert len(content["scenes"][0]["weights"]) == 9
    elif suffix == ".npy":
        assert np.load(out).shape == (2, 12, 3)
        assert json.loads(out.with_suffix(".json").read_text())["joint_names"] == ["joint_1", "joint_2", "joint_3"]
    else:
        lines = out.read_text().splitlines()
        assert lines[0] == "scene,reconstruction_mse,in_distribution,t,joint_1,joint_2,joint_3" and len(lines) == 1 + 2 * 12


def test_predict_rejects_unknown_format_and_missing_scene(run_dir, folders, tmp_path, capsys):
    scene = str(folders / "test" / "demo_001" / "scene.png")
    assert main(["predict", str(run_dir), "--scene", scene, "--out", str(tmp_path / "x.txt")]) == 2
    assert "unknown output format" in capsys.readouterr().err
    assert main(["predict", str(run_dir), "--scene", str(tmp_path / "none.png"), "--out", str(tmp_path / "x.csv")]) == 2
    assert "none.png: scene file does not exist" in capsys.readouterr().err
    assert main(["predict", str(run_dir), "--scene", str(tmp_path), "--out", str(tmp_path / "p.csv")]) == 2
    assert "is a folder, not a scene file; a rgb scene is a file such as its scene.png" in capsys.readouterr().err


def test_evaluate_writes_the_metrics(run_dir, folders, tmp_path, capsys):
    out = tmp_path / "metrics.json"
    assert main(["evaluate", str(run_dir), "--data", str(folders / "test"), "--json", str(out)]) == 0
    assert "**overall**" in capsys.readouterr().out
    metrics = json.loads(out.read_text())
    assert isinstance(metrics["joint_error_deg"], float)
    assert set(metrics["joint_mae_deg"]) == {"joint_1", "joint_2", "joint_3"}
    assert len(metrics["demos"]) == 16
    per_demo = np.mean([d["joint_error_deg"] for d in metrics["demos"]])
    assert per_demo == pytest.approx(metrics["joint_error_deg"])


def test_reconstruct_writes_images(run_dir, folders, tmp_path):
    out = tmp_path / "recon"
    assert main(["reconstruct", str(run_dir), "--out", str(out), "--data", str(folders / "train"), "--between", "0", "8", "--frames", "5"]) == 0
    assert (out / "training.png").exists() and (out / "interpolation.png").exists() and (out / "demo_000.png").exists()


def test_train_resume_and_errors(folders, capsys):
    assert _train(folders, "run2") == 0
    assert _train(folders, "run2") == 2
    assert "already holds a run" in capsys.readouterr().err
    assert _train(folders, "run3", "--preset", "huge") == 2
    assert "unknown preset 'huge'" in capsys.readouterr().err
    assert _train(folders, "run4", "--set", "train.nope=1") == 2
    assert "unknown option 'train.nope'" in capsys.readouterr().err
    assert _train(folders, "run5", "--resume") == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_every_command_has_help(capsys):
    for command in ["validate", "train", "predict", "evaluate", "calibrate", "reconstruct", "fuse", "generate", "execute", "demo", "benchmark", "sweep", "replan"]:
        with pytest.raises(SystemExit) as info:
            main([command, "--help"])
        assert info.value.code == 0
        assert "usage: nfmp " + command in capsys.readouterr().out


@pytest.fixture(scope="module")
def baseline_runs(folders):
    for method, extra in (("tp-cnmp", ["--steps", "3"]), ("nearest", [])):
        assert main(["train", str(folders / "train"), "--out", str(folders / method), "--method", method, "--preset", "demo", "--quiet", *extra]) == 0
    return folders


def test_predict_and_evaluate_take_a_baseline_run(baseline_runs, tmp_path, capsys):
    folders, scene = baseline_runs, str(baseline_runs / "test" / "demo_001" / "scene.png")
    out = tmp_path / "nearest.json"
    assert main(["predict", str(folders / "nearest"), "--scene", scene, "--out", str(out), "--steps", "30"]) == 0
    nearest = json.loads(out.read_text())
    assert np.asarray(nearest["trajectories"]).shape == (1, 30, 3) and "reconstruction_mse" not in nearest["scenes"][0]
    assert main(["predict", str(folders / "tp-cnmp"), "--scene", scene, "--out", str(tmp_path / "tp.csv")]) == 2
    assert "needs the task parameters" in capsys.readouterr().err
    out = tmp_path / "tp.csv"
    assert main(["predict", str(folders / "tp-cnmp"), "--scene", scene, "--task-parameters", "x=0.33,y=0", "--out", str(out)]) == 0
    assert out.read_text().splitlines()[0] == "scene,t,joint_1,joint_2,joint_3"
    assert main(["predict", str(folders / "tp-cnmp"), "--scene", scene, "--task-parameters", "x=0.33", "--out", str(out)]) == 2
    assert "expected exactly x, y" in capsys.readouterr().err
    metrics = tmp_path / "metrics.json"
    assert main(["evaluate", str(folders / "tp-cnmp"), "--data", str(folders / "test"), "--json", str(metrics)]) == 0
    report = json.loads(metrics.read_text())
    assert report["method"] == "tp-cnmp" and len(report["demos"]) == 16 and "scene_reconstruction_mse" not in report


def test_inference_options_can_change_after_training(run_dir, baseline_runs, folders, tmp_path, capsys):
    scene = str(folders / "test" / "demo_001" / "scene.png")
    out = tmp_path / "p.json"
    assert main(["predict", str(run_dir), "--scene", scene, "--out", str(out), "--set", "tto.steps=2", "--set", "tto.lr=0.05"]) == 0
    capsys.readouterr()
    assert main(["predict", str(run_dir), "--scene", scene, "--out", str(out), "--set", "train.steps=9"]) == 2
    assert "only tto.* options can change after training" in capsys.readouterr().err
    assert main(["evaluate", str(run_dir), "--data", str(folders / "test"), "--set", "tto.nope=1"]) == 2
    assert "unknown option 'tto.nope'" in capsys.readouterr().err
    assert main(["evaluate", str(folders / "nearest"), "--data", str(folders / "test"), "--set", "tto.steps=2"]) == 2
    assert "nearest has no inference options" in capsys.readouterr().err
