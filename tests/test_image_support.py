"""The colour range and demonstrated region of training images and the novelty of new ones (:mod:`nfmp.scenes.image_support`)."""

from __future__ import annotations

import numpy as np
import pytest

from nfmp.errors import CheckpointError, ConfigError
from nfmp.ood import SUPPORT_PREFIX
from nfmp.scenes import scene_modality
from nfmp.scenes.image_support import SURPLUS_WEIGHT, ImageSupport

SIZE, SIDE = 64, 12


def _scene(row: int, col: int, side: int = SIDE, colour=(200, 40, 30)) -> np.ndarray:
    """A shaded grey table with a square of ``side`` pixels whose top-left corner is at (row, col)."""
    image = np.empty((SIZE, SIZE, 3), np.uint8)
    image[...] = (np.arange(SIZE)[:, None, None] // 4 + 110).astype(np.uint8)
    image[max(row, 0) : row + side, max(col, 0) : col + side] = colour
    return image


TRAINING = np.stack([_scene(r, c) for r in (20, 26, 32) for c in (20, 26, 32)])


SQUARE = SIDE * SIDE / SIZE**2
"""The share of the image one square covers."""


def test_fit_finds_where_the_training_squares_were_and_what_colours_each_pixel_showed():
    support = ImageSupport.fit(TRAINING)
    # every square spans 12 px and they move by 12 px in each direction: the region is the 24 x 24 px block
    assert support.region[20:44, 20:44].all() and support.region.sum() == 24 * 24
    table = _scene(26, 26, side=0)
    assert (support.reference == table).all()  # the median is the empty table
    assert (support.low[~support.region] == table[~support.region]).all() and (support.high[~support.region] == table[~support.region]).all()
    assert (support.low[support.region][:, 1] == 40).all() and (support.high[support.region][:, 0] == 200).all()  # red and grey in the block
    assert support.least == pytest.approx(SQUARE)


def test_novelty_is_zero_in_range_the_share_of_a_square_outside_and_small_for_a_dot():
    support = ImageSupport.fit(TRAINING)
    in_range = [_scene(23, 29), _scene(32, 20)]
    outside = [_scene(0, 0), _scene(50, 2), _scene(20, 46)]  # wholly outside the 24 x 24 block
    straddling = _scene(20, 38)  # half of it outside
    dots = _scene(26, 26)
    dots[2:5, 2:5], dots[58:61, 58:61] = (255, 255, 255), (0, 0, 255)  # two 3x3 px distractors, apart
    novelty = support.novelty(np.stack([*in_range, *outside, straddling, dots]))
    assert novelty[:2].tolist() == [0.0, 0.0]
    # the square is red, a colour the demonstrations moved: its new pixels count twice (MOVED_WEIGHT)
    assert novelty[2:5] == pytest.approx([2 * SQUARE] * 3)
    assert novelty[5] == pytest.approx(SQUARE)
    assert novelty[6] == pytest.approx(9 / SIZE**2)  # the larger of the two dots (colours of their own: once), not their sum
    assert (novelty <= support.limit).tolist() == [True, True, False, False, False, False, True]


def test_a_new_colour_inside_the_region_counts_when_solid_not_as_a_thin_strip():
    """The demonstrated region saw red and grey only: a green square there is new (the wall task's gap moved beyond
    its range shows the background where the wall always stood); a 2 px strip of green is what an object's edge
    between two training positions paints, and does not count inside the region (outside it does)."""
    support = ImageSupport.fit(TRAINING)
    green = _scene(26, 26, colour=(30, 200, 40))
    strip_inside, strip_outside = _scene(26, 26), _scene(26, 26)
    strip_inside[30:32, 20:44] = (30, 200, 40)
    strip_outside[4:6, 10:34] = (30, 200, 40)
    novelty = support.novelty(np.stack([green, strip_inside, strip_outside]))
    assert novelty == pytest.approx([SQUARE, 0.0, 48 / SIZE**2])
    assert (novelty > support.limit).tolist() == [True, False, True]


def test_a_scene_missing_what_every_demonstration_had_is_novel():
    support = ImageSupport.fit(TRAINING)
    empty, clipped = _scene(0, 0, side=0), _scene(20, 20)
    clipped[20:32, 26:32] = _scene(0, 0, side=0)[20:32, 26:32]  # half the square gone (as if it left the image)
    assert support.novelty(np.stack([empty, clipped])) == pytest.approx([SQUARE, SQUARE / 2])


def test_a_change_of_colour_within_the_tolerance_is_no_change():
    """Within 10 % of the full scale, or that and 15 % of a colour's own value (LIGHT_SLACK: a face shaded by a light
    from another direction), a colour is no change; a table 60 levels darker is new everywhere."""
    support = ImageSupport.fit(TRAINING)
    brighter = (_scene(26, 26).astype(int) + 25).clip(0, 255).astype(np.uint8)  # < 10 % of 255 everywhere
    # the grey table (110-125, the same in every training image) 40 levels darker: past 10 % of 255 (25.5), within
    # that and 15 % of its value (42-44)
    shaded = _scene(26, 26)
    shaded[(shaded != (200, 40, 30)).any(axis=-1)] -= 40
    darker = (_scene(26, 26).astype(int) - 60).clip(0, 255).astype(np.uint8)  # a global light change
    assert support.novelty(np.stack([brighter, shaded])).tolist() == [0.0, 0.0]
    assert support.novelty(darker[None])[0] > 0.5  # the table changed: far beyond any limit


WALL = (60, 90, 160)
"""The blue of the wall blocks of :func:`_wall` (its chromaticity far from the grey table's)."""


def _wall(blocks: int, col: int, light: float = 1.0) -> np.ndarray:
    """The table of :func:`_scene` with its red square at (40, ``col``) and a wall of ``blocks`` blocks (12 px wide,
    2 px high) downwards from row 10 at column ``col``, under a light ``light`` times as bright."""
    image = _scene(40, col)
    image[10 : 10 + 2 * blocks, col : col + SIDE] = WALL
    return (image * light).clip(0, 255).astype(np.uint8)


def test_more_of_a_demonstrated_colour_than_any_demonstration_showed_is_novel():
    """Walls of 1, 3 and 5 blocks at three places: a wall of 2 or 4 blocks between them is in range; one of 6 blocks
    shows a block more of the wall's colour than any demonstration did (the surplus, counting SURPLUS_WEIGHT times:
    the block's flat pixels, the wall's one-pixel rim at its sides left out as an edge), while its end, a thin strip inside the demonstrated region, is no new patch; a distractor of a colour of its own
    adds no surplus, nor does a scene under a brighter light once aligned."""
    support = ImageSupport.fit(np.stack([_wall(blocks, col) for blocks in (1, 3, 5) for col in (20, 32, 44)]))
    block = 2 * (SIDE - 2) / SIZE**2
    dotted = _wall(3, 32)
    dotted[2:6, 4:8] = (240, 240, 40)
    scenes = np.stack([_wall(2, 26), _wall(4, 38), _wall(6, 32), dotted])
    surplus = support.surplus(scenes)
    assert surplus.tolist()[:2] == [0.0, 0.0] and surplus[2] == pytest.approx(block) and surplus[3] == 0.0
    novelty = support.novelty(scenes)
    assert novelty[2] == pytest.approx(SURPLUS_WEIGHT * block) and (novelty > support.limit).tolist() == [False, False, True, False]
    aligned = np.stack(support.align([_wall(4, 38, light=1.2)])[0])
    assert support.surplus(aligned).tolist() == [0.0]


def test_identical_training_images_have_no_support_and_a_line_of_change_still_works():
    assert ImageSupport.fit(np.stack([_scene(20, 20)] * 3)) is None
    # two training images that differ in one column only: a degenerate hull (a line)
    first, second = _scene(10, 10, side=0), _scene(10, 10, side=0)
    second[20:40, 30] = (255, 0, 0)
    support = ImageSupport.fit(np.stack([first, second, first]))
    assert support.region.sum() == 20 and support.region[20:40, 30].all()
    assert support.novelty(np.stack([first, second])).tolist() == [0.0, 0.0]


def test_the_support_round_trips_through_its_state_and_refuses_damaged_or_earlier_ones():
    rgb = scene_modality("rgb")
    support = rgb.fit_support(list(TRAINING))
    tensors, meta = support.to_state(SUPPORT_PREFIX)
    back = rgb.restore_support(tensors, meta, SUPPORT_PREFIX, "run/model.safetensors")
    for name in ("low", "high", "reference", "region", "palette", "moved", "ceiling"):
        assert (getattr(back, name) == getattr(support, name)).all()
    assert (back.least, back.limit) == (support.least, support.limit)
    with pytest.raises(CheckpointError, match="surplus_weight"):
        rgb.restore_support(tensors, meta | {"surplus_weight": 3.0}, SUPPORT_PREFIX, "here")
    with pytest.raises(ConfigError, match="ceiling"):
        ImageSupport(support.low, support.high, support.reference, support.region, support.least, support.palette, support.moved, support.ceiling * 2)
    # a ceiling counted before the surplus left edges out: refit
    earlier = {k: v for k, v in meta.items() if k != "flat"}
    with pytest.raises(CheckpointError, match="ceiling is from an earlier version.*nfmp calibrate"):
        rgb.restore_support(tensors, earlier, SUPPORT_PREFIX, "here")
    # a support stored before nfmp had a ceiling: no surplus
    older = rgb.restore_support({k: v for k, v in tensors.items() if not k.endswith("ceiling")}, meta, SUPPORT_PREFIX, "here")
    assert older.ceiling is None and older.surplus(TRAINING[:2]).tolist() == [0.0, 0.0]
    with pytest.raises(CheckpointError, match="model.safetensors.*scene support is malformed"):
        rgb.restore_support({}, meta, SUPPORT_PREFIX, "run/model.safetensors")
    with pytest.raises(CheckpointError, match="tolerance"):
        rgb.restore_support(tensors, meta | {"tolerance": 0.3}, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="solid"):
        rgb.restore_support(tensors, meta | {"solid": 0.1}, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="uint8"):
        rgb.restore_support({k: v.float() for k, v in tensors.items()}, meta, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="malformed"):
        rgb.restore_support(tensors, meta | {"least": float("nan")}, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="earlier version.*nfmp calibrate"):
        rgb.restore_support(tensors, {"unit": 0.1, "least": 0.1, "limit": 0.25, "tolerance": 0.1}, SUPPORT_PREFIX, "here")
    with pytest.raises(ConfigError, match="limit"):
        ImageSupport(support.low, support.high, support.reference, support.region, support.least, support.palette, support.moved, support.ceiling, limit=-1.0)
    with pytest.raises(ConfigError, match="least change"):
        ImageSupport(support.low, support.high, support.reference, support.region, 1.5, support.palette, support.moved, support.ceiling)
    with pytest.raises(ConfigError, match="least value above"):
        ImageSupport(support.high, support.low, support.reference, support.region, support.least, support.palette, support.moved, support.ceiling)
