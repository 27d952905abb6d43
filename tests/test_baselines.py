"""Baselines on the synthetic task (3x3 training grid, 32 px images; 4x4 held-out grid): accuracy, exact
save/load round trips, refusals and checkpoint errors. Error thresholds are measured values with margin."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from nfmp.checkpoint import save_checkpoint
from nfmp.data import Trajectory
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import CheckpointError, ConfigError, DatasetError
from nfmp.metrics import joint_error
from nfmp.methods import CCNMP_PRESETS, CNMP_PRESETS, METHODS, TPCNMP, Method, load_method

DEG = 180.0 / np.pi
STEPS = 100

# Training budgets for the tests (seconds each on one core): the presets' recipe (fixed budget, cosine decay, final
# weights), shortened; and the validation-split selection with its patience.
TP_CNMP = dataclasses.replace(CNMP_PRESETS["demo"], steps=3000)
TP_CNMP_ENCODER = dataclasses.replace(TP_CNMP, condition_decoder=False)
TP_CNMP_VALIDATION = dataclasses.replace(
    CNMP_PRESETS["demo"], selection="validation", lr_decay="none", steps=1500, validate_every=100, patience=5
)
C_CNMP = dataclasses.replace(CCNMP_PRESETS["demo"], steps=1500)

# (method, config, max mean train error, max mean 4x4 test error or None) in degrees. Each limit sits well above the
# whole spread measured over seeds and 1 or 2 torch threads on AMD EPYC (AVX2) with benchmarks/bench_test_spread.py
# (BENCHMARKS.md, "Test limits"; max train / max test there): tp-cnmp 0.11 / 1.85, tp-cnmp-encoder 0.18 / 3.17,
# the validation selection 3.03 / 3.39 (it stops on plateaus: the reason it is not the default), c-cnmp 0.98 / 2.62,
# nearest 0 / 4.7, tp-interp 0 / 0.20. Predicting the mean training trajectory scores 18.0 / 16.5.
CASES = {
    "tp-cnmp": ("tp-cnmp", TP_CNMP, 0.5, 3.0),
    "tp-cnmp-encoder": ("tp-cnmp-encoder", TP_CNMP_ENCODER, 0.6, 5.0),
    "tp-cnmp-validation": ("tp-cnmp", TP_CNMP_VALIDATION, 6.0, 7.0),
    "c-cnmp": ("c-cnmp", C_CNMP, 2.0, 4.0),
    "nearest": ("nearest", None, 1e-9, 5.5),
    "tp-interp": ("tp-interp", None, 1e-6, 0.3),
}


@pytest.fixture(scope="module")
def data():
    return grid_dataset(3), grid_dataset(4)


@pytest.fixture(scope="module")
def fitted(data, tmp_path_factory):
    """Every case fitted once: ``{case: (method, run_dir, info)}``."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        runs = {}
        for case, (name, config, _, _) in CASES.items():
            method = METHODS[name](config)
            run_dir = tmp_path_factory.mktemp(case) / "run"
            info = method.fit(data[0], run_dir, seed=0, show_progress=False)
            runs[case] = (method, run_dir, info)
        yield runs
    finally:
        torch.set_num_threads(threads)


def _errors(method: Method, dataset) -> np.ndarray:
    predicted = method.predict(dataset.scenes(), dataset.task_parameter_matrix(), STEPS).trajectories
    return joint_error(predicted, dataset.trajectories(STEPS)) * DEG


@pytest.mark.parametrize("case", CASES)
def test_fits_training_demos_and_generalises(case, fitted, data):
    method, _, _ = fitted[case]
    _, _, train_limit, test_limit = CASES[case]
    assert _errors(method, data[0]).mean() < train_limit
    if test_limit is not None:
        assert _errors(method, data[1]).mean() < test_limit


@pytest.mark.parametrize("case", CASES)
def test_save_load_round_trip_is_exact(case, fitted, data):
    method, run_dir, info = fitted[case]
    loaded = load_method(run_dir)
    assert type(loaded) is type(method) and loaded.config == method.config
    assert loaded.training == json.loads(json.dumps(info))
    test = data[1]
    for steps in (STEPS, 37):
        expected = method.predict(test.scenes(), test.task_parameter_matrix(), steps)
        assert expected.trajectories.shape == (len(test), steps, 3) and expected.times.shape == (steps,)
        assert len(expected.solutions) == len(test) and expected.solutions[0].costs.tolist() == [0.0]
        assert expected.tto is None and expected.verdict is None
        np.testing.assert_array_equal(loaded.predict(test.scenes(), test.task_parameter_matrix(), steps).trajectories, expected.trajectories)
    assert type(method).load(run_dir).name == method.name
    assert (run_dir / "run.json").is_file()


