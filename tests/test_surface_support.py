"""The range of the training surfaces' shape moments and the novelty of new surfaces (:mod:`nfmp.scenes.surface_support`)."""

from __future__ import annotations

import numpy as np
import pytest

from nfmp.codecs import SurfaceSamples
from nfmp.data.synthetic import SURFACE_BOUNDS, sphere, surface_scene
from nfmp.errors import CheckpointError, ConfigError
from nfmp.ood import SUPPORT_PREFIX
from nfmp.scenes import scene_modality
from nfmp.scenes.surface_support import DEFAULT_SURFACE_NOVELTY_LIMIT, SurfaceSupport, shape_moments

GRID = [(x, y) for x in (0.0, 0.5, 1.0) for y in (0.0, 0.5, 1.0)]
"""The training spheres: centre x from -5 to 5 cm, radius from 5 to 8 cm (:func:`nfmp.data.synthetic.sphere`)."""


@pytest.fixture(scope="module")
def support() -> SurfaceSupport:
    return scene_modality("sdf").fit_support([surface_scene(x, y, near=6000, uniform=1000, seed=k) for k, (x, y) in enumerate(GRID)])


def test_the_moments_of_a_sphere_are_its_centre_and_a_third_of_its_radius():
    """On a sphere's surface every axis has variance r² / 3, the trace r²: the scaled covariance is r / 3 times the
    identity."""
    centre, radius = sphere(0.3, 0.6)
    moments, errors = (m[0] for m in shape_moments([surface_scene(0.3, 0.6, near=6000, uniform=1000)]))
    assert moments[:3] == pytest.approx(centre, abs=1.5e-3)
    assert moments[[3, 6, 8]] == pytest.approx([radius / 3] * 3, abs=1.5e-3) and np.abs(moments[[4, 5, 7]]).max() < 1.5e-3
    assert (errors > 0).all() and errors.max() < 2e-3


def test_spheres_between_training_ones_are_in_range_and_ones_a_range_larger_or_smaller_are_not(support):
    """Between the training spheres every moment stays within theirs (up to the noise of 6000 samples); a sphere a
    whole range larger has three spreads a whole range past the training ones' (3 less their noise), one a range
    smaller too."""
    unseen = [(0.25, 0.75), (0.8, 0.1), (0.5, 0.5), (0.2, 0.3), (0.9, 0.9), (0.1, 0.5)]
    scenes = [surface_scene(x, y, near=6000, uniform=1000, seed=20 + k) for k, (x, y) in enumerate([*unseen, (0.5, 2.0), (0.5, -1.0)])]
    novelty = support.novelty(scenes)
    # over sampling seeds 0-500 (6 draws of the training and test spheres): 0.27 at most in range, 2.4 and more past
    assert novelty[:6].max() < DEFAULT_SURFACE_NOVELTY_LIMIT == support.limit
    assert (novelty[6:] > 2.0).all()


def test_a_scene_without_surface_samples_is_novel_and_a_training_one_is_refused(support):
    far = SurfaceSamples(np.full((50, 3), 0.1, np.float32), np.full(50, 0.04, np.float32), SURFACE_BOUNDS)
    assert support.novelty([far]).tolist() == [1.0]
    with pytest.raises(ConfigError, match="training scene 1 has fewer than 10 samples within 5 mm"):
        SurfaceSupport.fit([surface_scene(0.5, 0.5, near=300, uniform=100), far])


def test_the_support_round_trips_through_its_state_and_refuses_damaged_ones(support):
    sdf = scene_modality("sdf")
    tensors, meta = support.to_state(SUPPORT_PREFIX)
    back = sdf.restore_support(tensors, meta, SUPPORT_PREFIX, "run/model.safetensors")
    assert (back.low == support.low).all() and (back.high == support.high).all() and back.limit == support.limit
    with pytest.raises(CheckpointError, match="model.safetensors.*scene support is malformed"):
        sdf.restore_support({}, meta, SUPPORT_PREFIX, "run/model.safetensors")
    with pytest.raises(CheckpointError, match="surface_band"):
        sdf.restore_support(tensors, meta | {"surface_band": 0.01}, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="float64"):
        sdf.restore_support({k: v.float() for k, v in tensors.items()}, meta, SUPPORT_PREFIX, "here")
    with pytest.raises(CheckpointError, match="limit"):
        sdf.restore_support(tensors, meta | {"limit": -1.0}, SUPPORT_PREFIX, "here")
    with pytest.raises(ConfigError, match="least value above"):
        SurfaceSupport(support.high + 1.0, support.low)
    with pytest.raises(ConfigError, match="novelty limit"):
        sdf.fit_support([surface_scene(0.5, 0.5, near=300, uniform=100)], limit=float("nan"))
