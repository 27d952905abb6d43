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
class ImplicitConfig:
    """The implicit motion field (``model.motion_modality = "implicit"``, :mod:`nfmp.motions.implicit`): its
    deformation, its training targets and how a trajectory is extracted from it. Distances are in the dataset's
    units (m for positions, rad for joints).

    Targets: the cost of a point ``(q, t)`` of a scene is its distance in ``(q, time_scale * t)`` to the nearest
    point of any demonstrated trajectory of that scene, clipped at ``clip`` (larger than any start path's cost, so
    that extraction always has a gradient). ``samples_per_scene`` points per scene are drawn once: a share
    ``near_share`` near the demonstrations (a demonstrated point plus Gaussian noise of a scale drawn from
    ``noise_scales``, and ``time_noise`` in normalised time), the rest uniform over the workspace box of the
    dataset; each training step fits
    ``points_per_step`` of them per scene. ``deformation_weight`` weighs the mean squared deformation of ``(q, t)``.

    Extraction: from starting trajectories (default: every trajectory of the ``start_scenes`` training scenes most
    like the new one, those whose trajectories cost least under its field, no two within ``mode_distance``; or the
    user's), ``extract_steps`` Adam steps with a learning rate decaying from ``extract_lr`` to 1 % of it minimise
    the mean cost along the path plus ``smoothness`` x the mean squared velocity; results within ``mode_distance``
    (the largest per-step distance) of a better one are the same mode. ``hold_start`` keeps the first row of each
    starting trajectory where it is (a robot starts where it stands: at the demonstrations' start, or the first row
    of the user's ``init``); without it the start moves too, and where the demonstrations begin slowly the field's
    valley at ``t = 0`` runs along their first motion, so the start can slide several cm along it.
    """

    deformation: FieldConfig = FieldConfig(64, 2, 2)
    time_scale: float = 2.0
    clip: float = 0.3
    noise_scales: tuple[float, ...] = (0.003, 0.01, 0.04)
    time_noise: float = 0.01
    samples_per_scene: int = 20000
    near_share: float = 0.7
    points_per_trajectory: int = 2000
    points_per_step: int = 2048
    deformation_weight: float = 1e-2
    start_scenes: int = 1
    extract_steps: int = 150
    extract_lr: float = 0.02
    smoothness: float = 1e-2
    mode_distance: float = 0.05
    hold_start: bool = True

    def problems(self) -> list[str]:
        """What is wrong with these values, in words (empty when nothing is)."""
        checks = [
            (self.time_scale > 0 and self.clip > 0, "time_scale and clip must be positive"),
            (len(self.noise_scales) >= 1 and all(s > 0 for s in self.noise_scales), "noise_scales must be one or more positive numbers"),
            (self.time_noise >= 0 and self.smoothness >= 0 and self.deformation_weight >= 0, "time_noise, smoothness, deformation_weight must be >= 0"),
            (0 <= self.near_share <= 1, "near_share must be in [0, 1]"),
            (self.samples_per_scene >= 2 and self.points_per_trajectory >= 2 and self.points_per_step >= 1, "samples_per_scene, points_per_trajectory (>= 2), points_per_step must be positive"),
            (self.start_scenes >= 1 and self.extract_steps >= 1 and self.extract_lr > 0 and self.mode_distance > 0, "start_scenes, extract_steps, extract_lr, mode_distance must be positive"),
        ]
        return [f"model.implicit: {message}" for ok, message in checks if not ok]


SURFACE_LOSSES = ("squared", "clamped-l1")


@dataclass(frozen=True)
class SurfaceConfig:
    """The signed-distance scene modality (``sdf``, :mod:`nfmp.scenes.sdf`).

    The field fits signed distances clamped to ``±truncation`` (m) and divided by it; ``loss`` is ``squared`` (the
    paper's) or ``clamped-l1`` (DeepSDF's: absolute error, the prediction clamped too). Exported meshes are marching
    cubes on a grid of ``mesh_resolution`` cells along the scene box's longest side.
    """

    truncation: float = 0.05
    loss: str = "squared"
    mesh_resolution: int = 96

    def problems(self) -> list[str]:
        """What is wrong with these values, in words (empty when nothing is)."""
        checks = [
            (self.truncation > 0, "truncation must be positive (m)"),
            (self.loss in SURFACE_LOSSES, f"loss must be one of {SURFACE_LOSSES}, got {self.loss!r}"),
            (self.mesh_resolution >= 4, "mesh_resolution must be at least 4 cells"),
        ]
        return [f"model.surface: {message}" for ok, message in checks if not ok]


