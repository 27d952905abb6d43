"""``--device cuda`` for train, predict, evaluate and the benchmark; run where PyTorch sees a CUDA GPU, skipped
(with the reason, ``pytest -ra`` prints it) everywhere else."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from nfmp.cli import main
from nfmp.data import write_dataset
from nfmp.data.synthetic import grid_dataset
from nfmp.predict import load_run, predict

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU here: torch.cuda.is_available() is False")

TINY = ["--set", "train.pixels_per_scene=256", "--set", "tto.steps=20", "--set", "tto.pixels_per_scene=256"]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("cuda")
    write_dataset(grid_dataset(3, size=16, steps=30), root / "train")
    write_dataset(grid_dataset(4, size=16, steps=30), root / "test")
    assert main(["train", str(root / "train"), "--out", str(root / "run"), "--steps", "200", "--quiet", "--device", "cuda", *TINY]) == 0
    return root


def test_a_run_trained_on_the_gpu_predicts_there_as_on_the_cpu(folders, tmp_path):
    scenes = grid_dataset(4, size=16, steps=30).scene_list()
    on_gpu, on_cpu = (predict(load_run(folders / "run", device), scenes, 30) for device in ("cuda", "cpu"))
    assert on_gpu.tto.embeddings.device.type == "cuda"
    # TTO's 20 Adam steps amplify the float differences between the two devices' kernels a little.
    np.testing.assert_allclose(on_gpu.trajectories, on_cpu.trajectories, atol=0.02)
    out = tmp_path / "predicted.npy"
    assert main(["predict", str(folders / "run"), "--scene", str(folders / "test" / "demo_000" / "scene.png"), "--out", str(out), "--steps", "30", "--device", "cuda"]) == 0
    assert np.load(out).shape == (1, 30, 3)


def test_evaluate_on_the_gpu(folders, tmp_path):
    out = tmp_path / "metrics.json"
    assert main(["evaluate", str(folders / "run"), "--data", str(folders / "test"), "--json", str(out), "--device", "cuda"]) == 0
    assert np.isfinite(json.loads(out.read_text())["joint_error_deg"])


def test_the_benchmark_runs_on_the_gpu(tmp_path):
    pytest.importorskip("pybullet")
    from nfmp.eval.benchmark import BenchmarkConfig, run_benchmark

    config = BenchmarkConfig(
        preset="tiny", tasks=("peg-in-hole",), methods=("nfmp", "tp-cnmp"), seeds=1, cnmp_steps=5, train_grid=2, test_grids=(3,),
        random_scenes=0, image_size=32, nfmp_overrides=("train.steps=10", "tto.steps=3", "tto.pixels_per_scene=64"),
    )
    report = run_benchmark(tmp_path, config, device="cuda", progress=False)
    assert "GPU" in report["machine"]
    assert np.isfinite(report["results"]["peg-in-hole"]["nfmp"]["test_3"]["seed_0"]["joint_error_deg"])