def test_cnmp_final_selection_trains_every_demo_for_the_budget(fitted):
    _, run_dir, info = fitted["tp-cnmp"]
    assert info["selection"] == "final" and info["steps"] == info["best_step"] == TP_CNMP.steps
    steps = [step for step, _ in info["history"]]
    assert steps == list(range(TP_CNMP.validate_every, TP_CNMP.steps + 1, TP_CNMP.validate_every))
    assert "validation_history" not in info
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["method"] == "tp-cnmp" and meta["config"]["steps"] == TP_CNMP.steps and meta["config"]["condition_decoder"]
    assert meta["dataset"]["task_parameter_bounds"] == {"x": [0.0, 1.0], "y": [0.0, 1.0]}


def test_cnmp_validation_selection_records_budget_and_refit(fitted):
    _, _, info = fitted["tp-cnmp-validation"]
    config = TP_CNMP_VALIDATION
    assert info["validation_demos"] == ["demo_004"]
    history = dict(info["validation_history"])
    assert info["selection_steps"] <= config.steps and max(history) == info["selection_steps"]
    assert len(history) == -(-info["selection_steps"] // config.validate_every)
    assert info["best_step"] in history and history[info["best_step"]] == min(history.values())
    assert info["refit"] and info["steps"] == info["best_step"]
    assert info["history"][-1][0] == info["steps"]


def test_cnmp_learning_rate_follows_the_cosine_decay(data, tmp_path, monkeypatch):
    rates = []
    step = torch.optim.Adam.step

    def recording_step(optimizer, *args, **kwargs):
        rates.append(optimizer.param_groups[0]["lr"])
        return step(optimizer, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    config = dataclasses.replace(TP_CNMP, steps=5, final_lr_fraction=0.1)
    TPCNMP(config).fit(data[0], tmp_path / "run", show_progress=False)
    expected = [config.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * k / 5))) for k in range(5)]
    np.testing.assert_allclose(rates, expected, rtol=1e-12)


def test_cnmp_monitor_sees_the_model_at_every_check(data, tmp_path):
    config = dataclasses.replace(TP_CNMP, steps=250, validate_every=100)
    seen = []
    method = TPCNMP(config)
    method.fit(data[0], tmp_path / "run", show_progress=False, monitor=lambda step, m: seen.append((step, m is method)))
    assert seen == [(100, True), (200, True), (250, True)]


def test_cnmp_configs_refuse_contradictions():
    with pytest.raises(ConfigError, match="selection must be one of"):
        TPCNMP(dataclasses.replace(TP_CNMP, selection="best"))
    with pytest.raises(ConfigError, match="constant learning rate"):
        TPCNMP(dataclasses.replace(TP_CNMP, selection="validation"))
    with pytest.raises(ConfigError, match="tp-cnmp-encoder is defined by"):
        METHODS["tp-cnmp-encoder"](TP_CNMP)
    with pytest.raises(ConfigError, match="c-cnmp-dcgan is defined by"):
        METHODS["c-cnmp-dcgan"](C_CNMP)
    with pytest.raises(ConfigError, match="image_encoder must be one of"):
        METHODS["c-cnmp"](dataclasses.replace(C_CNMP, image_encoder="resnet"))
    assert not METHODS["tp-cnmp-encoder"].from_preset("demo").config.condition_decoder
    paper_cnn = METHODS["c-cnmp-dcgan"].from_preset("demo").config
    assert paper_cnn.image_encoder == "dcgan" and not paper_cnn.condition_decoder


def test_task_parameter_methods_refuse_datasets_without_parameters(data, tmp_path):
    dataset = grid_dataset(2)
    dataset.task_parameter_bounds = {}
    for demo in dataset.demos:
        demo.task_parameters = {}
    for name in ("tp-cnmp", "tp-cnmp-encoder", "tp-interp"):
        with pytest.raises(DatasetError, match="declares none"):
            METHODS[name].from_preset("demo").fit(dataset, tmp_path / name, show_progress=False)


