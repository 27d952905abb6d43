"""Typed configuration with presets: ``demo`` (fast on a laptop CPU), ``paper`` (the paper's sizes) and
``official`` (the sizes of the authors' code).

Every number of the model, training and test-time optimisation lives here, except a modality's own options,
which sit beside the modality (:class:`ModalityOptions`) and appear in ``model.scene`` / ``model.motion`` once it is
named. This module knows no modality: plug-ins register their option sections with it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from nfmp.errors import ConfigError
from nfmp.fields.config import FieldConfig, HyperConfig

AUTO = "auto"
"""The value of an option that is chosen at training from the data (:func:`nfmp.auto.resolved_config`)."""
MOTION_SPACES = (AUTO, "recorded", "tool")
"""What a method's motion model learns (``model.motion_space`` of NFMP, ``motion_space`` of the CNMP baselines):
the dataset's own columns, or tool poses (:mod:`nfmp.kinematics`); ``auto`` chooses by the dataset."""


@dataclass(frozen=True)
class ModalityOptions:
    """The options section of a modality plug-in (``model.scene``, ``model.motion``): ``name`` is the registered
    modality it configures, the other fields are that modality's own options.

    A modality with options subclasses its family's section (:class:`SceneOptions` or :class:`MotionOptions`)
    beside its class and names it as the modality's ``options``; registering the modality registers the section
    under the modality's name in the family's :attr:`choices`, so that a run's ``{"name": ..., ...}`` is read back
    as that class (LeRobot's registered config subclasses, chosen by a type name). A modality without options uses
    the family's section itself.
    """

    name: str
    choices: ClassVar[dict[str, type[ModalityOptions]]] = {}

    def problems(self) -> list[str]:
        """What is wrong with these values, in words (empty when nothing is). The default has no options."""
        return []

    @classmethod
    def family(cls) -> type[ModalityOptions]:
        """The section every modality of this kind subclasses (the first class up the hierarchy with its own
        :attr:`choices`)."""
        return next(c for c in cls.__mro__ if "choices" in vars(c))

    @classmethod
    def register(cls, name: str, options: type[ModalityOptions]) -> None:
        """Make ``options`` the section of the modality ``name`` in this family; :class:`ConfigError` if it is not
        one of the family's sections."""
        family = cls.family()
        if not (isinstance(options, type) and issubclass(options, family)):
            raise ConfigError(f"the options of modality {name!r} must subclass {family.__name__}, got {options!r}")
        family.choices[name] = options

    @classmethod
    def section_class(cls, name: str) -> type[ModalityOptions]:
        """The section class of the modality ``name`` (the family's own for one not registered with options)."""
        family = cls.family()
        return family.choices.get(name, family)

    @classmethod
    def defaults(cls, name: str) -> ModalityOptions:
        """The default options of the modality ``name``."""
        return cls.section_class(name)(name=name)

    @classmethod
    def taken_by(cls, options: ModalityOptions | None, name: str) -> ModalityOptions:
        """``options`` as a section of this class for the modality ``name``: the defaults for ``None`` or for the
        family's plain section (named before the modality registered its options), ``options`` itself when it
        is of this class; :class:`ConfigError` when it is another modality's."""
        if options is None or type(options) is cls.family():
            return cls(name=name)
        if not isinstance(options, cls):
            raise ConfigError(f"the options {type(options).__name__} are not those of the {name!r} modality, which takes {cls.__name__}")
        return options


@dataclass(frozen=True)
class SceneOptions(ModalityOptions):
    """``model.scene``: the scene modality (:data:`nfmp.scenes.SCENE_MODALITIES`; ``auto``: the training
    dataset's, which the trained run then records) and its options."""

    name: str = AUTO
    choices: ClassVar[dict[str, type[ModalityOptions]]] = {}


@dataclass(frozen=True)
class MotionOptions(ModalityOptions):
    """``model.motion``: the motion modality (:data:`nfmp.motions.MOTION_MODALITIES`) and its options."""

    name: str = "explicit"
    choices: ClassVar[dict[str, type[ModalityOptions]]] = {}