@dataclass(frozen=True)
class ModelConfig:
    """What the NFMP model is made of, and its sizes.

    ``scene_modality`` names the registered scene modality (:data:`nfmp.scenes.SCENE_MODALITIES`; ``auto``: the
    training dataset's, which the trained run then records) and ``motion_modality`` the motion modality
    (:data:`nfmp.motions.MOTION_MODALITIES`); ``motion`` sizes the motion field (explicit: time -> motion;
    implicit: the template of ``(q, t) -> cost``, whose deformation and the rest ``implicit`` sets). ``open_bands_at`` is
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
    implicit: ImplicitConfig = ImplicitConfig()
    surface: SurfaceConfig = SurfaceConfig()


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


PRECISIONS = ("fp32", "bf16")


@dataclass(frozen=True)
class TrainConfig:
    """Training schedule.

    ``steps`` counts how often each demo is trained on. A step trains ``demos_per_step`` demos drawn at random (0:
    every demo), so a dataset of N > ``demos_per_step`` demos takes ``ceil(steps * N / demos_per_step)`` optimiser
    steps (:meth:`optimiser_steps`): training time grows with N, the memory of a step does not. ``precision``
    ``bf16`` runs the fields and hypernetworks under bfloat16 autocast (CPUs with AMX or AVX-512 BF16, CUDA GPUs
    with bf16; refused elsewhere, :func:`nfmp.device.check_precision`). ``final_lr_fraction`` is the share of
    both learning rates left at the last step: they stay constant until every band of the coarse-to-fine schedule
    is open (``model.open_bands_at``) and then fall along a cosine to ``final_lr_fraction`` times their start. 1
    keeps them constant throughout (the authors' choice and the ``official`` preset's); 0 (the default, ``auto``)
    is resolved at training (:func:`nfmp.train.resolved_config`): 0.1 for explicit motion from RGB images, where
    the decay was measured to win (it keeps a late loss spike from becoming the final weights; BENCHMARKS.md,
    "Precision of peg-in-hole"), 1 for other modalities, where it was not.
    """

    steps: int = 3000
    demos_per_step: int = 9
    pixels_per_scene: int = 4096
    trajectory_steps: int = 100
    lr_networks: float = 1e-3
    lr_embeddings: float = 1e-4
    weights: LossWeights = LossWeights()
    checkpoint_every: int = 500
    seed: int = 0
    precision: str = "fp32"
    final_lr_fraction: float = 0.0

    def optimiser_steps(self, demos: int) -> int:
        """Optimiser steps for a dataset of ``demos`` demos: ``steps``, scaled by ``demos / demos_per_step`` when a
        step draws fewer demos than there are, so that each demo is trained on about ``steps`` times."""
        if self.demos_per_step == 0 or self.demos_per_step >= demos:
            return self.steps
        return -(-self.steps * demos // self.demos_per_step)


TTO_INITS = ("uniform", "best-demo")
TTO_OBJECTIVES = ("auto", "field", "blend")


@dataclass(frozen=True)
class TTOConfig:
    """Test-time optimisation of convex-hull weights over the training embeddings (scene loss only).

    ``init`` is ``uniform`` (the authors' choice: start at the mean of the training embeddings) or ``best-demo``:
    score every training embedding on the scene and start from the ``starts`` best ones (logit ``init_logit``
    on that demo, 0 elsewhere), keeping the start with the lowest final reconstruction error.
    ``anneal_until`` replays the coarse-to-fine schedule during the first fraction of the steps (0: all bands
    open from the start). ``precision`` as :class:`TrainConfig`'s, for the scene field during TTO.

    ``objective`` is what the weights minimise. ``field`` (the paper's): the scene loss of the scene field rendered
    at the hull embedding, by ``steps`` Adam steps on softmax logits (``lr``, ``pixels_per_scene``, ``init``,
    ``starts``, ``init_logit``, ``anneal_until`` and ``seed`` apply to it alone). ``blend``: the convex weights
    whose blend of the training embeddings' own renders best matches the scene, both blurred by a Gaussian of
    standard deviation ``blur`` (in the scene's normalised coordinates: a share of the image side), solved exactly
    (non-negative least squares); the motion is then decoded at those weights' embedding as with ``field``. A
    box between two training positions is not drawn by any hull embedding, nor by a blend of sharp renders, but
    a blend of blurred renders shifts the blur's centre (BENCHMARKS.md, "Precision of peg-in-hole"). ``blend``
    needs scenes on one grid (RGB images); ``auto`` (the default) is ``blend`` for them and ``field`` otherwise
    (:func:`nfmp.tto.tto_objective`).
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
    precision: str = "fp32"
    objective: str = "auto"
    blur: float = 0.08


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
            (0.0 <= t.final_lr_fraction <= 1.0, f"train.final_lr_fraction must be in [0, 1] (the share of the learning rates left at the end; 0: auto), got {t.final_lr_fraction}"),
            (o.steps >= 1 and o.pixels_per_scene >= 1 and o.lr > 0, "tto.steps, tto.pixels_per_scene, tto.lr must be positive"),
            (0.0 <= o.anneal_until <= 1.0, "tto.anneal_until must be in [0, 1]"),
            (o.init in TTO_INITS, f"tto.init must be one of {TTO_INITS}, got {o.init!r}"),
            (o.starts >= 1, "tto.starts must be >= 1"),
            (o.objective in TTO_OBJECTIVES, f"tto.objective must be one of {TTO_OBJECTIVES}, got {o.objective!r}"),
            (0.0 < o.blur <= 1.0, f"tto.blur must be in (0, 1] (a share of the scene's size), got {o.blur}"),
            (t.precision in PRECISIONS and o.precision in PRECISIONS, f"train.precision and tto.precision must be one of {PRECISIONS}"),
        ]
        for section in (m.template, m.deformation, m.motion, m.implicit.deformation):
            checks.append((section.hidden_width >= 1 and section.hidden_layers >= 1 and section.bands >= 0, f"invalid field {section}"))
        checks += [(False, problem) for problem in [*m.implicit.problems(), *m.surface.problems()]]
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
        train=TrainConfig(steps=1500, demos_per_step=3, pixels_per_scene=8192, final_lr_fraction=1.0),  # 4500 optimiser steps on 9 demos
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
        if isinstance(current, tuple):  # comma-separated, each parsed like the current first item
            return tuple(type(current[0] if current else 0.0)(item) for item in raw.split(","))
        if isinstance(current, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError(raw)
            return raw.lower() in ("true", "1")
        return type(current)(raw)
    except ValueError:
        raise ConfigError(f"option {key!r} expects a {type(current).__name__}, got {raw!r}") from None
