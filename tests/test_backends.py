"""The Ray backend against the local one: a tiny benchmark and a tiny sweep on a local Ray instance of 2 CPUs give
the numbers the local backend gives (one torch thread per run on both), and finished runs are not resubmitted."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys

import pytest

from nfmp.data import load_dataset, write_dataset
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import ConfigError, DatasetError
from nfmp.eval.backends import Backend, Unit, run_units
from nfmp.eval.benchmark import BenchmarkConfig, run_benchmark
from nfmp.eval.sweep import SweepConfig, run_sweep

TINY_NFMP = (
    "train.steps=4", "train.pixels_per_scene=64", "train.checkpoint_every=4", "tto.steps=2", "tto.pixels_per_scene=64",
    "model.template.hidden_width=16", "model.motion_field.hidden_width=16", "model.deformation.hidden_width=8", "model.hyper.hidden_width=8",
)
SCORES = ("joint_error_deg", "joint_mae_deg", "success_rate")
"""What must be identical across backends (the seconds are not)."""


def _evaluations(out, runs: list[str]) -> dict:
    """``run -> set -> scores`` of :data:`SCORES` from each run's ``evaluation.json``."""
    return {
        run: {s: {k: v for k, v in scores.items() if k in SCORES} for s, scores in json.loads((out / "runs" / run / "evaluation.json").read_text()).items()}
        for run in runs
    }


def test_backend_options_are_checked(monkeypatch):
    for backend, message in [
        (Backend("slurm"), "unknown backend 'slurm'"),
        (Backend(jobs=0), "jobs must be >= 1"),
        (Backend("ray", threads=0), "threads must be >= 1"),
        (Backend(address="auto"), "use it with --backend ray"),
    ]:
        with pytest.raises(ConfigError, match=message):
            backend.validate()
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ConfigError, match=r"pip install 'nfmp\[cluster\]'"):
        run_units([None], Backend("ray"))


def test_benchmark_on_ray_matches_local(tmp_path, ray_instance):
    pytest.importorskip("pybullet")
    config = BenchmarkConfig(
        preset="tiny", tasks=("peg-in-hole",), methods=("nfmp", "nearest"), seeds=1, nfmp_overrides=TINY_NFMP,
        train_grid=2, test_grids=(), random_scenes=2, image_size=32,
    )
    local = run_benchmark(tmp_path / "local", config, progress=False, backend=Backend(threads=1))
    shutil.copytree(tmp_path / "local" / "data", tmp_path / "ray" / "data")  # the same datasets, generated once
    on_ray = run_benchmark(tmp_path / "ray", config, progress=False, backend=Backend("ray", jobs=2))
    runs = ["peg-in-hole/nfmp/seed_0", "peg-in-hole/nearest/seed_0"]
    assert _evaluations(tmp_path / "ray", runs) == _evaluations(tmp_path / "local", runs)
    assert on_ray["summary"]["peg-in-hole"]["nfmp"]["train_2"]["joint_error_deg"] == local["summary"]["peg-in-hole"]["nfmp"]["train_2"]["joint_error_deg"]
    assert on_ray["backend"]["kind"] == "ray" and on_ray["backend"]["threads"] == 1
    assert "runs as Ray tasks on a local Ray instance of 2 CPUs" in (tmp_path / "ray" / "table.md").read_text()
    assert not list((tmp_path / "ray" / "runs").rglob("*.partial"))


def test_sweep_on_ray_matches_local_and_is_not_resubmitted(tmp_path, ray_instance, capsys):
    write_dataset(grid_dataset(3), tmp_path / "train")
    write_dataset(grid_dataset(2), tmp_path / "test")
    sweep = SweepConfig(tmp_path / "train", tmp_path / "test", ("train.lr_networks=0.001,0.003",), seeds=1, overrides=(*TINY_NFMP, "train.trajectory_steps=20"))
    local = run_sweep(tmp_path / "local", sweep, progress=False, backend=Backend(threads=1))
    on_ray = run_sweep(tmp_path / "ray", sweep, backend=Backend("ray", jobs=2))
    assert "[2/2] train.lr_networks=" in capsys.readouterr().out
    runs = [f"{row['id']}/seed_0" for row in local["combinations"]]
    assert [row["id"] for row in on_ray["combinations"]] == [row["id"] for row in local["combinations"]]  # the same order
    assert _evaluations(tmp_path / "ray", runs) == _evaluations(tmp_path / "local", runs)
    assert (tmp_path / "ray" / "best_config.json").read_text() == (tmp_path / "local" / "best_config.json").read_text()
    # A finished run is not sent to Ray again.
    model = tmp_path / "ray" / "runs" / on_ray["best"] / "seed_0" / "model.safetensors"
    written = model.stat().st_mtime_ns
    again = run_sweep(tmp_path / "ray", dataclasses.replace(sweep), backend=Backend("ray", jobs=2))
    assert model.stat().st_mtime_ns == written and "[1/" not in capsys.readouterr().out
    assert again["best"] == on_ray["best"]


def test_an_error_in_a_ray_task_reaches_the_caller(tmp_path, ray_instance):
    unit = Unit(lambda inputs, output: load_dataset(output / "missing"), (), {}, tmp_path / "out", "fails")
    with pytest.raises(DatasetError, match="dataset folder does not exist"):
        run_units([unit], Backend("ray"), progress=False)
    assert not (tmp_path / "out").exists()
