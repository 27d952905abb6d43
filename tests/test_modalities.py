"""Each built-in plug-in on its own: the ``rgb`` scene modality, the sample banks, the ``explicit`` motion
modality and the registries."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nfmp.config import ModelConfig, TrainConfig, preset, with_overrides
from nfmp.data import Trajectory
from nfmp.errors import ConfigError, DatasetError
from nfmp.fields import ALL_BANDS
from nfmp.model import NFMP, ModelSpec
from nfmp.motions import ExplicitMotion, motion_modality
from nfmp.scenes import GridBank, PointBank, scene_modality


@pytest.fixture
def rgb():
    return scene_modality("rgb")


def _images(count=3, height=6, width=5, seed=0):
    return list(np.random.default_rng(seed).integers(0, 256, size=(count, height, width, 3), dtype=np.uint8))


def test_rgb_files_round_trip_exactly(rgb, tmp_path):
    image = _images(1)[0]
    rgb.write(image, tmp_path / rgb.file_name)
    assert np.array_equal(rgb.read(tmp_path / rgb.file_name), image)
    with pytest.raises(DatasetError, match="does not exist"):
        rgb.read(tmp_path / "missing.png")
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match="unreadable image"):
        rgb.read(tmp_path / "broken.png")


def test_rgb_validation_says_what_is_wrong(rgb):
    with pytest.raises(DatasetError, match="uint8"):
        rgb.validate(np.zeros((4, 4, 3), np.float32), "scene")
    with pytest.raises(DatasetError, match=r"\(H, W, 3\)"):
        rgb.validate(np.zeros((4, 4), np.uint8), "scene")
    with pytest.raises(DatasetError, match="trained on 5x6"):
        rgb.check_compatible([np.zeros((4, 4, 3), np.uint8)], [6, 5, 3], "scenes")
    rgb.check_compatible(_images(2), [6, 5, 3], "scenes")


def test_rgb_bank_sampling_shapes_and_values(rgb):
    images = _images()
    bank = rgb.bank(images)
    assert isinstance(bank, GridBank) and len(bank) == 3
    coords, values = bank.sample(torch.tensor([2, 0]), 11, torch.Generator().manual_seed(0))
    assert coords.shape == (2, 11, 2) and values.shape == (2, 11, 3)
    # a sampled pixel's value is that pixel of that image
    row = int(round((float(coords[0, 0, 0]) + 0.5) * 6 - 0.5))
    col = int(round((float(coords[0, 0, 1]) + 0.5) * 5 - 0.5))
    np.testing.assert_allclose(values[0, 0].numpy(), images[2][row, col] / 255.0 - 0.5, atol=1e-6)
    everything, all_values = bank.everything(1)
    assert everything.shape == (1, 30, 2) and all_values.shape == (1, 30, 3)


def test_rgb_loss_is_zero_at_the_target_and_the_mean_squared_error_elsewhere(rgb):
    target = torch.rand(2, 7, 3) - 0.5
    assert torch.equal(rgb.loss(target, target), torch.zeros(2))
    torch.testing.assert_close(rgb.loss(target + 0.1, target), torch.full((2,), 0.01))


def test_rgb_export_renders_the_field_as_images(rgb):
    images = np.stack(_images(2))
    bank = rgb.bank(list(images))

    def field(coords):  # a "field" that looks the colours up exactly: export must give the images back
        index = ((coords + 0.5) * torch.tensor([6.0, 5.0]) - 0.5).round().long()
        return bank.values[:, index[:, 0] * 5 + index[:, 1]]

    assert np.array_equal(np.stack(rgb.export(field, [6, 5, 3])), images)
    assert np.array_equal(rgb.preview(images[0]), images[0])


def test_point_bank_holds_a_different_number_of_samples_per_scene():
    coords = [torch.full((n, 3), float(i)) for i, n in enumerate((5, 1, 200))]
    values = [torch.full((n, 1), 10.0 * i) for i, n in enumerate((5, 1, 200))]
    bank = PointBank(coords, values)
    assert len(bank) == 3
    sampled, sampled_values = bank.sample(torch.tensor([2, 1, 0, 2]), 64, torch.Generator().manual_seed(0))
    assert sampled.shape == (4, 64, 3) and sampled_values.shape == (4, 64, 1)
    for position, scene in enumerate((2, 1, 0, 2)):  # every sample comes from its own scene
        assert torch.all(sampled[position] == scene) and torch.all(sampled_values[position] == 10.0 * scene)
    everything, everything_values = bank.everything(2)
    assert everything.shape == (1, 200, 3) and everything_values.shape == (1, 200, 1)
    with pytest.raises(ValueError):
        PointBank([torch.zeros(0, 3)], [torch.zeros(0, 1)])


def _explicit(motion_dim=2):
    config = ModelConfig(embedding_dim=4)
    return ExplicitMotion(motion_dim, 4, config)


def test_explicit_targets_and_standardisation():
    field = _explicit()
    groups = [[Trajectory(np.full((10, 2), 1.0))], [Trajectory(np.full((7, 2), 3.0)), Trajectory(np.full((10, 2), 5.0))]]
    targets = field.prepare(groups, TrainConfig(trajectory_steps=8), torch.device("cpu"))
    assert targets.values.shape == (3, 8, 2) and targets.times.shape == (8,)
    assert [t.tolist() for t in targets.trajectories_of] == [[0], [1, 2]]
    np.testing.assert_allclose(field.mean.numpy(), [3.0, 3.0])
    rows, positions = targets.pairs(torch.tensor([1, 0]))
    assert rows.tolist() == [1, 2, 0] and positions.tolist() == [0, 0, 1]


def test_explicit_loss_is_zero_at_the_target_and_the_mean_over_every_trajectory():
    field = _explicit()
    with torch.no_grad():  # a field that outputs exactly 0 (standardised): the dataset mean at every time
        for generator in field.hyper.generators:
            generator.output.weight.zero_()
            generator.output.bias.zero_()
    constant = [[Trajectory(np.full((10, 2), 2.0))], [Trajectory(np.full((10, 2), 2.0))]]
    targets = field.prepare(constant, TrainConfig(trajectory_steps=10), torch.device("cpu"))
    z = torch.randn(2, 4)
    assert float(field.loss(z, targets, torch.arange(2), ALL_BANDS, torch.Generator()).detach()) == 0.0
    two = [[Trajectory(np.full((10, 2), 0.0)), Trajectory(np.full((10, 2), 2.0))]]
    targets = field.prepare(two, TrainConfig(trajectory_steps=10), torch.device("cpu"))  # mean 1, scale 1
    assert float(field.loss(z[:1], targets, torch.tensor([0]), ALL_BANDS, torch.Generator()).detach()) == pytest.approx(1.0)


def test_explicit_decode_gives_one_trajectory_with_cost_zero():
    field = _explicit(3)
    solutions = field.decode(torch.randn(4, 4), 25)
    assert len(solutions) == 4 and all(s.trajectories.shape == (1, 25, 3) and s.costs.tolist() == [0.0] for s in solutions)
    with pytest.raises(ConfigError, match="no init"):
        field.decode(torch.randn(1, 4), 25, init=np.zeros((1, 25, 3)))


def test_unknown_modalities_are_refused_with_the_known_ones():
    with pytest.raises(ConfigError, match="known: rgb"):
        scene_modality("lidar")
    with pytest.raises(ConfigError, match="known: explicit"):
        motion_modality("dmp")
    spec = ModelSpec(num_demos=9, coord_dim=2, value_dim=3, motion_dim=6)
    with pytest.raises(ConfigError, match="motion modality 'dmp'; known: explicit"):
        NFMP(with_overrides(preset("demo"), ["model.scene.name=rgb", "model.motion.name=dmp"]).model, spec)
    with pytest.raises(ConfigError, match="scene modality 'lidar'; known: rgb"):
        NFMP(with_overrides(preset("demo"), ["model.scene.name=lidar"]).model, spec)
