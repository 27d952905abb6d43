"""The field side of a scene modality (one kind of scene observation) and the sample banks fields train on.

A scene modality is one complete plug-in: its codec (:class:`nfmp.codecs.SceneCodec`: reading, writing,
validating and describing observations, without torch) extended with what a field needs: turning observations
into a :class:`SceneBank` of field samples, the scene loss, and exporting a field back into an observation (an
image, a mesh). Its options (:attr:`SceneModality.options`) sit beside it. The core never looks inside an
observation; it only passes them to their modality.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from nfmp.codecs import SceneCodec
from nfmp.config import SceneOptions
from nfmp.errors import CheckpointError, ConfigError

FieldEvaluator = Callable[[torch.Tensor], torch.Tensor]
"""``coords (P, coord_dim) -> values (M, P, value_dim)``: a trained scene field for M embeddings."""


class SceneModality(SceneCodec):
    """A kind of scene observation (e.g. an RGB image) and how a field models it.

    Class attributes, besides the codec's: ``coord_dim`` and ``value_dim`` (the field maps ``coord_dim``
    coordinates to ``value_dim`` values), ``blendable`` (it has :meth:`blend_features`, for the ``blend``
    objective of test-time optimisation), ``options``, the class of its ``model.scene`` section (a
    :class:`nfmp.config.SceneOptions` subclass beside it; the plain section for a modality without options), and
    ``error_margin``, the out-of-distribution bound's default factor on the largest leave-one-out reconstruction
    error (:mod:`nfmp.ood`; measured per modality in BENCHMARKS.md, "Out-of-distribution flag").
    """

    coord_dim: ClassVar[int]
    value_dim: ClassVar[int]
    blendable: ClassVar[bool] = False
    options: ClassVar[type[SceneOptions]] = SceneOptions
    error_margin: ClassVar[float] = 1.25

    def __init__(self, settings: SceneOptions | None = None) -> None:
        """``settings``: the ``model.scene`` section of a config (``None``: the defaults, enough to read, write and
        validate observations), checked to be this modality's by :meth:`nfmp.config.ModalityOptions.taken_by`."""
        self.settings = type(self).options.taken_by(settings, self.name)

    @classmethod
    def require_blendable(cls) -> None:
        """Refuse the ``blend`` and ``centroid`` TTO objectives for a modality without :meth:`blend_features`."""
        if not cls.blendable:
            raise ConfigError(
                f"tto.objective 'blend' and 'centroid' need scenes on one grid (rgb images); the {cls.name!r} scene modality has none: use 'field' or 'auto'"
            )

    @abstractmethod
    def bank(self, observations: Sequence[Any]) -> SceneBank:
        """Field samples (coordinates and target values) of each observation, in order."""

    @abstractmethod
    def loss(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-scene loss ``(B,)`` of predicted values ``(B, P, value_dim)`` against targets of the same shape,
        a mean over the P samples (so that a sum over chunks weighted by their size gives the whole scene's)."""

    @abstractmethod
    def export(self, field: FieldEvaluator, signature: list) -> list[Any]:
        """The observations a trained field describes for M embeddings (e.g. images of ``signature``'s size)."""

    def blend_features(self, values: torch.Tensor, signature: list, blur: float) -> torch.Tensor:
        """Features ``(M, F)`` of M whole scenes, ``values (M, P, value_dim)`` at every sample of their bank
        (:meth:`SceneBank.everything`) of a model trained on ``signature``, blurred by a Gaussian of standard
        deviation ``blur`` (normalised coordinates), whose convex blends the ``blend`` objective of test-time
        optimisation fits (:class:`nfmp.config.TTOConfig`); only for modalities with :attr:`blendable`."""
        raise NotImplementedError(f"the {self.name!r} scene modality has no blend features")

    def save_export(self, exported: Any, stem: Path) -> Path:
        """Write one :meth:`export` result as ``stem`` plus the file's suffix; returns the path. The default writes
        it as an observation, in :attr:`file_name`'s format."""
        path = Path(f"{stem}{Path(self.file_name).suffix}")
        self.write(exported, path)
        return path

    def fit_support(self, observations: Sequence[Any], limit: float | None = None) -> SceneSupport | None:
        """Where the training ``observations`` differ, to flag new scenes that changed elsewhere
        (:class:`SceneSupport`, with novelty ``limit``, ``None``: the modality's default); ``None`` (the default)
        if the modality has no such check."""
        return None

    def fit_centroid_reading(self, observations: Sequence[Any]) -> Any:
        """The ``centroid`` objective's reading of the training ``observations``
        (:class:`nfmp.scenes.centroid.CentroidReading`); ``None`` (the default) if the modality has none or they
        give no centroid."""
        return None

    def restore_support(self, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, where: str) -> SceneSupport:
        """The support :meth:`fit_support` gave, from its stored state; :class:`CheckpointError` at ``where`` if
        this modality has none or the state is malformed."""
        raise CheckpointError(where, f"stores a scene support, which the {self.name!r} scene modality does not have")


class SceneSupport(ABC):
    """What the training scenes of a modality cover, for an out-of-distribution check beside the reconstruction
    error (:mod:`nfmp.ood`): a new scene's **novelty** says how much of it lies outside what the training scenes
    covered (for images: the largest patch showing colours no training image showed there, a share of the image);
    above :attr:`limit` it is out of distribution."""

    limit: float

    @abstractmethod
    def novelty(self, observations: Sequence[Any]) -> np.ndarray:
        """``(M,)`` novelty of M observations (0 inside what the training scenes covered)."""

    def foreign(self, observations: Any) -> np.ndarray | None:
        """``(M, P)`` bool: the samples of each of M observations (in the order of its bank's
        :meth:`SceneBank.everything`) that show something no training scene showed anywhere (an object of its own,
        e.g. a distractor). The novelty alone judges them; the reconstruction error of :mod:`nfmp.ood` leaves them
        out, so that a small foreign object away from the motion does not flag a scene whose known objects are in
        range. ``None`` (the default): the support tells no such samples apart."""
        return None

    def align(self, observations: Sequence[Any]) -> tuple[list[Any], list[Any]]:
        """M observations brought back to the training scenes' view (``tto.align=reference``): ``(aligned, for the
        optimisation)``, the second with what no demonstration changed put back as the training scenes showed it.
        The default: the modality cannot be aligned."""
        raise ConfigError("tto.align=reference aligns RGB images to their training reference; this scene modality has none")

    @abstractmethod
    def to_state(self, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
        """Tensors (names starting with ``prefix``) and JSON metadata that :meth:`SceneModality.restore_support`
        reads back."""


class SceneBank(ABC):
    """Field samples of N scenes, from which training and test-time optimisation draw random batches."""

    @abstractmethod
    def __len__(self) -> int:
        """Number of scenes."""

    @abstractmethod
    def to(self, device: torch.device | str) -> SceneBank:
        """The same bank on ``device``."""

    @abstractmethod
    def sample(self, scene_index: torch.Tensor, count: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """``count`` random samples (with replacement) of each scene in ``scene_index (B,)``:
        coordinates ``(B, count, d)`` and target values ``(B, count, c)``."""

    def sample_each(self, scene_index: torch.Tensor, count: int, generators: Sequence[torch.Generator]) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`sample` with one generator per entry of ``scene_index (B,)``, so that each row's samples depend
        only on its own generator (not on the other rows): ``(B, count, d)``, ``(B, count, c)``."""
        if len(generators) != len(scene_index):
            raise ValueError(f"need one generator per sampled scene, got {len(generators)} for {len(scene_index)}")
        rows = [self.sample(scene_index[i : i + 1], count, generator) for i, generator in enumerate(generators)]
        return torch.cat([coords for coords, _ in rows]), torch.cat([values for _, values in rows])

    @abstractmethod
    def everything(self, scene: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Every sample of one scene: ``(1, P_scene, d)``, ``(1, P_scene, c)``."""


class GridBank(SceneBank):
    """Scenes sampled at the same coordinates (e.g. the pixel centres of images of one size).

    Attributes:
        coords: ``(P, d)`` coordinates shared by every scene.
        values: ``(N, P, c)`` target values.
    """

    def __init__(self, coords: torch.Tensor, values: torch.Tensor) -> None:
        self.coords = coords
        self.values = values

    def __len__(self) -> int:
        return self.values.shape[0]

    def to(self, device: torch.device | str) -> GridBank:
        return GridBank(self.coords.to(device), self.values.to(device))

    def sample(self, scene_index: torch.Tensor, count: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        picks = torch.randint(self.coords.shape[0], (len(scene_index), count), generator=generator).to(self.coords.device)
        return self.coords[picks], self.values[scene_index.unsqueeze(1).to(self.values.device), picks]

    def everything(self, scene: int) -> tuple[torch.Tensor, torch.Tensor]:
        return self.coords.unsqueeze(0), self.values[scene : scene + 1]


class PointBank(SceneBank):
    """Scenes with their own coordinates, any number per scene (e.g. points near a surface).

    Stored flat: ``coords (P_total, d)`` and ``values (P_total, c)``, scene ``i`` at rows
    ``offsets[i] .. offsets[i + 1]``.
    """

    def __init__(self, coords: list[torch.Tensor], values: list[torch.Tensor]) -> None:
        if len(coords) != len(values) or not coords:
            raise ValueError(f"need one coordinate and one value array per scene, got {len(coords)} and {len(values)}")
        if any(len(c) == 0 or len(c) != len(v) for c, v in zip(coords, values)):
            raise ValueError("every scene needs at least one sample and as many values as coordinates")
        self.coords = torch.cat(coords)
        self.values = torch.cat(values)
        self.sizes = torch.tensor([len(c) for c in coords])
        self.offsets = torch.cat([torch.zeros(1, dtype=torch.long), self.sizes.cumsum(0)])

    @classmethod
    def _flat(cls, coords: torch.Tensor, values: torch.Tensor, sizes: torch.Tensor, offsets: torch.Tensor) -> PointBank:
        bank = cls.__new__(cls)
        bank.coords, bank.values, bank.sizes, bank.offsets = coords, values, sizes, offsets
        return bank

    def __len__(self) -> int:
        return len(self.sizes)

    def to(self, device: torch.device | str) -> PointBank:
        return PointBank._flat(self.coords.to(device), self.values.to(device), self.sizes, self.offsets)

    def sample(self, scene_index: torch.Tensor, count: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        scene_index = scene_index.cpu()
        sizes = self.sizes[scene_index].unsqueeze(1)
        within = (torch.rand(len(scene_index), count, generator=generator) * sizes).long().clamp(max=sizes - 1)
        rows = (within + self.offsets[scene_index].unsqueeze(1)).to(self.coords.device)
        return self.coords[rows], self.values[rows]

    def everything(self, scene: int) -> tuple[torch.Tensor, torch.Tensor]:
        rows = slice(int(self.offsets[scene]), int(self.offsets[scene + 1]))
        return self.coords[rows].unsqueeze(0), self.values[rows].unsqueeze(0)