@dataclass(frozen=True)
class ModelConfig:
    """What the NFMP model is made of, and its sizes.

    ``scene`` and ``motion`` name the modalities and carry their options (:class:`SceneOptions`,
    :class:`MotionOptions`). The sizes of the model's fields are the model's: ``template`` and ``deformation``
    of the scene field, ``motion_field`` of the motion field (explicit: time -> motion; implicit: the template of
    ``(q, t) -> cost``). ``open_bands_at`` is the training-progress fraction at which every band of the
    coarse-to-fine schedule (:class:`nfmp.fields.CoarseToFine`) is open. All fields share one schedule in absolute
    frequency: band j of any field opens when band j of the field with the most bands does, so the deformation's
    few bands open early.

    ``motion_space`` is what the motion field learns: ``recorded`` the dataset's own columns (joint angles, or the
    positions of a position dataset), ``tool`` the tool poses forward kinematics gives for a joint dataset with a
    robot description (:mod:`nfmp.kinematics`; prediction turns them back into joints by inverse kinematics);
    ``auto`` (the default) is ``tool`` for a dataset with a robot description and ``recorded`` otherwise
    (:func:`nfmp.auto.resolved_motion_space`).
    """

    scene: SceneOptions = SceneOptions()
    motion: MotionOptions = MotionOptions()
    embedding_dim: int = 128
    template: FieldConfig = FieldConfig(128, 3, 8)
    deformation: FieldConfig = FieldConfig(128, 3, 2)
    motion_field: FieldConfig = FieldConfig(128, 3, 8)
    hyper: HyperConfig = HyperConfig()
    open_bands_at: float = 1.0 / 3.0
    motion_space: str = AUTO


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
    keeps them constant throughout (the authors' choice and the ``official`` preset's); ``auto`` (the default)
    is resolved at training (:func:`nfmp.auto.resolved_config`): 0.1 for explicit motion from RGB images, where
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
    final_lr_fraction: float | str = AUTO

    def optimiser_steps(self, demos: int) -> int:
        """Optimiser steps for a dataset of ``demos`` demos: ``steps``, scaled by ``demos / demos_per_step`` when a
        step draws fewer demos than there are, so that each demo is trained on about ``steps`` times."""
        if self.demos_per_step == 0 or self.demos_per_step >= demos:
            return self.steps
        return -(-self.steps * demos // self.demos_per_step)


TTO_INITS, TTO_OBJECTIVES = ("uniform", "best-demo"), ("auto", "field", "blend", "centroid")
TTO_MOTIONS, TTO_ALIGNMENTS, TTO_FEATURES = ("auto", "embedding", "vertices"), ("none", "reference"), ("colour", "chromaticity")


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
    (non-negative least squares; :mod:`nfmp.blend`). ``centroid``: the nearest convex weights whose training
    images' centroids of changed pixels average to the scene's (:mod:`nfmp.scenes.centroid`). Both need RGB images;
    ``auto`` (the default, :func:`nfmp.auto.resolved_config`): ``centroid`` for the explicit motion field where one
    object moved in every training image (:func:`nfmp.auto.with_data_objective`), else ``blend``; ``field`` otherwise.

    ``motion`` is how the motion follows from the weights ``w``: ``embedding`` (the paper's) decodes the motion
    field at the hull embedding ``w · Z``; ``vertices`` decodes it at every training embedding and blends those
    motions with ``w``, as the ``blend`` objective blends their scenes, so that the motion is as linear between the
    demonstrations as the scene's explanation (single-valued motion fields only). ``auto``: ``vertices`` for the
    ``blend`` and ``centroid`` objectives with the explicit motion field, ``embedding`` otherwise. ``blur`` ``auto``
    is :data:`nfmp.auto.AUTO_BLUR` of the resolved ``motion``. ``align`` ``reference`` first undoes the light and camera shift of RGB scenes (:mod:`nfmp.scenes.alignment`); ``features`` ``chromaticity``: ``blend`` compares colours without their brightness (:mod:`nfmp.scenes.chromaticity`).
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
    objective: str = AUTO
    blur: float | str = AUTO
    motion: str = AUTO
    align: str = "none"
    features: str = "colour"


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
        """Raise :class:`ConfigError` naming the first option with an impossible value. Modality names are checked
        where the modality is built (:func:`nfmp.scenes.scene_modality`), since plug-ins register at import."""
        m, t, o = self.model, self.train, self.tto
        lr_fraction = t.final_lr_fraction
        checks = [
            (m.embedding_dim >= 1, "model.embedding_dim must be >= 1"),
            (0.0 < m.open_bands_at <= 1.0, "model.open_bands_at must be in (0, 1]"),
            (m.motion_space in MOTION_SPACES, f"model.motion_space must be one of {', '.join(MOTION_SPACES)}, got {m.motion_space!r}"),
            (t.steps >= 1, "train.steps must be >= 1"),
            (t.pixels_per_scene >= 1, "train.pixels_per_scene must be >= 1"),
            (t.trajectory_steps >= 2, "train.trajectory_steps must be >= 2"),
            (t.demos_per_step >= 0, "train.demos_per_step must be >= 0"),
            (t.checkpoint_every >= 1, "train.checkpoint_every must be >= 1"),
            (
                lr_fraction == AUTO or (isinstance(lr_fraction, float) and 0.0 < lr_fraction <= 1.0),
                f"train.final_lr_fraction must be 'auto' or in (0, 1] (the share of the learning rates left at the end), got {lr_fraction!r}",
            ),
            (o.steps >= 1 and o.pixels_per_scene >= 1 and o.lr > 0, "tto.steps, tto.pixels_per_scene, tto.lr must be positive"),
            (0.0 <= o.anneal_until <= 1.0, "tto.anneal_until must be in [0, 1]"),
            (o.init in TTO_INITS, f"tto.init must be one of {TTO_INITS}, got {o.init!r}"),
            (o.starts >= 1, "tto.starts must be >= 1"),
            (o.objective in TTO_OBJECTIVES, f"tto.objective must be one of {TTO_OBJECTIVES}, got {o.objective!r}"),
            (o.blur == AUTO or (isinstance(o.blur, float) and 0.0 < o.blur <= 1.0), f"tto.blur must be 'auto' or in (0, 1] (a share of the scene's size), got {o.blur!r}"),
            (o.motion in TTO_MOTIONS, f"tto.motion must be one of {TTO_MOTIONS}, got {o.motion!r}"),
            (o.align in TTO_ALIGNMENTS and o.features in TTO_FEATURES, f"tto.align must be one of {TTO_ALIGNMENTS} and tto.features one of {TTO_FEATURES}, got {o.align!r}, {o.features!r}"),
            (t.precision in PRECISIONS and o.precision in PRECISIONS, f"train.precision and tto.precision must be one of {PRECISIONS}"),
        ]
        problems = [message for ok, message in checks if not ok]
        for where, section, family in (("model.scene", m.scene, SceneOptions), ("model.motion", m.motion, MotionOptions)):
            if not isinstance(section, family):
                problems.append(f"{where} must be a {family.__name__} (the modality's name and options), got {type(section).__name__}")
        if problems:
            raise ConfigError(problems[0])
        for where, section in (("model.template", m.template), ("model.deformation", m.deformation), ("model.motion_field", m.motion_field)):
            problems += section.problems(where)
        problems += m.hyper.problems("model.hyper") + m.scene.problems() + m.motion.problems()
        if problems:
            raise ConfigError(problems[0])


def dataclass_from_dict(cls: type, data: object, where: str) -> Any:
    """Rebuild the (frozen) dataclass ``cls`` from ``dataclasses.asdict`` output, nested dataclasses included.

    Strict: unknown and missing options, and values not of their option's type (a whole number passes for a
    float, a boolean for nothing else), raise :class:`ConfigError` naming them; JSON lists become tuples where
    the field is a tuple. A modality section is read as the section class its ``name`` registered
    (:class:`ModalityOptions`).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be an object, got {type(data).__name__}")
    if issubclass(cls, ModalityOptions):
        if not isinstance(data.get("name"), str):
            raise ConfigError(f"{where} must name its modality (\"name\": ...), got {data}")
        cls = cls.section_class(data["name"])
        if cls is cls.family() and set(data) != {"name"}:
            known = ", ".join(cls.choices) or "none"
            raise ConfigError(
                f"{where} has options of the modality {data['name']!r}, which is not registered here (known: {known}); "
                "import the plug-in that defines it"
            )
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
        else:
            value = _typed(value, kind, f"{where}.{name}")
        kwargs[name] = value
    return cls(**kwargs)


def _typed(value: object, declared: object, where: str) -> object:
    """``value`` checked against the ``declared`` type of its option (a list becomes the tuple it declares)."""
    args = typing.get_args(declared)
    if typing.get_origin(declared) is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        return tuple(_typed(item, args[0], f"{where}[{index}]") for index, item in enumerate(value))
    choices = args or (declared,)
    for choice in choices:
        if isinstance(value, bool) != (choice is bool):
            continue
        if isinstance(value, choice) or (choice is float and isinstance(value, int)):
            return value
    names = " or ".join(getattr(choice, "__name__", str(choice)) for choice in choices)
    raise ConfigError(f"{where} must be of type {names}, got {value!r}")


PRESETS: dict[str, Config] = {
    "demo": Config(
        preset="demo",
        model=ModelConfig(
            embedding_dim=32,
            template=FieldConfig(64, 3, 8),
            deformation=FieldConfig(64, 2, 2),
            motion_field=FieldConfig(64, 3, 8),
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
            motion_field=FieldConfig(256, 4, 8),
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
        hint = ""
        if isinstance(node, ModalityOptions):
            hint = f"; {key.rsplit('.', 1)[0]} configures the modality {node.name!r}, whose options these are (name another first: {key.rsplit('.', 1)[0]}.name=...)"
        raise ConfigError(f"unknown option {key!r}: {type(node).__name__} has {', '.join(names)}{hint}")
    current = getattr(node, path[0])
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"unknown option {key!r}: {path[0]} has no sub-options")
        return dataclasses.replace(node, **{path[0]: _override(current, path[1:], raw, key)})
    if dataclasses.is_dataclass(current):
        if isinstance(current, ModalityOptions):
            return dataclasses.replace(node, **{path[0]: current if current.name == raw else current.defaults(raw)})
        raise ConfigError(f"option {key!r} is a section; set one of its options instead")
    if isinstance(node, ModalityOptions) and path[0] == "name":
        return node if raw == node.name else node.defaults(raw)
    return dataclasses.replace(node, **{path[0]: _parse_like(current, typing.get_type_hints(type(node))[path[0]], raw, key)})


def _parse_like(current: object, declared: object, raw: str, key: str) -> object:
    try:
        if str in typing.get_args(declared) and float in typing.get_args(declared):  # a number or "auto"
            return AUTO if raw.lower() == AUTO else float(raw)
        if isinstance(current, tuple):  # comma-separated, each parsed like the current first item
            return tuple(type(current[0] if current else 0.0)(item) for item in raw.split(","))
        if isinstance(current, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError(raw)
            return raw.lower() in ("true", "1")
        return type(current)(raw)
    except ValueError:
        expected = "number or 'auto'" if isinstance(current, str) and current == AUTO else type(current).__name__
        raise ConfigError(f"option {key!r} expects a {expected}, got {raw!r}") from None


def read_config_file(path: str | os.PathLike) -> Config:
    """The full config in the JSON file ``path`` (:meth:`Config.to_dict` output), strictly checked
    (:meth:`Config.from_dict`); :class:`ConfigError` naming the file otherwise."""
    try:
        config = Config.from_dict(json.loads(Path(path).read_text()))
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON ({err})") from None
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    config.validate()
    return config
