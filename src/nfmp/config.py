"""Typed configuration with presets: ``demo`` (fast on a laptop CPU), ``paper`` (the paper's sizes) and
``official`` (the sizes of the authors' code).

Every number the model, training and test-time optimisation use lives here.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any

from nfmp.errors import ConfigError
from nfmp.fields.hyper import HYPER_FORMS


@dataclass(frozen=True)
class FieldConfig:
    """A coordinate MLP on a Fourier encoding: ``hidden_layers`` ReLU layers of ``hidden_width``, ``bands`` bands."""

    hidden_width: int
    hidden_layers: int
    bands: int


@dataclass(frozen=True)
class HyperConfig:
    """A hypernetwork: ``form`` is ``fused`` (one shared trunk) or ``per-tensor`` (one MLP per tensor)."""

    form: str = "fused"
    hidden_width: int = 64
    hidden_layers: int = 2


@dataclass(frozen=True)
class ModelConfig:
    """What the NFMP model is made of, and its sizes.

    ``scene_modality`` names the registered scene modality (:data:`nfmp.scenes.SCENE_MODALITIES`; ``auto``: the
    training dataset's, which the trained run then records) and ``motion_modality`` the motion modality
    (:data:`nfmp.motions.MOTION_MODALITIES`); ``motion`` sizes the explicit motion field. ``open_bands_at`` is
    the training-progress fraction at which every band of the coarse-to-fine schedule
    (:class:`nfmp.fields.CoarseToFine`) is open. All fields share one schedule in absolute frequency: band j of
    any field opens when band j of the field with the most bands does, so the deformation's few bands open early.
    """

    scene_modality: str = "auto"
    motion_modality: str = "explicit"
    embedding_dim: int = 128
    template: FieldConfig = FieldConfig(128, 3, 8)
    deformation: FieldConfig = FieldConfig(128, 3, 2)
    motion: FieldConfig = FieldConfig(128, 3, 8)
    hyper: HyperConfig = HyperConfig()
    open_bands_at: float = 1.0 / 3.0


@dataclass(frozen=True)
class LossWeights:
    """``w1·motion + w2·scene + w3·deformation + w4·embedding``.

    Terms: motion = the motion modality's loss (explicit: MSE of standardised motion values, each joint divided by
    its spread in the training data); scene = the scene modality's loss (rgb: MSE of colours in [-0.5, 0.5]);
    deformation = mean squared norm of the deformation (normalised coordinates); embedding = mean over scenes of
    ``‖z‖²``.
    """

    motion: float = 1.0
    scene: float = 1.0
    deformation: float = 1e-2
    embedding: float = 1e-2


@dataclass(frozen=True)
class TrainConfig:
    """Training schedule. ``demos_per_step = 0`` uses every demo in every step."""

    steps: int = 3000
    demos_per_step: int = 0
    pixels_per_scene: int = 4096
    trajectory_steps: int = 100
    lr_networks: float = 1e-3
    lr_embeddings: float = 1e-4
    weights: LossWeights = LossWeights()
    checkpoint_every: int = 500
    seed: int = 0


TTO_INITS = ("uniform", "best-demo")


@dataclass(frozen=True)
class TTOConfig:
    """Test-time optimisation of convex-hull weights over the training embeddings (scene loss only).

    ``init`` is ``uniform`` (the authors' choice: start at the mean of the training embeddings) or ``best-demo``:
    score every training embedding on the scene and start from the ``starts`` best ones (logit ``init_logit``
    on that demo, 0 elsewhere), keeping the start with the lowest final reconstruction error.
    ``anneal_until`` replays the coarse-to-fine schedule during the first fraction of the steps (0: all bands
    open from the start).
    """

    # 75 steps of 1024 pixels at the authors' lr 0.1 score as well as 200 steps of 4096 pixels at the paper's
    # lr 0.05 at a tenth of the cost (BENCHMARKS.md, "Test-time optimisation budget").
    steps: int = 75
    lr: float = 0.1
    pixels_per_scene: int = 1024
    anneal_until: float = 0.0
    init: str = "best-demo"
    starts: int = 1
    init_logit: float = 2.0
    seed: int = 0


@dataclass(frozen=True)
class Config:
    """Everything a run needs; ``preset`` records where it came from."""

    preset: str = "paper"
    model: ModelConfig = ModelConfig()
    train: TrainConfig = TrainConfig()
    tto: TTOConfig = TTOConfig()

    def replace(self, **sections: object) -> Config:
        return dataclasses.replace(self, **sections)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(data: dict) -> Config:
        """Rebuild a config from :meth:`to_dict` output; raise :class:`ConfigError` on unknown or missing keys."""
        return dataclass_from_dict(Config, data, "config")

    def validate(self) -> None:
        from nfmp.motions import MOTION_MODALITIES
        from nfmp.scenes import SCENE_MODALITIES

        m, t, o = self.model, self.train, self.tto
        scenes, motions = ["auto", *SCENE_MODALITIES], list(MOTION_MODALITIES)
        checks = [
            (m.scene_modality in scenes, f"model.scene_modality {m.scene_modality!r} is not a known scene modality; known: {', '.join(scenes)}"),
            (m.motion_modality in motions, f"model.motion_modality {m.motion_modality!r} is not a known motion modality; known: {', '.join(motions)}"),
            (m.embedding_dim >= 1, "model.embedding_dim must be >= 1"),
            (m.hyper.form in HYPER_FORMS, f"model.hyper.form must be one of {HYPER_FORMS}, got {m.hyper.form!r}"),
            (0.0 < m.open_bands_at <= 1.0, "model.open_bands_at must be in (0, 1]"),
            (t.steps >= 1, "train.steps must be >= 1"),
            (t.pixels_per_scene >= 1, "train.pixels_per_scene must be >= 1"),
            (t.trajectory_steps >= 2, "train.trajectory_steps must be >= 2"),
            (t.demos_per_step >= 0, "train.demos_per_step must be >= 0"),
            (t.checkpoint_every >= 1, "train.checkpoint_every must be >= 1"),
            (o.steps >= 1 and o.pixels_per_scene >= 1 and o.lr > 0, "tto.steps, tto.pixels_per_scene, tto.lr must be positive"),
            (0.0 <= o.anneal_until <= 1.0, "tto.anneal_until must be in [0, 1]"),
            (o.init in TTO_INITS, f"tto.init must be one of {TTO_INITS}, got {o.init!r}"),
            (o.starts >= 1, "tto.starts must be >= 1"),
        ]
        for section in (m.template, m.deformation, m.motion):
            checks.append((section.hidden_width >= 1 and section.hidden_layers >= 1 and section.bands >= 0, f"invalid field {section}"))
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)


def dataclass_from_dict(cls: type, data: object, where: str) -> Any:
    """Rebuild the (frozen) dataclass ``cls`` from ``dataclasses.asdict`` output, nested dataclasses included.

    Strict: unknown and missing options raise :class:`ConfigError` naming them; JSON lists become tuples where the
    field is a tuple.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be an object, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown, missing = sorted(set(data) - set(names)), sorted(set(names) - set(data))
    if unknown or missing:
        raise ConfigError(f"{where} ({cls.__name__}): unknown option(s) {unknown}, missing option(s) {missing}")
    kwargs = {}
    for name in names:
        kind, value = hints[name], data[name]
        if dataclasses.is_dataclass(kind):
            value = dataclass_from_dict(kind, value, f"{where}.{name}")
        elif typing.get_origin(kind) is tuple and isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


PRESETS: dict[str, Config] = {
    "demo": Config(
        preset="demo",
        model=ModelConfig(
            embedding_dim=32,
            template=FieldConfig(64, 3, 8),
            deformation=FieldConfig(64, 2, 2),
            motion=FieldConfig(64, 3, 8),
            hyper=HyperConfig("fused", 64, 2),
        ),
        train=TrainConfig(steps=1500, pixels_per_scene=2048, checkpoint_every=250),
    ),
    "paper": Config(preset="paper"),
    "official": Config(
        preset="official",
        model=ModelConfig(
            embedding_dim=128,
            template=FieldConfig(256, 4, 8),
            deformation=FieldConfig(256, 4, 2),
            motion=FieldConfig(256, 4, 8),
            hyper=HyperConfig("per-tensor", 64, 3),
        ),
        train=TrainConfig(steps=4500, demos_per_step=3, pixels_per_scene=8192),
        tto=TTOConfig(steps=200, lr=0.1, pixels_per_scene=8192),
    ),
}


def preset(name: str) -> Config:
    """The named preset; raise :class:`ConfigError` listing the known ones otherwise."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]


def with_overrides(config: Config, assignments: list[str]) -> Config:
    """Apply ``section.option=value`` assignments (e.g. ``train.steps=500``, ``model.hyper.form=per-tensor``).

    Values are parsed as the type of the option they replace; unknown options raise :class:`ConfigError`.
    """
    for assignment in assignments:
        key, sep, raw = assignment.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set expects section.option=value, got {assignment!r}")
        config = _override(config, key.strip().split("."), raw.strip(), key)
    config.validate()
    return config


def _override(node: object, path: list[str], raw: str, key: str) -> object:
    names = [f.name for f in dataclasses.fields(node)]
    if path[0] not in names:
        raise ConfigError(f"unknown option {key!r}: {type(node).__name__} has {', '.join(names)}")
    current = getattr(node, path[0])
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"unknown option {key!r}: {path[0]} has no sub-options")
        return dataclasses.replace(node, **{path[0]: _override(current, path[1:], raw, key)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(f"option {key!r} is a section; set one of its options instead")
    return dataclasses.replace(node, **{path[0]: _parse_like(current, raw, key)})


def _parse_like(current: object, raw: str, key: str) -> object:
    try:
        if isinstance(current, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError(raw)
            return raw.lower() in ("true", "1")
        return type(current)(raw)
    except ValueError:
        raise ConfigError(f"option {key!r} expects a {type(current).__name__}, got {raw!r}") from None
