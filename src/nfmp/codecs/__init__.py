"""Scene codecs: reading, writing, validating and describing scene observations, without torch.

``rgb`` (:class:`ImageCodec`) and ``sdf`` (:class:`SurfaceCodec`) are built in; registering a scene modality
(:func:`nfmp.scenes.register_scene_modality`) registers it here too, since every modality is its own codec.
Depth images and cameras (:mod:`nfmp.codecs.depth`), their fusion into a surface scene
(:mod:`nfmp.codecs.fusion`) and meshes (:mod:`nfmp.codecs.mesh`) are numpy as well.
"""

from __future__ import annotations

from nfmp.codecs.base import SceneCodec
from nfmp.codecs.image import ImageCodec
from nfmp.codecs.surface import SurfaceCodec, SurfaceSamples
from nfmp.registry import Registry

SCENE_CODECS = Registry("scene modality")
"""Every registered scene codec by name."""


def scene_codec(name: str) -> SceneCodec:
    """The codec of the scene modality called ``name``; :class:`ConfigError` listing the known ones otherwise."""
    return SCENE_CODECS.lookup(name)()


SCENE_CODECS.register(ImageCodec)
SCENE_CODECS.register(SurfaceCodec)

__all__ = ["SCENE_CODECS", "ImageCodec", "SceneCodec", "SurfaceCodec", "SurfaceSamples", "scene_codec"]
