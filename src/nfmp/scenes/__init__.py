"""Scene modalities: each kind of scene observation is a plug-in registered here by name.

``rgb`` (:class:`RGBImageModality`, images) and ``sdf`` (:class:`SignedDistanceModality`, surfaces) are built in;
:func:`register_scene_modality` adds another (see docs/method.md, "Adding a modality"). The field that models a
scene is the generic :class:`nfmp.fields.DeformedTemplateField`; reading and writing observations is the
torch-free codec every modality extends (:mod:`nfmp.codecs`).
"""

from __future__ import annotations

from nfmp.codecs import SCENE_CODECS
from nfmp.config import SceneOptions
from nfmp.registry import Registry
from nfmp.scenes.base import FieldEvaluator, GridBank, PointBank, SceneBank, SceneModality, SceneSupport
from nfmp.scenes.image import RGBImageModality
from nfmp.scenes.sdf import SignedDistanceModality, SurfaceOptions

SCENE_MODALITIES = Registry("scene modality")
"""Every registered scene modality by name."""


def register_scene_modality(cls: type[SceneModality]) -> type[SceneModality]:
    """Class decorator (or call) that makes a scene modality known by its ``name``: as a modality, as the codec of
    its observations (:data:`nfmp.codecs.SCENE_CODECS`) and, with its ``options``, as a ``model.scene`` section."""
    SceneOptions.register(cls.name, cls.options)
    SCENE_CODECS.register(cls)
    return SCENE_MODALITIES.register(cls)


def unregister_scene_modality(name: str) -> None:
    """Forget the scene modality ``name`` everywhere :func:`register_scene_modality` made it known."""
    for registry in (SCENE_MODALITIES, SCENE_CODECS, SceneOptions.choices):
        registry.pop(name, None)


def scene_modality(name: str, options: SceneOptions | None = None) -> SceneModality:
    """The scene modality called ``name`` with its ``model.scene`` section ``options`` (``None``: its defaults);
    :class:`ConfigError` listing the known ones otherwise."""
    return SCENE_MODALITIES.lookup(name)(options)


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
    "SurfaceOptions",
    "register_scene_modality",
    "scene_modality",
    "unregister_scene_modality",
]
