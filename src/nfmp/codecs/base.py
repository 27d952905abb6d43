"""The torch-free side of a scene modality: reading, writing, validating and describing observations.

A :class:`SceneCodec` knows an observation's files and what makes it valid, and nothing of the fields that learn
it; datasets (:mod:`nfmp.data`) and the simulator (:mod:`nfmp.sim`) use codecs without loading torch. The field
side of a modality (:class:`nfmp.scenes.SceneModality`) extends its codec with the sample bank, the loss and the
export of a trained field.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from nfmp.errors import DatasetError


class SceneCodec(ABC):
    """How observations of one kind of scene are stored and checked.

    Class attributes: ``name`` (registry key, written in manifests and checkpoints) and ``file_name`` (what a scene
    file is called inside a demo's folder when a dataset is written). ``one_signature``: every observation of a
    dataset must have the same :meth:`signature` (images of one size).
    """

    name: ClassVar[str]
    file_name: ClassVar[str]
    one_signature: ClassVar[bool] = False

    def check_file(self, path: Path) -> None:
        """Refuse a ``path`` that is no file, saying whether it is missing or a folder (and which file of a demo
        folder the scene is)."""
        if path.is_dir():
            raise DatasetError(path, f"is a folder, not a scene file; a {self.name} scene is a file such as its {self.file_name}")
        if not path.is_file():
            raise DatasetError(path, "scene file does not exist")

    @abstractmethod
    def read(self, path: Path) -> Any:
        """Read one observation file; raise :class:`DatasetError` naming ``path`` if it is missing or unreadable."""

    @abstractmethod
    def write(self, observation: Any, path: Path) -> None:
        """Write one (valid) observation to ``path`` so that :meth:`read` gives it back exactly."""

    @abstractmethod
    def validate(self, observation: Any, where: str) -> None:
        """Raise :class:`DatasetError` at ``where`` if ``observation`` is not a valid observation."""

    @abstractmethod
    def signature(self, observation: Any) -> list:
        """What a trained model remembers about its training observations (JSON), e.g. an image's shape."""

    def check_compatible(self, observations: Sequence[Any], signature: list, where: str, labels: Sequence[str] | None = None) -> None:
        """Raise :class:`DatasetError` if ``observations`` cannot be used with a model trained on ``signature``,
        naming the observation by its ``labels`` entry (e.g. its file) or else as ``where[index]``."""
        for index, observation in enumerate(observations):
            at = labels[index] if labels is not None else f"{where}[{index}]"
            self.validate(observation, at)
            problem = self.incompatibility(observation, signature)
            if problem is not None:
                raise DatasetError(at, problem)

    def incompatibility(self, observation: Any, signature: list) -> str | None:
        """Why a valid ``observation`` cannot be used with a model trained on ``signature``, or ``None``."""
        if self.signature(observation) != list(signature):
            return f"has {self.signature(observation)}, the model was trained on {list(signature)}"
        return None

    def content_digest(self, observation: Any) -> bytes:
        """A digest of an observation's content (SHA-256): equal observations give equal digests, wherever they
        come from. Test-time optimisation seeds each scene's sampling from it. The default hashes the array the
        observation is; a codec whose observations are not arrays overrides it."""
        array = np.ascontiguousarray(observation)
        return hashlib.sha256(f"{array.dtype.str}{array.shape}".encode() + array.tobytes()).digest()

    def preview(self, observation: Any) -> np.ndarray | None:
        """An ``(H, W, 3)`` uint8 picture of an observation for figures, or ``None`` if the codec has none."""
        return None

    def stack(self, observations: Sequence[Any]) -> np.ndarray:
        """Observations as one array ``(N, ...)`` for methods that compare them directly (nearest, C-CNMP)."""
        try:
            return np.stack([np.asarray(o) for o in observations])
        except ValueError as err:
            raise DatasetError("scenes", f"{self.name} observations of different sizes cannot be stacked ({err})") from None
