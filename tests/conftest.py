"""Shared fixtures: a small synthetic task and one NFMP model trained on it once per test session."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from nfmp.config import Config, FieldConfig, HyperConfig, ModelConfig, TrainConfig, TTOConfig, preset, with_overrides
from nfmp.data.synthetic import grid_dataset
from nfmp.predict import load_run
from nfmp.train import train

torch.set_num_threads(2)

# The demo preset, shortened for tests: 32x32 scenes have 1024 pixels; in 1000 steps the embeddings need the
# larger learning rate to separate. Its TTO is the paper's (objective field), whose steps, samples and warm starts
# most TTO tests exercise; the blend objective (the default) has tests of its own (test_tto.py).
SMALL_CONFIG = with_overrides(
    preset("demo"),
    ["train.steps=1000", "train.pixels_per_scene=1024", "train.lr_embeddings=1e-3", "tto.steps=120", "tto.pixels_per_scene=1024",
     "tto.objective=field"],
)


def _tiny_config(steps: int = 6, **train_changes) -> Config:
    """A very small config for tests that only need the mechanics, not a good fit."""
    model = ModelConfig(
        embedding_dim=4,
        template=FieldConfig(16, 1, 2),
        deformation=FieldConfig(8, 1, 1),
        motion_field=FieldConfig(16, 1, 2),
        hyper=HyperConfig("fused", 8, 1),
    )
    return Config(
        preset="tiny",
        model=model,
        train=dataclasses.replace(TrainConfig(steps=steps, pixels_per_scene=64, checkpoint_every=3, trajectory_steps=20), **train_changes),
        tto=TTOConfig(steps=5, pixels_per_scene=64),
    )


@pytest.fixture(scope="session")
def tiny_config():
    """Builds a very small config: ``tiny_config(steps=6, **train_changes)``."""
    return _tiny_config


@pytest.fixture(scope="session")
def small_config() -> Config:
    """The config of the shared trained model (:data:`SMALL_CONFIG`)."""
    return SMALL_CONFIG


@pytest.fixture(scope="session")
def synthetic_train():
    return grid_dataset(3)


@pytest.fixture(scope="session")
def synthetic_test():
    return grid_dataset(4)


@pytest.fixture(scope="session")
def trained_run_dir(tmp_path_factory, synthetic_train) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "synthetic"
    train(synthetic_train, SMALL_CONFIG, run_dir, show_progress=False)
    return run_dir


@pytest.fixture(scope="session")
def trained_run(trained_run_dir):
    return load_run(trained_run_dir)


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance of 2 CPUs for the tests of one module (skipped without the cluster extra), shut down
    after them. So that a stuck Ray cannot hang CI, starting it may take at most 120 s and the module's tests
    together at most 900 s (then a TimeoutError fails the test that is running)."""
    import signal

    ray = pytest.importorskip("ray")

    def too_slow(signum, frame):
        raise TimeoutError("Ray did not answer in time")

    previous = signal.signal(signal.SIGALRM, too_slow)
    signal.alarm(120)
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        signal.alarm(900)
        yield ray
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        ray.shutdown()
