"""The demonstrated region of training images and the novelty of new ones (:mod:`nfmp.scenes.image_support`)."""

from __future__ import annotations

import numpy as np
import pytest

from nfmp.errors import CheckpointError, ConfigError
from nfmp.ood import SUPPORT_PREFIX
from nfmp.scenes import scene_modality
from nfmp.scenes.image_support import ImageSupport

SIZE, SIDE = 64, 12


def _scene(row: int, col: int, side: int = SIDE, colour=(200, 40, 30)) -> np.ndarray:
    """A shaded grey table with a square of ``side`` pixels whose top-left corner is at (row, col)."""
    image = np.empty((SIZE, SIZE, 3), np.uint8)
    image[...] = (np.arange(SIZE)[:, None, None] // 4 + 110).astype(np.uint8)
    image[max(row, 0) : row + side, max(col, 0) : col + side] = colour
    return image


TRAINING = np.stack([_scene(r, c) for r in (20, 26, 32) for c in (20, 26, 32)])


def test_fit_finds_where_the_training_squares_were():
    support = ImageSupport.fit(TRAINING)
    # every square spans 12 px and they move by 12 px in each direction: the region is the 24 x 24 px block
    assert support.region[20:44, 20:44].all() and support.region.sum() == 24 * 24
    assert (support.reference == _scene(26, 26, side=0)).all()  # the median is the empty table
    assert support.unit == pytest.approx(SIDE * SIDE / SIZE**2)


def test_novelty_is_zero_in_range_near_one_for_a_square_outside_and_small_for_a_dot():
    support = ImageSupport.fit(TRAINING)
    in_range = [_scene(23, 29), _scene(32, 20)]
    outside = [_scene(0, 0), _scene(50, 2), _scene(20, 46)]  # wholly outside the 24 x 24 block
    straddling = _scene(20, 38)  # half of it outside
    dots = _scene(26, 26)
    dots[2:5, 2:5], dots[58:61, 58:61] = (255, 255, 255), (0, 0, 255)  # two 3x3 px distractors, apart
    novelty = support.novelty(np.stack([*in_range, *outside, straddling, dots]))
    assert novelty[:2].tolist() == [0.0, 0.0]
    assert novelty[2:5] == pytest.approx([1.0, 1.0, 1.0])
    assert novelty[5] == pytest.approx(0.5)
    assert novelty[6] == pytest.approx(9 / SIDE**2)  # the larger of the two dots, not their sum
    assert (novelty <= support.limit).tolist() == [True, True, False, False, False, False, True]


def test_a_scene_missing_what_every_demonstration_had_is_novel():
    support = ImageSupport.fit(TRAINING)
    assert support.least == pytest.approx(support.unit)  # every training square is whole
    empty, clipped = _scene(0, 0, side=0), _scene(20, 20)
    clipped[20:32, 26:32] = _scene(0, 0, side=0)[20:32, 26:32]  # half the square gone (as if it left the image)
    assert support.novelty(np.stack([empty, clipped])) == pytest.approx([1.0, 0.5])


def test_a_change_of_colour_within_the_tolerance_is_no_change():
    support = ImageSupport.fit(TRAINING)
    brighter = (_scene(26, 26).astype(int) + 25).clip(0, 255).astype(np.uint8)  # < 10 % of 255 everywhere
    darker = (_scene(26, 26).astype(int) - 40).clip(0, 255).astype(np.uint8)  # a global light change
    assert support.novelty(brighter[None]).tolist() == [0.0]
    assert support.novelty(darker[None])[0] > 10  # the whole table changed: far beyond any limit


def test_identical_training_images_have_no_support_and_a_line_of_change_still_works():
    assert ImageSupport.fit(np.stack([_scene(20, 20)] * 3)) is None
    # two training images that differ in one column only: a degenerate hull (a line)
    first, second = _scene(10, 10, side=0), _scene(10, 10, side=0)
    second[20:40, 30] = (255, 0, 0)
    support = ImageSupport.fit(np.stack([first, second, first]))
    assert support.region.sum() == 20 and support.region[20:40, 30].all()


def test_the_support_round_trips_through_its_state_and_refuses_damaged_ones():
    rgb = scene_modality("rgb")
    support = rgb.fit_support(list(TRAINING))
    tensors, meta = support.to_state(SUPPORT_PREFIX)
    back = rgb.restore_support(tensors, meta, SUPPORT_PREFIX, "run/model.safetensors")
    assert (back.reference == support.reference).all() and (back.region == support.region).all()
    assert (back.unit, back.least, back.limit) == (support.unit, support.least, support.limit)
    with pytest.raises(CheckpointError, match="model.safetensors.*scene support is malformed"):
        rgb.restore_support({}, meta, SUPPORT_PREFIX, "run/model.safetensors")
    with pytest.raises(CheckpointError, match="tolerance"):
        rgb.restore_support(tensors, meta | {"tolerance": 0.3}, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="uint8"):
        rgb.restore_support({k: v.float() for k, v in tensors.items()}, meta, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="malformed"):
        rgb.restore_support(tensors, meta | {"unit": float("nan")}, SUPPORT_PREFIX, "here")
    with pytest.raises(ConfigError, match="limit"):
        ImageSupport(support.reference, support.region, support.unit, support.least, limit=-1.0)
    with pytest.raises(ConfigError, match="least change"):
        ImageSupport(support.reference, support.region, support.unit, 2 * support.unit)
