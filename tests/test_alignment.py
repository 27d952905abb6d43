"""``tto.align=reference``: a scene under another light, from a camera that moved a little, is brought back to the
training reference (:mod:`nfmp.scenes.alignment`)."""

import numpy as np
import pytest
from scipy import ndimage

from nfmp.config import preset, with_overrides
from nfmp.errors import ConfigError
from nfmp.scenes.alignment import align_images, cleaned, self_aligned
from nfmp.scenes.image_support import ImageSupport


def _scene(shift=(0.0, 0.0), gains=(1.0, 1.0, 1.0), size=64):
    """A smooth textured reference image (a robot and a table edge stand-in), shifted and re-lit, and its static mask."""
    rng = np.random.default_rng(0)
    texture = ndimage.gaussian_filter(rng.uniform(0, 1, (size, size, 3)), (2.0, 2.0, 0)) * 0.6 + 0.2
    texture[: size // 4] *= 0.5  # an edge across the image
    moved = ndimage.shift(texture, (*shift, 0.0), order=3, mode="nearest") * np.asarray(gains)
    static = np.ones((size, size), bool)
    static[24:40, 24:40] = False  # where the demonstrations moved things
    return (np.clip(texture, 0, 1) * 255).round().astype(np.uint8), (np.clip(moved, 0, 1) * 255).round().astype(np.uint8), static


@pytest.mark.parametrize("shift, gains", [((1.3, -0.7), (1.2, 0.9, 1.1)), ((-1.7, 1.4), (0.75, 0.8, 0.85)), ((0.0, 0.0), (1.0, 1.0, 1.0))])
def test_the_light_and_the_shift_are_recovered_and_undone(shift, gains):
    reference, image, static = _scene(shift, gains)
    image[28:36, 28:36] = (0, 0, 255)  # an object where things move: it must not pull the estimates
    aligned, found_gains, found_shift = align_images(image[None], reference, static)
    assert np.allclose(found_gains[0], gains, atol=0.02), found_gains
    assert np.allclose(found_shift[0], shift, atol=0.15), found_shift
    inner = static.copy()
    inner[:4], inner[-4:], inner[:, :4], inner[:, -4:] = False, False, False, False
    before = np.abs(image.astype(int) - reference)[inner].mean()
    after = np.abs(aligned[0].astype(int) - reference)[inner].mean()
    assert after < 2.5 and (before > 10 or shift == (0.0, 0.0)), (before, after)
    if shift == (0.0, 0.0):
        assert np.array_equal(aligned[0][static], image[static])  # nothing to undo: the image is left as it is


def test_bad_input_is_refused():
    reference, image, static = _scene()
    with pytest.raises(ConfigError, match="must be"):
        align_images(image, reference, static)
    with pytest.raises(ConfigError, match="fewer than 16 pixels"):
        align_images(image[None], reference, np.zeros_like(static))
    with pytest.raises(ConfigError, match="tto.align must be one of"):
        with_overrides(preset("demo"), ["tto.align=mirror"]).validate()
    assert with_overrides(preset("demo"), ["tto.align=reference"]).tto.align == "reference" and preset("demo").tto.align == "none"


def test_training_images_under_varying_light_give_the_support_of_one_light():
    """Demonstrations recorded under other lights and from a bumped camera are aligned before the support is fitted:
    the pixels no demonstration changed stay static, a shifted, re-lit in-range image is not new once aligned, and
    clutter on those pixels is put back as the reference shows it."""
    reference, _, static = _scene()
    training = []
    for k, (shift, gains) in enumerate([((0.0, 0.0), (1.0, 1.0, 1.0)), ((1.2, -0.8), (1.25, 1.2, 1.1)), ((-0.9, 0.6), (0.8, 0.85, 0.9))]):
        _, image, _ = _scene(shift, gains)
        image[26 + 4 * k : 30 + 4 * k, 28:36] = (0, 0, 255)  # the object the demonstrations moved
        training.append(image)
    assert np.array_equal(self_aligned(np.stack([reference, reference])), np.stack([reference, reference]))  # one light: untouched
    support = ImageSupport.fit(np.stack(training))
    assert support.region.sum() < 0.25 * support.region.size  # without the alignment every pixel changed
    _, test, _ = _scene((0.7, 1.1), (0.6, 0.65, 0.55))  # dimmer than the light slack of the colour ranges allows
    test[30:34, 28:36] = (0, 0, 255)
    test[2:6, 2:6] = (250, 20, 200)  # clutter where nothing moves
    aligned, seen = support.align([test])
    assert support.novelty(np.stack(aligned))[0] < support.limit < support.novelty(test[None])[0]
    assert np.abs(seen[0][2:6, 2:6].astype(int) - support.reference[2:6, 2:6]).max() < 10
    assert np.array_equal(cleaned(support.reference[None], support.reference, ~support.region, 0.1)[0], support.reference)


def test_a_run_trained_with_alignment_predicts_and_judges_aligned_scenes(tmp_path):
    from nfmp.data.synthetic import grid_dataset
    from nfmp.methods import NFMPMethod

    tiny = ["train.steps=5", "train.pixels_per_scene=64", "tto.steps=3", "tto.pixels_per_scene=64", "train.trajectory_steps=20"]
    dataset = grid_dataset(2)
    method = NFMPMethod(with_overrides(preset("demo"), [*tiny, "tto.align=reference"]))
    method.fit(dataset, tmp_path / "run", seed=0, show_progress=False)
    scenes = dataset.scene_list()[:2]
    brighter = [np.clip(scene.astype(int) * 1.2, 0, 255).astype(np.uint8) for scene in scenes]
    plain, lit = method.predict(scenes, None, 20), method.predict(brighter, None, 20)
    assert np.abs(lit.trajectories - plain.trajectories).max() < 0.02  # the light's gain is undone
    assert lit.verdict.in_distribution.all() and plain.verdict.in_distribution.all()
    method.run.calibration = None
    with pytest.raises(ConfigError, match="calibrated run"):
        method.predict(scenes, None, 20)


def test_chromaticity_ignores_the_shading_and_keeps_the_hue():
    import torch

    from nfmp.scenes.chromaticity import blend_values

    rng = np.random.default_rng(1)
    colours = torch.from_numpy(rng.uniform(0.1, 0.9, (1, 50, 3))).float()
    shaded = colours * torch.from_numpy(rng.uniform(0.6, 1.0, (1, 50, 1))).float()  # every pixel its own shading
    plain, dimmed = (blend_values(v - 0.5, "chromaticity", "rgb") for v in (colours, shaded))
    assert torch.allclose(plain, dimmed, atol=0.02) and not torch.allclose(plain[:, :25], plain[:, 25:], atol=0.02)
    assert torch.allclose(plain.sum(dim=-1), torch.zeros(1, 50), atol=1e-6)  # grey is 0
    assert blend_values(colours, "colour", "sdf") is colours
    with pytest.raises(ConfigError, match="RGB images"):
        blend_values(colours, "chromaticity", "sdf")
