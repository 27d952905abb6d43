"""Colours without their brightness, for comparing scenes lit from another direction (``tto.features``).

A light from another direction shades every face of the scene by its own factor (the diffuse term ``n · l``); a
brighter or dimmer light scales them all. Both multiply a pixel's three channels alike, so the **chromaticity**
of a pixel, each channel's share of its sum, does not change, while the task's objects keep theirs apart from the
table's (a red box on a brown table). ``tto.features=chromaticity`` has the ``blend`` objective of test-time
optimisation (:mod:`nfmp.tto`) compare the blurred chromaticity of the scene and of the training renders instead
of their colours; the light's colour temperature, which changes the shares, is undone first by
``tto.align=reference`` (:mod:`nfmp.scenes.alignment`).
"""

from __future__ import annotations

import torch

from nfmp.errors import ConfigError

DARK = 0.02
"""Added to every channel (colours in [0, 1]) before the shares are taken: a black pixel has no hue to keep."""


def blend_values(values: torch.Tensor, features: str, modality: str) -> torch.Tensor:
    """The values ``(M, P, C)`` a ``blend`` objective compares, for ``tto.features`` = ``features``: ``colour`` as
    they are; ``chromaticity`` (RGB colours in [-0.5, 0.5] only) each pixel's channel shares, minus a third so
    that grey is 0 (same shape)."""
    if features == "colour":
        return values
    if modality != "rgb":
        raise ConfigError(f"tto.features=chromaticity compares the colours of RGB images; this run has {modality} scenes")
    light = values + 0.5 + DARK
    return light / light.sum(dim=-1, keepdim=True) - 1.0 / 3.0
