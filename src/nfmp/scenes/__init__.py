"""Scene modalities: each kind of scene observation is a plug-in registered here by name.

``rgb`` (:class:`RGBImageModality`, images) and ``sdf`` (:class:`SignedDistanceModality`, surfaces) are built in; :func:`register_scene_modality` adds another (see
docs/method.md, "Adding a modality"). The field that models a scene is the generic
:class:`nfmp.fields.DeformedTemplateField`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from nfmp.errors import ConfigError
from nfmp.scenes.base import FieldEvaluator, GridBank, PointBank, SceneBank, SceneModality, SceneSupport
from nfmp.scenes.image import RGBImageModality
from nfmp.scenes.sdf import SignedDistanceModality, SurfaceSamples

if TYPE_CHECKING:
    from nfmp.config import ModelConfig

SCENE_MODALITIES: dict[str, type[SceneModality]] = {}
"""Every registered scene modality by name."""


def register_scene_modality(cls: type[SceneModality]) -> type[SceneModality]:
    """Class decorator (or call) that makes a scene modality known by its ``name``."""
    SCENE_MODALITIES[cls.name] = cls
    return cls


def scene_modality(name: str, config: ModelConfig | None = None) -> SceneModality:
    """The scene modality called ``name`` with the options of a model ``config`` (``None``: its defaults);
    :class:`ConfigError` listing the known ones otherwise."""
    if name not in SCENE_MODALITIES:
        raise ConfigError(f"unknown scene modality {name!r}; known: {', '.join(SCENE_MODALITIES)}")
    return SCENE_MODALITIES[name].from_config(config)


register_scene_modality(RGBImageModality)
register_scene_modality(SignedDistanceModality)

__all__ = [
    "SCENE_MODALITIES",
    "FieldEvaluator",
    "GridBank",
    "PointBank",
    "RGBImageModality",
    "SceneBank",
    "SceneModality",
    "SceneSupport",
    "SignedDistanceModality",
    "SurfaceSamples",
    "register_scene_modality",
    "scene_modality",
]
