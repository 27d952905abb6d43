"""Every ``auto`` option of a config, resolved in one place, when a run is trained (and when an old run or an
inference override still holds one).

- ``model.scene``: the training dataset's scene modality, with that modality's default options;
- ``train.final_lr_fraction``: :data:`AUTO_FINAL_LR_FRACTION` for explicit motion from RGB images, 1 (constant
  learning rates) otherwise;
- ``tto.objective``: ``blend`` where the scene modality is :attr:`nfmp.scenes.SceneModality.blendable` (RGB
  images), ``field`` otherwise; before that, training takes ``centroid`` for the explicit motion field on images
  where one object moved (:func:`with_data_objective`);
- ``tto.motion``: ``vertices`` for the ``blend`` and ``centroid`` objectives with the explicit motion field,
  ``embedding`` otherwise;
- ``tto.blur``: :data:`AUTO_BLUR` of that motion;
- ``motion_space`` of every method that has one (:func:`resolved_motion_space`): ``tool`` for a dataset with a
  robot description, ``recorded`` otherwise.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from nfmp.config import AUTO, Config, SceneOptions
from nfmp.data import DemonstrationSet
from nfmp.errors import ConfigError
from nfmp.kinematics.tool_space import ToolSpace
from nfmp.scenes import SCENE_MODALITIES
from nfmp.scenes.alignment import as_trained
from nfmp.scenes.centroid import CentroidReading

AUTO_FINAL_LR_FRACTION = 0.1
"""``train.final_lr_fraction`` where ``auto`` chooses the decay: explicit motion from RGB images. Tasks A and B
(3 seeds) scored better with it on every wall-avoidance seed and set and lost no peg-in-hole seed to a late loss
spike; on the two-way implicit test it widened the spread (one of six runs 0.45 rad against at most 0.29 with
constant rates), and the surface and implicit benchmarks were not measured with it, so those keep constant rates."""


GRID_OBJECTIVES = ("blend", "centroid")
"""The test-time objectives that read a scene on its pixel grid (RGB images), and whose weights ``tto.motion``
``vertices`` blends the training motions with."""

AUTO_BLUR = {"vertices": 0.16, "embedding": 0.08}
"""``tto.blur`` where ``auto`` chooses it, by ``tto.motion``. With the vertex blend in tool space 0.16 of the image
side reads the peg-in-hole box position to a median 2-6 mm against 4-9 mm at 0.08 (3 seeds), and wall avoidance
succeeds alike; task C's implicit field (decoded at the embedding, scenes with distractors) lost at 0.16 (seed 0:
36.9 mm and 75 % with distractors, against 14-16 mm and 100 % at 0.08), so the embedding keeps the 0.08 it was
measured with (BENCHMARKS.md, "Tool space")."""


def resolved_config(config: Config, scene_modality: str) -> Config:
    """``config`` with no ``auto`` left, for training on scenes of the modality named ``scene_modality`` (the
    dataset's); a :class:`ConfigError` if ``model.scene`` names another modality."""
    scene = config.model.scene
    if scene.name == AUTO:
        scene = SceneOptions.defaults(scene_modality)
    elif scene.name != scene_modality:
        raise ConfigError(f"model.scene.name is {scene.name!r} but the dataset's scenes are {scene_modality!r}")
    modality = SCENE_MODALITIES.lookup(scene.name)
    train, tto = config.train, config.tto
    if train.final_lr_fraction == AUTO:
        measured = scene.name == "rgb" and config.model.motion.name == "explicit"
        train = dataclasses.replace(train, final_lr_fraction=AUTO_FINAL_LR_FRACTION if measured else 1.0)
    if tto.objective == AUTO:
        tto = dataclasses.replace(tto, objective="blend" if modality.blendable else "field")
    elif tto.objective in GRID_OBJECTIVES:
        modality.require_blendable()
    if tto.motion == AUTO:
        explicit = config.model.motion.name == "explicit"
        tto = dataclasses.replace(tto, motion="vertices" if tto.objective in GRID_OBJECTIVES and explicit else "embedding")
    if tto.blur == AUTO:
        tto = dataclasses.replace(tto, blur=AUTO_BLUR[tto.motion])
    return config.replace(model=dataclasses.replace(config.model, scene=scene), train=train, tto=tto)


def with_data_objective(config: Config, scene_modality: str, reading: CentroidReading | None) -> Config:
    """``config`` with an ``auto`` ``tto.objective`` chosen from the training scenes where they decide it: ``centroid``
    for the explicit motion field on blendable scenes (RGB images) of the modality named ``scene_modality`` where
    every training image changed in one patch (``reading``, :attr:`CentroidReading.one_object`: one object moved);
    otherwise unchanged (:func:`resolved_config` resolves it). Where the changed pixels form several patches (a
    wall growing while another moves) their centroid mixes them, and the blend reads the scene better; the implicit
    field keeps the ``blend`` its multi-valued benchmark was measured with (BENCHMARKS.md, "Reading the scene by its
    centroid")."""
    modality = SCENE_MODALITIES.lookup(scene_modality)
    chosen = config.tto.objective == AUTO and modality.blendable and config.model.motion.name == "explicit"
    if not chosen or reading is None or not reading.one_object:
        return config
    return config.replace(tto=dataclasses.replace(config.tto, objective="centroid"))


def resolved_for_training(config: Config, dataset: DemonstrationSet) -> tuple[Config, CentroidReading | None, list[Any]]:
    """``config`` resolved for training on ``dataset`` (:func:`with_data_objective`, then :func:`resolved_config`),
    the training scenes' centroid reading it was chosen with (``None`` where the modality has none or the scenes give
    none) and the training scenes as the run learns them (aligned for ``tto.align=reference``,
    :func:`nfmp.scenes.alignment.as_trained`)."""
    scenes = as_trained(dataset.scene_list(), dataset.scene_modality, config.tto.align)
    reading = SCENE_MODALITIES.lookup(dataset.scene_modality)().fit_centroid_reading(scenes)
    return resolved_config(with_data_objective(config, dataset.scene_modality, reading), dataset.scene_modality), reading, scenes


def resolved_motion_space(requested: str, dataset: DemonstrationSet) -> str:
    """``recorded`` or ``tool`` for a method asked for ``requested`` (:data:`nfmp.config.MOTION_SPACES`) on
    ``dataset``: ``auto`` learns tool poses where the dataset has a robot description (the peg-in-hole task is
    linear in the tool's space, not in joint space: BENCHMARKS.md, "Tool space"). ``tool`` without a robot
    description is refused when the method builds its :class:`nfmp.kinematics.tool_space.ToolSpace`."""
    if requested == AUTO:
        return "tool" if dataset.robot is not None else "recorded"
    return requested


def resolved_tool_space(requested: str, dataset: DemonstrationSet) -> ToolSpace | None:
    """The :class:`ToolSpace` a method asked for ``requested`` learns ``dataset`` in (:func:`resolved_motion_space`),
    or ``None`` where it learns the recorded columns."""
    return ToolSpace.of_dataset(dataset) if resolved_motion_space(requested, dataset) == "tool" else None
