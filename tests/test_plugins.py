"""A third-party scene modality and motion modality, defined and registered in this file alone, train and predict
through the public API and the command line: adding a modality needs no change to nfmp. The scene modality brings
its own option section (``model.scene.export_samples``), which a run folder keeps and gives back."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from nfmp.cli import main
from nfmp.config import SceneOptions, with_overrides
from nfmp.data import Demonstration, DemonstrationSet, Trajectory, load_dataset, write_dataset
from nfmp.errors import CheckpointError, DatasetError
from nfmp.methods import load_method
from nfmp.motions import MotionModality, MotionSolutions, register_motion_modality, unregister_motion_modality
from nfmp.scenes import PointBank, SceneModality, register_scene_modality, unregister_scene_modality
from nfmp.train import train


@dataclass(frozen=True)
class SignalOptions(SceneOptions):
    """``model.scene`` of the toy signal: a trained field is exported at ``export_samples`` positions."""

    name: str = "toy-signal"
    export_samples: int = 64

    def problems(self) -> list[str]:
        return [] if self.export_samples >= 2 else ["model.scene.export_samples must be at least 2"]


class SignalScenes(SceneModality):
    """A scene is a 1-D signal sampled anywhere: an ``(P, 2)`` float array of (position, value), any P."""

    name, coord_dim, value_dim, file_name = "toy-signal", 1, 1, "signal.npy"
    options = SignalOptions

    def read(self, path: Path) -> np.ndarray:
        if not Path(path).is_file():
            raise DatasetError(path, "signal file does not exist")
        return np.load(path, allow_pickle=False)

    def write(self, observation: np.ndarray, path: Path) -> None:
        np.save(path, observation, allow_pickle=False)

    def validate(self, observation, where: str) -> None:
        if not (isinstance(observation, np.ndarray) and observation.ndim == 2 and observation.shape[1] == 2):
            raise DatasetError(where, "a signal is a (P, 2) array of (position, value)")

    def signature(self, observation) -> list:
        return []  # any number of samples

    def bank(self, observations) -> PointBank:
        tensors = [torch.from_numpy(o).float() for o in observations]
        return PointBank([t[:, :1] for t in tensors], [t[:, 1:] for t in tensors])

    def loss(self, predicted, target):
        return ((predicted - target) ** 2).mean(dim=(1, 2))

    def export(self, field, signature) -> list[np.ndarray]:
        positions = torch.linspace(-0.5, 0.5, self.settings.export_samples).unsqueeze(1)
        values = field(positions)  # (M, export_samples, 1)
        return [np.concatenate([positions.numpy(), v.numpy()], axis=1) for v in values]


class LineMotion(MotionModality):
    """A motion is a straight line ``q(t) = a + b t`` whose (a, b) are a linear map of the embedding."""

    name = "toy-line"

    def __init__(self, motion_dim, embedding_dim, config) -> None:
        super().__init__(motion_dim, embedding_dim, config)
        self.head = nn.Linear(embedding_dim, 2 * motion_dim)

    @property
    def bands(self) -> int:
        return 0

    def _line(self, z, times):
        a, b = self.head(z).chunk(2, dim=-1)
        return a.unsqueeze(1) + b.unsqueeze(1) * times.view(1, -1, 1)

    def prepare(self, groups, train, device):
        steps = train.trajectory_steps
        return torch.from_numpy(np.stack([g[0].resampled(steps) for g in groups])).float().to(device)

    def loss(self, z, targets, scene_index, mask, generator):
        times = torch.linspace(0.0, 1.0, targets.shape[1])
        return ((self._line(z, times) - targets[scene_index]) ** 2).mean()

    def decode(self, z, steps, init=None):
        with torch.no_grad():
            lines = self._line(z, torch.linspace(0.0, 1.0, steps)).double().numpy()
        return [MotionSolutions(line[None], np.zeros(1)) for line in lines]


def _signal(centre: float, samples: int, seed: int) -> np.ndarray:
    positions = np.sort(np.random.default_rng(seed).uniform(-0.5, 0.5, samples))
    return np.stack([positions, np.exp(-(((positions - centre) / 0.15) ** 2))], axis=1)


@pytest.fixture
def registered():
    register_scene_modality(SignalScenes)
    register_motion_modality(LineMotion)
    yield
    unregister_scene_modality(SignalScenes.name)
    unregister_motion_modality(LineMotion.name)


CENTRES = (-0.3, -0.1, 0.1, 0.3)


def _dataset() -> DemonstrationSet:
    demos = [
        Demonstration(f"s{i}", _signal(c, 150 + 40 * i, i), [Trajectory(np.linspace(0.0, c, 30)[:, None])])
        for i, c in enumerate(CENTRES)
    ]
    return DemonstrationSet("toy-reach", "toy-signal", ["q"], "m", demos)


TOY_OPTIONS = ["model.scene.name=toy-signal", "model.scene.export_samples=48", "model.motion.name=toy-line", "train.lr_networks=3e-3", "train.lr_embeddings=1e-2", "tto.steps=60", "tto.lr=0.2", "train.trajectory_steps=30"]
UNSEEN = [_signal(c, 97, 100 + i) for i, c in enumerate(CENTRES)]  # other samples of the training signals


def train_toy(folder: Path, config) -> tuple[float, np.ndarray]:
    """Write the toy dataset, train on it with ``config`` (:data:`TOY_OPTIONS` applied), predict :data:`UNSEEN`:
    the final motion loss and the predictions ``(4, 30, 1)`` (also used by benchmarks/bench_test_spread.py)."""
    write_dataset(_dataset(), folder / "data")
    result = train(load_dataset(folder / "data"), with_overrides(config, TOY_OPTIONS), folder / "run", show_progress=False)
    return result.final_losses["motion"], load_method(folder / "run").predict(UNSEEN, None, 30).trajectories


def test_a_third_party_modality_trains_and_predicts_through_the_public_api(registered, tiny_config, tmp_path):
    motion_loss, predicted = train_toy(tmp_path, tiny_config(steps=400))
    assert (tmp_path / "data" / "s0" / "signal.npy").is_file() and len(load_dataset(tmp_path / "data").demos[3].scene) == 270
    assert load_method(tmp_path / "run").config.model.scene == SignalOptions(export_samples=48)  # the section round-trips
    assert json.loads((tmp_path / "run" / "run.json").read_text())["config"]["model"]["scene"] == {"name": "toy-signal", "export_samples": 48}
    assert motion_loss < 1e-3 and predicted.shape == (4, 30, 1)
    print("end points", predicted[:, -1, 0], "expected", CENTRES)
    np.testing.assert_allclose(predicted[:, -1, 0], CENTRES, atol=0.06)  # measured: at most 0.029 (BENCHMARKS.md)

    np.save(tmp_path / "new.npy", UNSEEN[3], allow_pickle=False)
    out = tmp_path / "prediction.json"
    assert main(["predict", str(tmp_path / "run"), "--scene", str(tmp_path / "new.npy"), "--out", str(out)]) == 0
    assert abs(json.loads(out.read_text())["trajectories"][0][-1][0] - 0.3) < 0.05
    assert main(["reconstruct", str(tmp_path / "run"), "--out", str(tmp_path / "renders")]) == 0
    assert np.load(tmp_path / "renders" / "s0.npy").shape == (48, 2)  # exported with the run's own option


def test_a_run_of_an_unregistered_modality_is_refused_by_name(registered, tiny_config, tmp_path):
    config = with_overrides(tiny_config(steps=2), ["model.motion.name=toy-line", "train.trajectory_steps=30"])
    train(_dataset(), config, tmp_path / "run", show_progress=False)
    unregister_scene_modality(SignalScenes.name)
    try:
        with pytest.raises(CheckpointError, match="toy-signal"):
            load_method(tmp_path / "run")
    finally:
        register_scene_modality(SignalScenes)
