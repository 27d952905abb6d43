"""NFMP behind the Method interface, ``nfmp train --method``, and the generalisation benchmark end to end on a tiny
configuration (peg-in-hole, 2x2 training grid, 3x3 test grid, 2 random scenes, 32 px, a few training steps)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from nfmp.cli import main
from nfmp.config import preset, with_overrides
from nfmp.data import write_dataset
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import ConfigError
from nfmp.eval.backends import Backend
from nfmp.eval.benchmark import METRICS, BenchmarkConfig, run_benchmark
from nfmp.methods import METHODS, TPCNMP, NFMPMethod, load_method
from nfmp.predict import load_run

TINY_NFMP = ("train.steps=10", "train.pixels_per_scene=64", "train.checkpoint_every=5", "tto.steps=3", "tto.pixels_per_scene=64")


@pytest.fixture(scope="module")
def nfmp_run(tmp_path_factory):
    """A tiny NFMP fitted with seed 3 on the synthetic 3x3 grid: ``(method, run_dir)``."""
    run_dir = tmp_path_factory.mktemp("nfmp") / "run"
    method = NFMPMethod(with_overrides(preset("demo"), [*TINY_NFMP, "train.trajectory_steps=20"]))
    method.fit(grid_dataset(3), run_dir, seed=3, show_progress=False)
    return method, run_dir


def test_nfmp_is_registered_with_its_presets():
    assert METHODS["nfmp"] is NFMPMethod
    assert NFMPMethod.from_preset("official").config == preset("official")
    with pytest.raises(ConfigError, match="demo, paper, official"):
        NFMPMethod.from_preset("tiny")


def test_nfmp_method_round_trips_through_load_method(nfmp_run, tmp_path):
    method, run_dir = nfmp_run
    scenes = grid_dataset(4).scenes()
    expected = method.predict(scenes, None, 30).trajectories
    assert expected.shape == (16, 30, 3) and expected.dtype == np.float64
    loaded = load_method(run_dir)
    assert isinstance(loaded, NFMPMethod) and loaded.config == method.config and loaded.config.train.seed == 3
    assert loaded.training["seed"] == 3 and loaded.training["steps"] == 10 and loaded.training["seconds"] > 0
    np.testing.assert_array_equal(loaded.predict(scenes, None, 30).trajectories, expected)
    loaded.save(tmp_path / "copy")
    np.testing.assert_array_equal(load_method(tmp_path / "copy").predict(scenes, None, 30).trajectories, expected)
    # The folder stays an ordinary NFMP run for nfmp predict / evaluate.
    run = load_run(tmp_path / "copy")
    assert run.config == method.config and run.dataset == method.dataset
    assert json.loads((run_dir / "run.json").read_text())["method"] == "nfmp"


@pytest.fixture(scope="module")
def train_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli") / "train"
    write_dataset(grid_dataset(3), folder)
    return folder


@pytest.mark.parametrize(("method", "steps", "trained"), [("tp-interp", None, 0), ("nearest", None, 0), ("tp-cnmp", 20, 20), ("c-cnmp", 3, 3)])
def test_train_command_fits_baselines(train_folder, tmp_path, capsys, method, steps, trained):
    extra = [] if steps is None else ["--steps", str(steps)]
    assert main(["train", str(train_folder), "--out", str(tmp_path / "run"), "--method", method, "--seed", "1", "--quiet", *extra]) == 0
    assert f"fitted {method}" in capsys.readouterr().out
    fitted = load_method(tmp_path / "run")
    assert fitted.name == method and fitted.training["steps"] == trained
    assert fitted.predict(grid_dataset(4).scenes(), grid_dataset(4).task_parameter_matrix(), 50).trajectories.shape == (16, 50, 3)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--method", "gp"], "unknown method 'gp'; known: tp-cnmp"),
        (["--method", "tp-cnmp", "--set", "train.steps=3"], "unknown option 'train.steps': CNMPConfig has preset"),
        (["--method", "nearest", "--set", "motion_space=tool"], "unknown option 'motion_space': NearestConfig has"),
        (["--method", "tp-cnmp", "--resume"], "--resume is for nfmp only"),
        (["--method", "tp-cnmp", "--preset", "official"], "choose one of demo, paper"),
        (["--method", "nearest", "--steps", "5"], "takes no --steps"),
    ],
)
def test_train_command_refuses_bad_method_options(train_folder, tmp_path, capsys, extra, message):
    assert main(["train", str(train_folder), "--out", str(tmp_path / "run"), *extra]) == 2
    assert message in capsys.readouterr().err


def _tiny_benchmark(**changes) -> BenchmarkConfig:
    tiny = BenchmarkConfig(
        preset="tiny", tasks=("peg-in-hole",), seeds=1, nfmp_overrides=TINY_NFMP, cnmp_steps=5,
        train_grid=2, test_grids=(3,), random_scenes=2, image_size=32,
    )
    return dataclasses.replace(tiny, **changes)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"tasks": ("juggling",)}, "choose from peg-in-hole, wall-avoidance"),
        ({"methods": ("nfmp", "gp")}, "choose from .*tp-cnmp"),
        ({"method_preset": "official"}, "choose one of demo, paper"),
        ({"nfmp_overrides": ("train.nope=1",)}, "unknown option"),
        ({"seeds": 0}, "seeds must be >= 1"),
        ({"methods": ("nearest",), "nfmp_overrides": ("diffusion_steps=20000",)}, "unknown option 'diffusion_steps'"),
        ({"methods": ("nfmp",), "cnmp_overrides": ("motion_spaces=recorded",)}, "unknown option 'motion_spaces'"),
        ({"methods": ("nfmp",), "diffusion_overrides": ("stepz=9",)}, "unknown option 'stepz'"),
    ],
)
def test_benchmark_config_refuses_unknown_names(changes, message):
    with pytest.raises(ConfigError, match=message):
        _tiny_benchmark(**changes).validate()


def test_benchmark_command_reports_config_errors(tmp_path, capsys):
    assert main(["benchmark", "generalisation", "--out", str(tmp_path), "--tasks", "juggling"]) == 2
    assert "unknown or no task(s) ['juggling']" in capsys.readouterr().err
    assert main(["benchmark", "generalisation", "--out", str(tmp_path), "--set", "train.colour=red"]) == 2
    assert "unknown option 'train.colour'" in capsys.readouterr().err
    assert main(["benchmark", "generalisation", "--out", str(tmp_path), "--methods", "nearest,diffusion-policy", "--diffusion-set", "steps=0"]) == 2
    assert "steps and batch_size must be >= 1" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_precision_the_machine_lacks_is_refused_before_anything_is_generated(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("nfmp.device._cpu_flags_and_model", lambda: ({"avx2"}, "Test CPU"))
    assert main(["benchmark", "generalisation", "--out", str(tmp_path / "b"), "--quick", "--set", "tto.precision=bf16"]) == 2
    assert "tto.precision=bf16 was asked for, but the CPU (Test CPU) has neither" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_benchmark_runs_end_to_end_and_continues(tmp_path, monkeypatch):
    pytest.importorskip("pybullet")
    config = _tiny_benchmark()
    report = run_benchmark(tmp_path, config, progress=False)
    sets = ["train_2", "test_3", "random_2"]
    assert list(report["sets"]["peg-in-hole"]) == sets
    assert report["sets"]["peg-in-hole"]["train_2"]["kind"] == "reconstruction"
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["results"].keys() == {"peg-in-hole"}
    for method in config.methods:
        for name in sets:
            seed = saved["results"]["peg-in-hole"][method][name]["seed_0"]
            assert set(seed) == set(METRICS) and 0.0 <= seed["success_rate"] <= 1.0
            assert saved["summary"]["peg-in-hole"][method][name]["joint_error_deg"]["n"] == 1
    # The reference methods reproduce their training demos exactly, and those replay successfully.
    for method in ("nearest", "tp-interp"):
        train = saved["results"]["peg-in-hole"][method]["train_2"]["seed_0"]
        assert train["joint_error_deg"] < 1e-6 and train["success_rate"] == 1.0
    table = (tmp_path / "table.md").read_text()
    assert "train 2×2 (reconstruction)" in table and "test 3×3" in table and "random 2" in table
    assert all(label in table for label in ("NFMP", "TP-CNMP", "C-CNMP", "nearest demo", "TP-interp"))
    assert "10 training steps" in table and "5 steps at lr" in table and "Wall time" in table
    assert (
        "TTO by the centroid of the pixels that changed against the training images' median where one object moved in every training image, "
        "else by the blend of the training embeddings' renders (blurred by 0.16 of the image side), the motion the same blend of their decoded "
        "motions, on images; else 3 TTO steps"
    ) in table
    for figure in ("peg-in-hole_scenes.png", "peg-in-hole_trajectories.png", "joint_error.png"):
        assert (tmp_path / "figures" / figure).stat().st_size > 0

    # Run again in two worker processes: every run and score is reused, the new seeds are fitted in the workers
    # and match a run in this process (the deterministic nearest demo keeps its one seed); other settings are refused.
    model = tmp_path / "runs" / "peg-in-hole" / "nfmp" / "seed_0" / "model.safetensors"
    written = model.stat().st_mtime_ns
    more_seeds = dataclasses.replace(config, seeds=3, methods=("nfmp", "tp-cnmp", "nearest"))
    again = run_benchmark(tmp_path, more_seeds, progress=False, backend=Backend(jobs=2))
    table = (tmp_path / "table.md").read_text()
    assert model.stat().st_mtime_ns == written and again["backend"]["jobs"] == 2 and "2 parallel worker processes" in table
    assert again["results"]["peg-in-hole"]["nearest"]["test_3"].keys() == {"seed_0"}
    assert not (tmp_path / "runs" / "peg-in-hole" / "nearest" / "seed_1").exists()
    assert "fitted and scored once, as their fit ignores the seed: nearest demo" in table
    first = again["results"]["peg-in-hole"]["nfmp"]["test_3"]
    assert first["seed_0"] == saved["results"]["peg-in-hole"]["nfmp"]["test_3"]["seed_0"] and {"seed_1", "seed_2"} <= first.keys()
    alone = run_benchmark(tmp_path / "alone", dataclasses.replace(more_seeds, seeds=2, methods=("tp-cnmp",)), progress=False)
    worker_scores = again["results"]["peg-in-hole"]["tp-cnmp"]["test_3"]["seed_1"]
    assert alone["results"]["peg-in-hole"]["tp-cnmp"]["test_3"]["seed_1"]["joint_error_deg"] == pytest.approx(worker_scores["joint_error_deg"], rel=1e-4)
    with pytest.raises(ConfigError, match="jobs must be >= 1"):
        run_benchmark(tmp_path, config, progress=False, backend=Backend(jobs=0))
    # A run fitted with another config (here: a preset changed since) is refused, not silently reused.
    monkeypatch.setattr(TPCNMP, "presets", {**TPCNMP.presets, "demo": dataclasses.replace(TPCNMP.presets["demo"], lr=5e-4)})
    with pytest.raises(ConfigError, match="fitted with another tp-cnmp config"):
        run_benchmark(tmp_path, dataclasses.replace(config, methods=("tp-cnmp",)), progress=False)
    with pytest.raises(ConfigError, match="other settings \\(image_size\\)"):
        run_benchmark(tmp_path, dataclasses.replace(config, image_size=48), progress=False)


def test_the_fits_of_the_multi_valued_and_surface_tasks_run_on_the_backend_costliest_first(tmp_path, monkeypatch):
    """Tasks C and D fit their runs on the benchmark's backend (worker processes with ``--jobs``) before they are
    scored here; a finished run is left out. The simulator's sets are replaced by synthetic ones of the same
    modalities, and the scoring that would follow is not run."""
    from nfmp.data.synthetic import grid_points, surface_dataset
    from nfmp.eval import benchmark, multi_valued, surface
    from nfmp.eval.backends import run_units
    from nfmp.eval.runner import fit_unit

    images, surfaces = grid_dataset(3, sides=(0, 1)), surface_dataset(grid_points(2), near=300, uniform=100)
    for task, first, dataset in (("pick-place-wall", "train_3", images), ("tilted-box", "train", surfaces)):
        write_dataset(dataset, tmp_path / "data" / task / first)
    monkeypatch.setattr(multi_valued, "generated_sets", lambda out, task, sets, size, progress: {"train_3": images})
    monkeypatch.setattr(surface, "generated_sets", lambda out, task, sets, size, progress: {"train": surfaces})
    finished = tmp_path / "runs" / "pick-place-wall" / "nfmp-explicit" / "seed_1" / "model.safetensors"
    finished.parent.mkdir(parents=True)
    finished.write_bytes(b"")
    submitted = []

    def capture(units, backend, progress):
        submitted.extend(units)
        raise InterruptedError

    monkeypatch.setattr(benchmark, "run_units", capture)
    config = BenchmarkConfig(
        tasks=("pick-place-wall", "tilted-box"), methods=("nfmp", "diffusion-policy", "diffusion-policy-3d"), seeds=2, diffusion_steps=2, image_size=32
    )
    with pytest.raises(InterruptedError):
        run_benchmark(tmp_path, config, progress=False, backend=Backend(jobs=2))
    assert [unit.label for unit in submitted] == [
        "pick-place-wall nfmp-implicit seed 0", "pick-place-wall nfmp-implicit seed 1", "pick-place-wall nfmp-explicit seed 0",
        "tilted-box nfmp seed 0", "tilted-box nfmp seed 1",
        "pick-place-wall diffusion-policy seed 0", "pick-place-wall diffusion-policy seed 1",
        "tilted-box diffusion-policy-3d seed 0", "tilted-box diffusion-policy-3d seed 1",
    ]  # fmt: skip
    assert all(unit.function is fit_unit for unit in submitted)
    diffusion = [unit for unit in submitted if "diffusion" in unit.label]
    assert [unit.inputs["train"].name for unit in diffusion] == ["train_3", "train_3", "train", "train"]
    assert all(unit.args[0].config.steps == 2 for unit in diffusion)
    assert submitted[0].args[0].config.model.motion.name == "implicit" and submitted[2].args[0].config.model.motion.name == "explicit"
    # the two image-policy fits, for real, in two worker processes
    run_units(diffusion[:2], Backend(jobs=2), progress=False)
    runs = [load_method(unit.output) for unit in diffusion[:2]]
    assert [run.training["steps"] for run in runs] == [2, 2] and [run.training["seed"] for run in runs] == [0, 1]
