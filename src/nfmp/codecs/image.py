"""RGB image observations (``rgb``): ``(H, W, 3)`` uint8 arrays, stored as PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from nfmp.codecs.base import SceneCodec
from nfmp.errors import DatasetError


class ImageCodec(SceneCodec):
    """Scenes are ``(H, W, 3)`` uint8 images, stored as PNG; every image of a dataset has the same size."""

    name = "rgb"
    file_name = "scene.png"
    one_signature = True

    def read(self, path: Path) -> np.ndarray:
        """A PNG or JPEG file as ``(H, W, 3)`` uint8 (RGBA, grey and palette images are converted)."""
        path = Path(path)
        self.check_file(path)
        try:
            with Image.open(path) as image:
                image.load()
                if image.mode not in ("RGB", "RGBA", "L", "P"):
                    raise DatasetError(path, f"unsupported image mode {image.mode!r}; expected 8-bit RGB")
                return np.asarray(image.convert("RGB"), dtype=np.uint8).copy()
        except (UnidentifiedImageError, OSError, SyntaxError) as err:
            raise DatasetError(path, f"unreadable image ({err})") from None

    def write(self, observation: np.ndarray, path: Path) -> None:
        Image.fromarray(observation, mode="RGB").save(path)

    def validate(self, observation: object, where: str) -> None:
        if not isinstance(observation, np.ndarray):
            raise DatasetError(where, f"an RGB scene must be a numpy array, got {type(observation).__name__}")
        if observation.ndim != 3 or observation.shape[2] != 3:
            raise DatasetError(where, f"an RGB scene must have shape (H, W, 3), got {observation.shape}")
        if observation.dtype != np.uint8:
            raise DatasetError(where, f"an RGB scene must be uint8, got {observation.dtype}")
        if observation.shape[0] < 2 or observation.shape[1] < 2:
            raise DatasetError(where, f"the image is too small: {observation.shape[1]}x{observation.shape[0]} pixels")

    def signature(self, observation: np.ndarray) -> list:
        """``[H, W, 3]``."""
        return list(observation.shape)

    def incompatibility(self, observation: np.ndarray, signature: list) -> str | None:
        if list(observation.shape) != list(signature):
            return (
                f"image is {observation.shape[1]}x{observation.shape[0]} pixels but the model was trained on "
                f"{signature[1]}x{signature[0]}; render or resize the scene to the training size"
            )
        return None

    def preview(self, observation: np.ndarray) -> np.ndarray:
        """The image itself."""
        return observation
