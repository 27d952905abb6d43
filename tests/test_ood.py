"""The out-of-distribution flag: calibrated at training (leave-one-out TTO for the error bound, the demonstrated
colour ranges for novelty), stored in the run, reported by predict and evaluate, and enforced by ``--strict`` (exit 3,
nothing written)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from nfmp.cli import main
from nfmp.data import write_dataset
from nfmp.data.synthetic import render_scene
from nfmp.errors import OUT_OF_DISTRIBUTION_EXIT, CheckpointError, ConfigError
from nfmp.ood import SceneErrorBound, Verdict, without_calibration
from nfmp.predict import load_run, predict
from nfmp.runs import read_run, write_run
from nfmp.scenes import scene_modality
from nfmp.scenes.image_support import DEFAULT_NOVELTY_LIMIT, IMAGE_ERROR_MARGIN


def odd_scenes(shape) -> dict[str, np.ndarray]:
    return {
        "white": np.full(shape, 255, np.uint8),
        "black": np.zeros(shape, np.uint8),
        "noise": np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8),
    }


def test_training_calibrates_the_bound_from_leave_one_out_fits(trained_run, synthetic_train):
    bound = trained_run.calibration.error
    assert bound is not None and len(bound.leave_one_out) == len(synthetic_train) and bound.margin == IMAGE_ERROR_MARGIN
    assert bound.bound == pytest.approx(IMAGE_ERROR_MARGIN * max(bound.leave_one_out))
    own = predict(trained_run, synthetic_train.scene_list()).tto.reconstruction_error
    # a scene on the hull of the others is explained worse than on its own embedding
    assert (np.array(bound.leave_one_out) > own).all()


def test_unseen_grid_scenes_pass_and_blank_or_noise_images_are_flagged(trained_run, synthetic_test):
    scenes = synthetic_test.scene_list()
    odd = odd_scenes(scenes[0].shape)
    result = predict(trained_run, scenes + list(odd.values()))
    assert result.verdict.error_bound == trained_run.calibration.error.bound
    assert result.in_distribution[: len(scenes)].all(), result.tto.reconstruction_error
    assert not result.in_distribution[len(scenes) :].any(), result.tto.reconstruction_error[len(scenes) :]
    # over seeds 0-2 and 1-2 threads at the image margin 4 (benchmarks/bench_test_spread.py --cases ood): unseen
    # scenes at most 0.14 of the bound, blank and noise at least 1.73 times it
    assert result.tto.reconstruction_error[len(scenes) :].min() > 1.3 * result.verdict.error_bound
    assert (result.verdict.novelty[: len(scenes)] == 0).all()


def test_a_box_outside_the_training_range_is_flagged_by_its_novelty(trained_run):
    """Training boxes span x, y in [0, 1]; one at x = y = 1.3 lies outside every place a training box was (novelty:
    a whole box's share of the image, counted twice since its red is a colour the demonstrations moved; the limit
    0.01)."""
    support = trained_run.calibration.support
    assert support is not None and support.limit == DEFAULT_NOVELTY_LIMIT
    outside, inside = render_scene(1.3, 1.3), render_scene(0.3, 0.6)
    result = predict(trained_run, [outside, inside])
    assert result.in_distribution.tolist() == [False, True]
    assert not result.verdict.novelty_ok[0] and result.verdict.novelty[1] == 0
    assert "novelty" in result.verdict.reason(0) and result.verdict.reason(1) == ""


def test_the_bound_is_checked_when_stored_and_read():
    with pytest.raises(ConfigError, match="margin"):
        SceneErrorBound((1e-3,), margin=0.0)
    with pytest.raises(ConfigError, match="finite"):
        SceneErrorBound((1e-3, float("nan")), 1.25)
    with pytest.raises(CheckpointError, match="scene_error_bound is malformed"):
        SceneErrorBound.from_dict({"leave_one_out": "x"}, "run/model.safetensors")
    bound = SceneErrorBound((1e-3, 2e-3), 1.5)
    assert SceneErrorBound.from_dict(bound.to_dict(), "here") == bound
    verdict = Verdict(np.array([1e-3, 3e-3, 3.1e-3, np.nan]), bound.bound)
    assert verdict.in_distribution.tolist() == [True, True, False, False]
    both = Verdict(np.array([1e-3, 1e-3, 9e-3]), bound.bound, np.array([0.0, 0.05, 0.05]), 0.01)
    assert both.in_distribution.tolist() == [True, False, False]
    assert both.reason(0) == "" and "novelty 0.05 above the limit 0.01" in both.reason(1) and "reconstruction" not in both.reason(1)
    assert "reconstruction error" in both.reason(2) and "novelty" in both.reason(2)
    assert both.entry(1) == {"novelty": 0.05, "in_distribution": False} and both.bounds() == {"scene_error_bound": bound.bound, "novelty_limit": 0.01}


@pytest.fixture(scope="module")
def cli_run(trained_run_dir, synthetic_train, synthetic_test, tmp_path_factory):
    root = tmp_path_factory.mktemp("ood")
    shutil.copytree(trained_run_dir, root / "run")
    write_dataset(synthetic_train, root / "train")
    rgb = scene_modality("rgb")
    rgb.write(synthetic_test.demos[5].scene, root / "unseen.png")
    rgb.write(odd_scenes(synthetic_test.demos[0].scene.shape)["noise"], root / "noise.png")
    return root


def test_predict_reports_the_flag_and_strict_refuses_flagged_scenes(cli_run, tmp_path, capsys):
    run, out = str(cli_run / "run"), tmp_path / "p.json"
    assert main(["predict", run, "--scene", str(cli_run / "unseen.png"), "--scene", str(cli_run / "noise.png"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "in distribution" in printed and "OUT OF DISTRIBUTION" in printed
    scenes = json.loads(out.read_text())["scenes"]
    assert [s["in_distribution"] for s in scenes] == [True, False] and scenes[0]["scene_error_bound"] > 0
    strict = tmp_path / "strict.csv"
    code = main(["predict", run, "--scene", str(cli_run / "unseen.png"), "--scene", str(cli_run / "noise.png"), "--out", str(strict), "--strict"])
    err = capsys.readouterr().err
    assert code == OUT_OF_DISTRIBUTION_EXIT and not strict.exists()
    assert "noise.png" in err and "unseen.png" not in err and "--strict" in err and "Traceback" not in err
    assert main(["predict", run, "--scene", str(cli_run / "unseen.png"), "--out", str(strict), "--strict"]) == 0
    header = strict.read_text().splitlines()[0].split(",")
    assert header[:4] == ["scene", "reconstruction_mse", "in_distribution", "t"]
    assert strict.read_text().splitlines()[1].split(",")[2] == "true"


def test_evaluate_reports_the_flag_per_scene(cli_run, tmp_path, capsys):
    report = tmp_path / "e.json"
    assert main(["evaluate", str(cli_run / "run"), "--data", str(cli_run / "train"), "--json", str(report)]) == 0
    assert "in distribution" in capsys.readouterr().out
    content = json.loads(report.read_text())
    assert content["out_of_distribution"] == 0 and all(d["in_distribution"] for d in content["demos"])


def test_calibrate_adds_the_bound_to_an_uncalibrated_run_and_strict_needs_it(cli_run, tmp_path, capsys):
    old = tmp_path / "old"
    shutil.copytree(cli_run / "run", old)
    _, tensors, meta = read_run(old)
    write_run(old, *without_calibration(tensors, meta))  # as trained before calibration
    model_tensors = without_calibration(tensors, meta)[0]
    scene = str(cli_run / "unseen.png")
    assert load_run(old).calibration is None
    assert main(["predict", str(old), "--scene", scene, "--out", str(tmp_path / "p.csv"), "--strict"]) == 2
    assert "nfmp calibrate" in capsys.readouterr().err and not (tmp_path / "p.csv").exists()
    assert main(["calibrate", str(old), "--data", str(cli_run / "train"), "--margin", "2", "--novelty-limit", "0.02"]) == 0
    assert "novelty limit 0.02" in capsys.readouterr().out
    calibrated, original = load_run(old).calibration, load_run(cli_run / "run").calibration
    assert calibrated.error.margin == 2.0 and calibrated.error.leave_one_out == original.error.leave_one_out
    assert calibrated.support.limit == 0.02
    assert (calibrated.support.low == original.support.low).all() and calibrated.support.least == original.support.least
    assert read_run(old)[1].keys() == tensors.keys() and all((read_run(old)[1][k] == tensors[k]).all() for k in tensors)
    assert all((read_run(old)[1][k] == v).all() for k, v in model_tensors.items())
    assert main(["predict", str(old), "--scene", scene, "--out", str(tmp_path / "p.csv"), "--strict"]) == 0
    # another dataset, a bad margin: refused with a message
    assert main(["calibrate", str(old), "--data", str(cli_run / "train"), "--margin", "-1"]) == 2
    assert "margin" in capsys.readouterr().err
    assert main(["calibrate", str(old), "--data", str(cli_run / "train"), "--novelty-limit", "nan"]) == 2
    assert "novelty limit" in capsys.readouterr().err


def test_an_object_of_a_colour_of_its_own_leaves_the_error_and_a_known_colour_does_not(trained_run):
    """A small patch of a colour no training image showed (a distractor) is foreign: the judged reconstruction error
    leaves its pixels and their neighbours out, so the scene is judged about like the scene without it. The same
    patch in the box's red is no foreign object: it stays in the error, and as a colour the demonstrations moved its
    new pixels count twice in the novelty and it adds more of the box's colour than any training image showed (the
    surplus), which flags it."""
    support = trained_run.calibration.support
    plain = render_scene(0.3, 0.6)
    foreign, known = plain.copy(), plain.copy()
    foreign[2:5, 26:29] = (20, 230, 40)  # green: no training image has it
    known[2:5, 26:29] = plain[plain[..., 0] > 200][0]  # the red of the box
    marked = support.foreign(np.stack([plain, foreign, known]))
    assert marked.shape == (3, 32 * 32) and marked[1].sum() == 25 and not marked[0].any() and not marked[2].any()
    result = predict(trained_run, [plain, foreign, known])
    judged, full, novelty = result.verdict.error, result.tto.reconstruction_error, result.verdict.novelty
    assert judged[0] == full[0] and judged[2] == full[2] and judged[1] < full[1]
    # over seeds 0-2 and 1-2 threads (benchmarks/bench_test_spread.py --cases ood-foreign): judged 0.91-1.04 times
    # the plain scene's judged error, full 1.34-2.00 times it
    assert judged[1] < 1.2 * judged[0] < full[1]
    assert novelty[2] >= 2 * novelty[1] and novelty[1] < support.limit < novelty[2]
    surplus = support.surplus(np.stack([plain, foreign, known]))
    assert surplus[0] == surplus[1] == 0 < surplus[2] <= 9 / 32**2
    assert result.in_distribution.tolist() == [True, True, False]


def test_a_scene_recorded_twice_is_left_out_with_its_twin(trained_run, synthetic_train):
    """Several right motions recorded as separate demos of one scene must not tighten the bound: each copy is left
    out together with the other (here training scene 1 replaced by a copy of scene 0), so both get the error of the
    scene fitted without either."""
    from nfmp.calibration import calibrate
    from nfmp.tto import test_time_optimise

    scenes = synthetic_train.scene_list()
    twice = calibrate(trained_run.model, [scenes[0], scenes[0], *scenes[2:]], trained_run.config.tto)
    without_both = test_time_optimise(trained_run.model, [scenes[0]], trained_run.config.tto, leave_out=[[0, 1]]).reconstruction_error[0]
    assert twice.error.leave_one_out[0] == twice.error.leave_one_out[1] == pytest.approx(without_both)
    assert twice.error.leave_one_out[2:] == trained_run.calibration.error.leave_one_out[2:]
