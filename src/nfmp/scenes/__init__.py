"""Scene modalities and the scene field (a shared template warped by a per-demo deformation)."""

from nfmp.scenes.base import SceneBank, SceneModality
from nfmp.scenes.field import SceneField
from nfmp.scenes.image import RGBImageModality

MODALITIES: dict[str, type[SceneModality]] = {"rgb": RGBImageModality}


def modality_for(name: str) -> SceneModality:
    """The modality object for a dataset's ``scene_modality`` name."""
    if name not in MODALITIES:
        raise ValueError(f"unknown scene modality {name!r}; known: {', '.join(MODALITIES)}")
    return MODALITIES[name]()


__all__ = ["MODALITIES", "RGBImageModality", "SceneBank", "SceneField", "SceneModality", "modality_for"]