def test_predict_checks_its_inputs(fitted, data):
    test = data[1]
    with pytest.raises(DatasetError, match="needs the task parameters"):
        fitted["tp-interp"][0].predict(test.scenes(), None, STEPS)
    with pytest.raises(DatasetError, match="expected shape"):
        fitted["tp-cnmp"][0].predict(test.scenes(), test.task_parameter_matrix()[:, :1], STEPS)
    with pytest.raises(DatasetError, match="trained on"):
        fitted["c-cnmp"][0].predict(grid_dataset(2, size=40).scenes(), None, STEPS)


def test_fit_refuses_a_folder_that_holds_a_run(fitted, data):
    _, run_dir, _ = fitted["nearest"]
    with pytest.raises(CheckpointError, match="already holds a run"):
        METHODS["nearest"]().fit(data[0], run_dir)


def test_corrupt_foreign_and_missing_checkpoints(fitted, tmp_path):
    with pytest.raises(CheckpointError, match="no model.safetensors"):
        load_method(tmp_path)
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes((fitted["nearest"][1] / "model.safetensors").read_bytes()[:100])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load_method(corrupt)
    foreign = tmp_path / "foreign.safetensors"
    save_checkpoint(foreign, {"w": torch.zeros(2)}, {"method": "dmp"})
    with pytest.raises(CheckpointError, match="unknown method 'dmp'"):
        load_method(foreign)
    with pytest.raises(CheckpointError, match="not a 'tp-cnmp' one"):
        TPCNMP.load(fitted["nearest"][1])
    incomplete = tmp_path / "incomplete.safetensors"
    save_checkpoint(incomplete, {"w": torch.zeros(2)}, {"method": "tp-interp"})
    with pytest.raises(CheckpointError, match="incomplete or foreign"):
        load_method(incomplete)


def test_cnmp_stops_when_validation_stops_improving_and_keeps_the_best_weights(data, tmp_path):
    config = dataclasses.replace(TP_CNMP_VALIDATION, steps=20_000, lr=3e-3, patience=3, refit=False)
    method = TPCNMP(config)
    info = method.fit(data[0], tmp_path / "run", seed=0, show_progress=False)
    assert info["selection_steps"] < config.steps, "the run should have stopped early"
    assert info["selection_steps"] - info["best_step"] == config.patience * config.validate_every
    assert min(error for _, error in info["validation_history"]) == info["best_validation_error"]
    held_out = [int(name.split("_")[1]) for name in info["validation_demos"]]
    predicted = method.predict(None, data[0].task_parameter_matrix()[held_out], STEPS).trajectories
    error = joint_error(predicted, data[0].trajectories(STEPS)[held_out]).mean()
    assert error == pytest.approx(info["best_validation_error"], rel=1e-5)


def test_evaluate_names_a_position_error_in_metres_and_a_joint_error_in_degrees(tmp_path):
    from nfmp.eval.evaluate import evaluate

    joints, positions = grid_dataset(2, 8, 20), grid_dataset(2, 8, 20)
    positions.units = "m"  # tool positions, as the multi-valued task learns them
    for name, dataset, header in (("joints", joints, "| demo | joint error (deg) |"), ("positions", positions, "| demo | position error (m) |")):
        method = METHODS["nearest"].from_preset("demo")
        method.fit(dataset, tmp_path / name, show_progress=False)
        assert evaluate(method, dataset).table().startswith(header)


def test_cnmp_predicts_a_column_that_never_varies_as_its_constant(data, tmp_path):
    train, _ = data
    constant = dataclasses.replace(
        train,
        joint_names=[*train.joint_names, "held"],
        demos=[
            dataclasses.replace(d, trajectories=[Trajectory(np.column_stack([t.values, np.full(len(t.values), 0.25)]), t.times) for t in d.trajectories])
            for d in train.demos
        ],
    )
    method = TPCNMP(dataclasses.replace(TPCNMP.presets["demo"], steps=30))
    method.fit(constant, tmp_path / "run", show_progress=False)
    assert method.varying.tolist() == [True, True, True, False]
    assert method.model.decoder.shape.out_dim == 6  # mean and deviation of the 3 varying columns
    predicted = load_method(tmp_path / "run").predict(None, constant.task_parameter_matrix(), 20).trajectories
    assert predicted.shape == (9, 20, 4) and np.all(predicted[..., 3] == np.float32(0.25))
