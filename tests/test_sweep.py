"""``nfmp sweep`` on the synthetic task with a tiny model: results, table, best config (trained again by ``nfmp
train --config``), resuming without retraining, and the errors of bad grids and config files."""

from __future__ import annotations

import dataclasses
import json

import pytest

from nfmp.cli import main
from nfmp.config import Config
from nfmp.data import load_dataset, write_dataset
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import ConfigError
from nfmp.eval.sweep import SweepConfig, run_sweep
from nfmp.methods import NFMPMethod
from nfmp.auto import resolved_for_training
from nfmp.predict import load_run

TINY_SWEEP = (
    "train.steps=4", "train.pixels_per_scene=64", "train.trajectory_steps=20", "train.checkpoint_every=4",
    "tto.steps=2", "tto.pixels_per_scene=64", "model.template.hidden_width=16", "model.motion_field.hidden_width=16",
    "model.deformation.hidden_width=8", "model.hyper.hidden_width=8",
)


@pytest.fixture(scope="module")
def sweep_data(tmp_path_factory):
    """``(train folder, test folder)``: the synthetic 3x3 grid and 4 unseen scenes (grid 2)."""
    root = tmp_path_factory.mktemp("sweep_data")
    write_dataset(grid_dataset(3), root / "train")
    write_dataset(grid_dataset(2), root / "test")
    return root / "train", root / "test"


def tiny_sweep(sweep_data, **changes) -> SweepConfig:
    """Two embedding sizes, one seed, the tiny model."""
    sweep = SweepConfig(sweep_data[0], sweep_data[1], ("model.embedding_dim=4,8",), seeds=1, overrides=TINY_SWEEP)
    return dataclasses.replace(sweep, **changes)


def test_sweep_writes_sorted_results_and_a_trainable_best_config(sweep_data, tmp_path, monkeypatch, capsys):
    out = tmp_path / "sweep"
    report = run_sweep(out, tiny_sweep(sweep_data), progress=False)
    rows = report["combinations"]
    assert [row["values"]["model.embedding_dim"] for row in rows] in (["4", "8"], ["8", "4"])
    errors = [row["summary"]["joint_error_deg"]["mean"] for row in rows]
    assert errors == sorted(errors) and report["best"] == rows[0]["id"]
    assert set(rows[0]["seeds"]["seed_0"]) == {"joint_error_deg", "joint_mae_deg", "predict_seconds", "train_seconds"}
    assert (out / "runs" / "model.embedding_dim=4" / "seed_0" / "model.safetensors").exists()
    table = (out / "table.md").read_text()
    assert "| 1 | " + rows[0]["values"]["model.embedding_dim"] + " | " in table and "test joint error (deg)" in table
    assert (out / "sweep.png").stat().st_size > 0

    # The best config is the winner's full config, and nfmp train --config trains it (--set on top).
    best = Config.from_dict(json.loads((out / "best_config.json").read_text()))
    assert best.model.embedding_dim == int(rows[0]["values"]["model.embedding_dim"]) and best.train.steps == 4
    run_dir = tmp_path / "best_run"
    assert main(["train", str(sweep_data[0]), "--config", str(out / "best_config.json"), "--set", "train.steps=2", "--out", str(run_dir), "--quiet"]) == 0
    expected, _, _ = resolved_for_training(best.replace(train=dataclasses.replace(best.train, steps=2)), load_dataset(sweep_data[0]))
    assert load_run(run_dir).config == expected
    capsys.readouterr()

    # Running it again reuses every run: nothing is trained.
    model = out / "runs" / rows[0]["id"] / "seed_0" / "model.safetensors"
    written = model.stat().st_mtime_ns
    fits = []
    original_fit = NFMPMethod.fit
    monkeypatch.setattr(NFMPMethod, "fit", lambda self, *args, **kwargs: fits.append(self.config.model.embedding_dim) or original_fit(self, *args, **kwargs))
    command = ["sweep", str(sweep_data[0]), "--test", str(sweep_data[1]), "--grid", "model.embedding_dim=4,8", "--seeds", "1", "--out", str(out), "--quiet"]
    assert main([*command, *[a for o in TINY_SWEEP for a in ("--set", o)]]) == 0
    assert fits == [] and model.stat().st_mtime_ns == written and "| 2 | " in capsys.readouterr().out
    again = json.loads((out / "results.json").read_text())
    assert [row["seeds"] for row in again["combinations"]] == [row["seeds"] for row in rows]
    with pytest.raises(ConfigError, match="other settings \\(overrides\\)"):
        run_sweep(out, tiny_sweep(sweep_data, overrides=(*TINY_SWEEP, "train.lr_networks=0.01")), progress=False)


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ("model.nope=1,2", "unknown option 'model.nope'"),
        ("model.embedding_dim=4,many", "expects a int, got 'many'"),
        ("train.seed=0,1", "set by --preset / --seeds"),
        ("train.lr_networks=1e-3,0.001", "0.001 are given twice"),
        ("train.steps", "expects section.option=v1,v2"),
        ("train.steps=5,6", "given twice"),
        ("model.embedding_dim=0,4", "embedding_dim must be >= 1"),
    ],
)
def test_sweep_refuses_bad_grids_before_training(sweep_data, tmp_path, capsys, grid, message):
    out = tmp_path / "sweep"
    args = ["sweep", str(sweep_data[0]), "--test", str(sweep_data[1]), "--grid", grid, "--out", str(out), "--seeds", "1"]
    assert main([*args, *[a for o in TINY_SWEEP for a in ("--set", o)]]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_sweep_refuses_a_test_set_of_other_joints(sweep_data, tmp_path):
    other = grid_dataset(2)
    other.joint_names = ["a", "b", "c"]
    write_dataset(other, tmp_path / "other")
    with pytest.raises(ConfigError, match="joint_names"):
        run_sweep(tmp_path / "sweep", tiny_sweep(sweep_data, test=tmp_path / "other"), progress=False)


@pytest.mark.parametrize(
    ("content", "extra", "message"),
    [
        ("{not json", [], "not valid JSON"),
        ('{"preset": "demo"}', [], "missing option(s)"),
        (None, ["--preset", "paper"], "give --preset or --config, not both"),
        (None, ["--method", "tp-cnmp"], "--config is for nfmp only"),
    ],
)
def test_train_config_file_errors_name_the_file(sweep_data, tmp_path, capsys, content, extra, message):
    path = tmp_path / "config.json"
    path.write_text(json.dumps(Config().to_dict()) if content is None else content)
    assert main(["train", str(sweep_data[0]), "--config", str(path), "--out", str(tmp_path / "run"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and (content is None or str(path) in err)


def test_train_config_file_refuses_wrong_types(sweep_data, tmp_path, capsys):
    config = Config().to_dict()
    config["train"]["steps"] = "many"
    (tmp_path / "config.json").write_text(json.dumps(config))
    assert main(["train", str(sweep_data[0]), "--config", str(tmp_path / "config.json"), "--out", str(tmp_path / "run")]) == 2
    assert "config.train.steps must be of type int, got 'many'" in capsys.readouterr().err


def test_sweep_has_help(capsys):
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--help"])
    assert info.value.code == 0 and "usage: nfmp sweep" in capsys.readouterr().out
