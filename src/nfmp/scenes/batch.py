"""One batch of scene observations, encoded once for a prediction.

A prediction reads its scenes several times: test-time optimisation samples their field samples and seeds each
scene's sampling from its content, the ``blend`` objective renders its basis on their sample grid and fits their
blurred values, and the out-of-distribution verdict measures their novelty. A :class:`SceneBatch` turns the raw
observations into each of these once, on first use, and the TTO (:mod:`nfmp.tto`), the prediction
(:mod:`nfmp.predict`) and the verdict (:meth:`nfmp.ood.Calibration.judge`) share it.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property
from typing import Any

import numpy as np
import torch

from nfmp.errors import ConfigError
from nfmp.scenes.base import SceneBank, SceneModality
from nfmp.scenes.chromaticity import blend_values


class SceneBatch:
    """M observations of one scene modality and what is derived from them, each computed once.

    Attributes:
        modality: the scene modality the observations belong to.
        observations: the M observations, in order.
    """

    def __init__(self, modality: SceneModality, observations: Sequence[Any]) -> None:
        self.modality = modality
        self.observations = list(observations)
        self._banks: dict[torch.device, SceneBank] = {}
        self._blend_targets: dict[tuple[float, str], list[np.ndarray]] = {}

    @staticmethod
    def of(modality: SceneModality, scenes: SceneBatch | Sequence[Any]) -> SceneBatch:
        """``scenes`` as a batch of ``modality``: itself if it is one already (of a modality of the same name, or a
        :class:`ConfigError`), else a new batch of the observations."""
        if not isinstance(scenes, SceneBatch):
            return SceneBatch(modality, scenes)
        if scenes.modality.name != modality.name:
            raise ConfigError(f"the scenes are {scenes.modality.name!r} observations but the model takes {modality.name!r} ones")
        return scenes

    def __len__(self) -> int:
        return len(self.observations)

    @cached_property
    def bank(self) -> SceneBank:
        """The field samples of the M scenes (:meth:`SceneModality.bank`), on the CPU."""
        return self.modality.bank(self.observations)

    def bank_on(self, device: torch.device | str) -> SceneBank:
        """:attr:`bank` on ``device`` (moved once per device)."""
        device = torch.device(device)
        if device not in self._banks:
            self._banks[device] = self.bank.to(device)
        return self._banks[device]

    @cached_property
    def digests(self) -> list[bytes]:
        """``M`` content digests (:meth:`SceneModality.content_digest`), which seed each scene's TTO sampling."""
        return [self.modality.content_digest(observation) for observation in self.observations]

    @cached_property
    def signature(self) -> list:
        """The first observation's signature (:meth:`SceneModality.signature`; a checked batch shares one)."""
        return self.modality.signature(self.observations[0])

    @cached_property
    def stacked(self) -> np.ndarray:
        """The observations as one array ``(M, ...)`` (:meth:`SceneModality.stack`), for the centroid reading."""
        return self.modality.stack(self.observations)

    def blend_targets(self, blur: float, features: str = "colour") -> list[np.ndarray]:
        """The ``blend`` objective's target of each scene: M float64 arrays ``(F,)``, the features
        (:meth:`SceneModality.blend_features`, blurred by ``blur``) of every sample of its bank, one scene at a time,
        of its colours or their chromaticity (``features``, :func:`nfmp.scenes.chromaticity.blend_values`)."""
        if (blur, features) not in self._blend_targets:
            self._blend_targets[blur, features] = [
                self.modality.blend_features(blend_values(self.bank.everything(index)[1], features, self.modality.name), self.signature, blur).double()[0].numpy()
                for index in range(len(self))
            ]
        return self._blend_targets[blur, features]
