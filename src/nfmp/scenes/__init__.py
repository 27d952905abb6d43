"""Scene modalities: each kind of scene observation is a plug-in registered here by name.

``rgb`` (:class:`RGBImageModality`) is built in; :func:`register_scene_modality` adds another (see
docs/method.md, "Adding a modality"). The field that models a scene is the generic
:class:`nfmp.fields.DeformedTemplateField`.
"""

from nfmp.errors import ConfigError
from nfmp.scenes.base import FieldEvaluator, GridBank, PointBank, SceneBank, SceneModality, SceneSupport
from nfmp.scenes.image import RGBImageModality

SCENE_MODALITIES: dict[str, type[SceneModality]] = {}
"""Every registered scene modality by name."""


def register_scene_modality(cls: type[SceneModality]) -> type[SceneModality]:
    """Class decorator (or call) that makes a scene modality known by its ``name``."""
    SCENE_MODALITIES[cls.name] = cls
    return cls


def scene_modality(name: str) -> SceneModality:
    """The scene modality called ``name``; :class:`ConfigError` listing the known ones otherwise."""
    if name not in SCENE_MODALITIES:
        raise ConfigError(f"unknown scene modality {name!r}; known: {', '.join(SCENE_MODALITIES)}")
    return SCENE_MODALITIES[name]()


register_scene_modality(RGBImageModality)

__all__ = [
    "SCENE_MODALITIES",
    "FieldEvaluator",
    "GridBank",
    "PointBank",
    "RGBImageModality",
    "SceneBank",
    "SceneModality",
    "SceneSupport",
    "register_scene_modality",
    "scene_modality",
]
