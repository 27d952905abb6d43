"""Run folders of the first run format (before the modality plug-ins) still load and predict as they did, through
the upgrades to every later format; folders of an unknown modality or a newer format are refused with a message
naming it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from nfmp.checkpoint import load_checkpoint, save_checkpoint
from nfmp.config import Config, MotionOptions, preset
from nfmp.data import load_dataset
from nfmp.errors import CheckpointError
from nfmp.methods import load_method
from nfmp.runs import RUN_VERSION, upgrade_meta

LEGACY = Path(__file__).parent / "data" / "legacy-v1"
# nearest and tp-cnmp predict by fixed arithmetic; NFMP runs a test-time optimisation whose float rounding
# differs between CPU kinds.
TOLERANCE = {"nearest": 0.0, "tp-cnmp": 1e-6, "nfmp": 1e-4}


@pytest.mark.parametrize("name", ["nfmp", "tp-cnmp", "nearest"])
def test_a_format_1_run_predicts_what_it_predicted(name):
    dataset = load_dataset(LEGACY / "dataset")
    method = load_method(LEGACY / name)
    expected = np.array(json.loads((LEGACY / "predictions.json").read_text())[name])
    predicted = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), 16).trajectories
    np.testing.assert_allclose(predicted, expected, atol=TOLERANCE[name], rtol=0)
    assert method.dataset.scene_signature == [8, 8, 3]


def test_a_format_1_nfmp_run_names_its_modalities():
    method = load_method(LEGACY / "nfmp")
    assert (method.config.model.scene.name, method.config.model.motion.name) == ("rgb", "explicit")
    assert method.config.model.motion == MotionOptions("explicit")  # format 9 keeps the options of the named modalities alone


def _rewritten(tmp_path: Path, change) -> Path:
    folder = tmp_path / "run"
    shutil.copytree(LEGACY / "nfmp", folder)
    tensors, meta = load_checkpoint(folder / "model.safetensors")
    change(meta)
    save_checkpoint(folder / "model.safetensors", tensors, meta)
    return folder


def test_an_unknown_scene_modality_is_refused_by_name(tmp_path):
    def to_sonar(meta):
        meta["spec"]["scene_modality"] = "sonar"

    with pytest.raises(CheckpointError, match="sonar") as info:
        load_method(_rewritten(tmp_path, to_sonar))
    assert "rgb" in str(info.value)  # the known ones are listed


def test_an_unknown_motion_modality_is_refused_by_name(tmp_path):
    def upgrade_and_rename(meta):
        meta.update(run_version=2)
        meta["config"]["model"].update(scene_modality=meta["spec"].pop("scene_modality"), motion_modality="spline")
        meta["dataset"]["scene_signature"] = meta["dataset"].pop("scene_shape")

    with pytest.raises(CheckpointError, match="spline"):
        load_method(_rewritten(tmp_path, upgrade_and_rename))


def test_a_newer_run_format_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match="newer nfmp"):
        load_method(_rewritten(tmp_path, lambda meta: meta.update(run_version=99)))


def test_a_format_5_run_that_drew_some_demos_a_step_keeps_its_optimiser_steps():
    """Format 5 counted optimiser steps; format 6 counts passes over the demos, and both precisions are fp32."""
    old = json.loads(json.dumps(preset("official").to_dict()))
    for section in ("train", "tto"):
        del old[section]["precision"]
    old["train"]["steps"] = 4500  # the authors' 4500 steps of 3 demos
    meta = {"run_version": 5, "method": "nfmp", "config": old, "dataset": {"demo_names": [f"d{i}" for i in range(9)]}}
    upgraded = upgrade_meta(meta, "old-run")
    config = Config.from_dict(upgraded["config"])
    assert upgraded["run_version"] == RUN_VERSION and config.train.precision == config.tto.precision == "fp32"
    assert config.train.steps == 1500 and config.train.optimiser_steps(9) == 4500
    meta["config"]["train"]["demos_per_step"] = 0  # every demo in every step: passes and steps are the same count
    assert Config.from_dict(upgrade_meta(meta, "old-run")["config"]).train.steps == 4500


def test_a_format_6_run_keeps_the_field_objective_it_was_scored_with():
    """Format 6 had one TTO objective, the scene field's loss; new runs default to ``auto`` (blend for images)."""
    old = json.loads(json.dumps(preset("demo").to_dict()))
    for key in ("objective", "blur"):
        del old["tto"][key]
    upgraded = upgrade_meta({"run_version": 6, "method": "nfmp", "config": old, "dataset": {}}, "old-run")
    tto = Config.from_dict(upgraded["config"]).tto
    assert upgraded["run_version"] == RUN_VERSION and tto.objective == "field" and tto.blur == 0.08  # the blur of formats 7-9
    assert preset("demo").tto.objective == "auto"


def test_a_format_7_run_kept_its_learning_rates_constant():
    old = json.loads(json.dumps(preset("demo").to_dict()))
    del old["train"]["final_lr_fraction"]
    upgraded = upgrade_meta({"run_version": 7, "method": "nfmp", "config": old, "dataset": {}}, "old-run")
    assert upgraded["run_version"] == RUN_VERSION and Config.from_dict(upgraded["config"]).train.final_lr_fraction == 1.0


def test_a_format_9_run_learned_the_recorded_columns():
    old = json.loads(json.dumps(preset("demo").to_dict()))
    del old["model"]["motion_space"]
    upgraded = upgrade_meta({"run_version": 9, "method": "nfmp", "config": old, "dataset": {}}, "old-run")
    assert Config.from_dict(upgraded["config"]).model.motion_space == "recorded"
    cnmp = upgrade_meta({"run_version": 9, "method": "tp-cnmp", "config": {"steps": 5}, "dataset": {}}, "old-run")
    assert cnmp["config"]["motion_space"] == "recorded"
    nearest = upgrade_meta({"run_version": 9, "method": "nearest", "config": {"preset": "demo"}, "dataset": {}}, "old-run")
    assert "motion_space" not in nearest["config"]
    assert load_method(LEGACY / "tp-cnmp").config.motion_space == "recorded"  # and it loads with every column learned
