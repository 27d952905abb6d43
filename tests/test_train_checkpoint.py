"""Training mechanics: logs, atomic checkpoints, exact resume, safe loading of bad files, configs."""

import json

import numpy as np
import pytest
import torch

from nfmp.checkpoint import load_checkpoint, save_checkpoint
from nfmp.config import PRESETS, Config, preset, with_overrides
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import CheckpointError, ConfigError
from nfmp.auto import AUTO_FINAL_LR_FRACTION, resolved_config
from nfmp.predict import load_run
from nfmp.train import Trainer, train


@pytest.fixture(scope="module")
def tiny_data():
    return grid_dataset(3, size=8, steps=20)


def _weights(run_dir):
    tensors, _ = load_checkpoint(run_dir / "model.safetensors")
    return tensors


def test_run_folder_contents_and_log(tmp_path, tiny_data, tiny_config):
    run_dir = tmp_path / "run"
    result = train(tiny_data, tiny_config(steps=6), run_dir, show_progress=False)
    assert result.steps == 6
    assert {p.name for p in run_dir.iterdir()} >= {"model.safetensors", "checkpoint.safetensors", "run.json", "log.jsonl"}
    records = [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [1, 2, 3, 4, 5, 6]
    assert set(records[0]) >= {"loss", "motion", "scene", "deformation", "embedding", "open_bands"}
    assert all(np.isfinite(r["loss"]) for r in records)
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["dataset"]["joint_names"] == tiny_data.joint_names
    # the model is written once, after calibration, with the training info
    assert meta["training"] == json.loads(json.dumps(result.training)) and meta["scene_error_bound"] is not None
    assert result.training["steps"] == result.training["best_step"] == 6 and result.training["final_losses"] == result.final_losses
    assert (result.training["seed"], result.training["device"]) == (0, "cpu")
    assert not list(run_dir.glob("*.tmp"))


def test_same_seed_same_result_and_other_seed_differs(tmp_path, tiny_data, tiny_config):
    a = _weights(train(tiny_data, tiny_config(), tmp_path / "a", show_progress=False).run_dir)
    b = _weights(train(tiny_data, tiny_config(), tmp_path / "b", show_progress=False).run_dir)
    c = _weights(train(tiny_data, tiny_config(seed=1), tmp_path / "c", show_progress=False).run_dir)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


@pytest.mark.parametrize(("demos_per_step", "final_lr_fraction"), [(0, 1.0), (4, 1.0), (0, 0.1)])
def test_resume_equals_an_uninterrupted_run(tmp_path, tiny_data, demos_per_step, final_lr_fraction, tiny_config):
    config = tiny_config(steps=8, demos_per_step=demos_per_step, final_lr_fraction=final_lr_fraction)
    train(tiny_data, config, tmp_path / "full", show_progress=False)
    Trainer(tiny_data, config, tmp_path / "cut").run(show_progress=False, stop_after=3)  # checkpoint at step 3
    assert not (tmp_path / "cut" / "model.safetensors").exists()
    with pytest.raises(CheckpointError, match="resume"):
        load_run(tmp_path / "cut")
    train(tiny_data, config, tmp_path / "cut", resume=True, show_progress=False)
    full, resumed = _weights(tmp_path / "full"), _weights(tmp_path / "cut")
    assert full.keys() == resumed.keys()
    assert all(torch.equal(full[k], resumed[k]) for k in full)
    log = [json.loads(line)["step"] for line in (tmp_path / "cut" / "log.jsonl").read_text().splitlines()]
    assert log == list(range(1, 8 * len(tiny_data) // (demos_per_step or len(tiny_data)) + 1))  # 4 a step: 8 passes take 2.25x the steps


def test_learning_rates_stay_until_every_band_is_open_then_fall_to_the_final_fraction(tiny_data, tiny_config):
    config = tiny_config(steps=30, final_lr_fraction=0.1)
    trainer = Trainer(tiny_data, config, "unused")
    open_at = config.model.open_bands_at
    assert [trainer.lr_scale(p) for p in (0.0, open_at / 2, open_at)] == [1.0, 1.0, 1.0]
    assert trainer.lr_scale((1 + open_at) / 2) == pytest.approx(0.55)  # half way down the cosine
    assert trainer.lr_scale(1.0) == pytest.approx(0.1) and trainer.lr_scale(1.5) == pytest.approx(0.1)
    scales = [trainer.lr_scale(step / 30) for step in range(31)]
    assert all(a >= b for a, b in zip(scales, scales[1:]))
    for _ in range(30):
        trainer.train_step()
    networks, embeddings = trainer.optimizer.param_groups
    assert networks["lr"] == pytest.approx(config.train.lr_networks * trainer.lr_scale(29 / 30))
    assert embeddings["lr"] == pytest.approx(config.train.lr_embeddings * trainer.lr_scale(29 / 30))
    constant = Trainer(tiny_data, tiny_config(steps=30, final_lr_fraction=1.0), "unused")
    assert {constant.lr_scale(step / 30) for step in range(31)} == {1.0}


def test_auto_learning_rate_decay_is_resolved_by_modality_and_stored(tmp_path, tiny_data, tiny_config):
    assert tiny_data.scene_modality == "rgb" and tiny_config().train.final_lr_fraction == "auto"
    assert resolved_config(tiny_config(), "rgb").train.final_lr_fraction == AUTO_FINAL_LR_FRACTION
    implicit = with_overrides(tiny_config(), ["model.motion.name=implicit"])
    assert resolved_config(implicit, "rgb").train.final_lr_fraction == 1.0
    assert resolved_config(tiny_config(), "sdf").train.final_lr_fraction == 1.0
    assert resolved_config(tiny_config(final_lr_fraction=0.5), "rgb").train.final_lr_fraction == 0.5
    train(tiny_data, tiny_config(), tmp_path / "r", show_progress=False)
    assert load_run(tmp_path / "r").config.train.final_lr_fraction == AUTO_FINAL_LR_FRACTION
    Trainer(tiny_data, tiny_config(steps=7), tmp_path / "r").run(resume=True, show_progress=False)  # auto resolves alike


def test_a_step_draws_demos_from_shuffled_passes_so_every_demo_trains_equally_often(tiny_data, tiny_config):
    trainer = Trainer(tiny_data, tiny_config(steps=4, demos_per_step=4), "unused")
    assert trainer.total_steps == -(-4 * len(tiny_data) // 4)
    drawn = []
    for step in range(trainer.total_steps):
        trainer.step = step
        drawn.append(trainer._demo_batch())
    counts = torch.bincount(torch.cat(drawn), minlength=len(tiny_data))
    assert counts.min() >= 4 and counts.max() <= 5  # 4 passes, the last step reaching into a fifth
    assert all(len(set(batch.tolist())) == 4 for batch in drawn[: len(tiny_data) // 4])  # no repeats inside a pass
    assert not all(torch.equal(a, b) for a, b in zip(drawn, drawn[1:]))


def test_resume_refuses_other_config_or_missing_checkpoint(tmp_path, tiny_data, tiny_config):
    Trainer(tiny_data, tiny_config(steps=8), tmp_path / "r").run(show_progress=False, stop_after=3)
    with pytest.raises(CheckpointError, match=r"another configuration \(train.steps: 8 -> 9, train.seed: 0 -> 1\)"):
        Trainer(tiny_data, tiny_config(steps=9, seed=1), tmp_path / "r").run(resume=True, show_progress=False)
    with pytest.raises(CheckpointError, match=r"has already trained 3 optimiser steps; to continue it, train.steps must give at least 3 \(now 2\)"):
        Trainer(tiny_data, tiny_config(steps=2), tmp_path / "r").run(resume=True, show_progress=False)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        Trainer(tiny_data, tiny_config(), tmp_path / "empty").run(resume=True, show_progress=False)
    with pytest.raises(CheckpointError, match="already holds a run"):
        Trainer(tiny_data, tiny_config(steps=8), tmp_path / "r").run(show_progress=False)


def test_resume_can_extend_a_run_and_keeps_its_schedule(tmp_path, tiny_data, tiny_config):
    train(tiny_data, tiny_config(steps=6), tmp_path / "r", show_progress=False)
    Trainer(tiny_data, tiny_config(steps=6), tmp_path / "reference").run(show_progress=False)
    result = train(tiny_data, tiny_config(steps=9), tmp_path / "r", resume=True, show_progress=False)
    assert result.steps == 9 and result.training["steps"] == 9
    records = [json.loads(line) for line in (tmp_path / "r" / "log.jsonl").read_text().splitlines()]
    reference = [json.loads(line) for line in (tmp_path / "reference" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == list(range(1, 10))
    assert [r["loss"] for r in records[:6]] == [r["loss"] for r in reference]  # the first 6 steps are that run's
    assert [r["open_bands"] for r in records[6:]] == [records[5]["open_bands"]] * 3  # the 6-step schedule, all open
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["config"]["train"]["steps"] == 9 and load_run(tmp_path / "r").config.train.steps == 9


def test_resume_drops_a_log_line_cut_short_by_a_crash(tmp_path, tiny_data, tiny_config):
    Trainer(tiny_data, tiny_config(steps=6), tmp_path / "r").run(show_progress=False, stop_after=3)
    log = tmp_path / "r" / "log.jsonl"
    log.write_text(log.read_text() + '{"step": 4, "loss": 0.1')  # killed while writing step 4
    Trainer(tiny_data, tiny_config(steps=6), tmp_path / "r").run(resume=True, show_progress=False)
    assert [json.loads(line)["step"] for line in log.read_text().splitlines()] == [1, 2, 3, 4, 5, 6]


def test_checkpoint_round_trips_bit_for_bit(tmp_path):
    tensors = {"a": torch.randn(3, 4), "b": torch.arange(5, dtype=torch.int64), "c": torch.randn(2, dtype=torch.float64)}
    save_checkpoint(tmp_path / "x.safetensors", tensors, {"method": "nfmp", "note": [1, 2]})
    loaded, meta = load_checkpoint(tmp_path / "x.safetensors")
    assert meta["note"] == [1, 2] and meta["method"] == "nfmp"
    assert all(torch.equal(tensors[k], loaded[k]) and tensors[k].dtype == loaded[k].dtype for k in tensors)


def test_loaded_run_predicts_identically(tmp_path, tiny_data, tiny_config):
    run_dir = train(tiny_data, tiny_config(), tmp_path / "run", show_progress=False).run_dir
    first, second = load_run(run_dir), load_run(run_dir)
    for key, value in first.model.state_dict().items():
        assert torch.equal(value, second.model.state_dict()[key])


def test_bad_checkpoints_are_refused_with_the_file_named(tmp_path, tiny_data, tiny_config):
    run_dir = train(tiny_data, tiny_config(), tmp_path / "run", show_progress=False).run_dir
    weights = run_dir / "model.safetensors"
    data = weights.read_bytes()

    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated.safetensors.*corrupt or truncated"):
        load_run(truncated)

    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match="garbage.safetensors"):
        load_run(garbage)

    pickled = tmp_path / "pickled.pt"
    torch.save({"w": torch.zeros(2)}, pickled)
    with pytest.raises(CheckpointError, match="pickled.pt"):
        load_run(pickled)

    from safetensors.torch import save_file

    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign))
    with pytest.raises(CheckpointError, match="not an nfmp checkpoint"):
        load_run(foreign)

    tensors, meta = load_checkpoint(weights)
    tensors.pop(next(iter(tensors)))
    meta.pop("format"), meta.pop("version")
    save_checkpoint(tmp_path / "partial.safetensors", tensors, meta)
    with pytest.raises(CheckpointError, match="missing"):
        load_run(tmp_path / "partial.safetensors")

    with pytest.raises(CheckpointError, match="no model.safetensors"):
        load_run(tmp_path)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_run(tmp_path / "nope.safetensors")


def test_presets_and_overrides():
    for name, config in PRESETS.items():
        config.validate()
        assert Config.from_dict(config.to_dict()) == config
    assert preset("paper").model.template.hidden_width == 128
    assert preset("paper").model.hyper.hidden_layers == 2
    assert preset("official").model.template.hidden_width == 256
    assert preset("official").model.hyper.form == "per-tensor"
    assert preset("official").train.final_lr_fraction == 1.0 and preset("demo").train.final_lr_fraction == preset("paper").train.final_lr_fraction == "auto"
    with pytest.raises(ConfigError, match="unknown preset 'fast'"):
        preset("fast")
    changed = with_overrides(preset("demo"), ["train.steps=7", "model.hyper.form=per-tensor", "tto.lr=0.2"])
    assert (changed.train.steps, changed.model.hyper.form, changed.tto.lr) == (7, "per-tensor", 0.2)
    with pytest.raises(ConfigError, match="unknown option 'train.stepz'"):
        with_overrides(preset("demo"), ["train.stepz=3"])
    with pytest.raises(ConfigError, match="expects a int"):
        with_overrides(preset("demo"), ["train.steps=many"])
    with pytest.raises(ConfigError, match="hyper.form"):
        with_overrides(preset("demo"), ["model.hyper.form=giant"])
    with pytest.raises(ConfigError, match="tto.objective must be one of"):
        with_overrides(preset("demo"), ["tto.objective=magic"])
    with pytest.raises(ConfigError, match=r"tto.blur must be 'auto' or in \(0, 1\]"):
        with_overrides(preset("demo"), ["tto.blur=0"])
    for bad in ("1.5", "0"):  # 0 meant auto before format 9: refused rather than read as a decay to nothing
        with pytest.raises(ConfigError, match=r"train.final_lr_fraction must be 'auto' or in \(0, 1\]"):
            with_overrides(preset("demo"), [f"train.final_lr_fraction={bad}"])
    assert with_overrides(preset("official"), ["train.final_lr_fraction=auto"]).train.final_lr_fraction == "auto"
    with pytest.raises(ConfigError, match="unknown option"):
        Config.from_dict({**preset("demo").to_dict(), "extra": 1})


def test_unknown_device_is_refused(tiny_data, tmp_path, tiny_config):
    with pytest.raises(ConfigError, match="unknown device"):
        Trainer(tiny_data, tiny_config(), tmp_path / "x", device="tpu")
