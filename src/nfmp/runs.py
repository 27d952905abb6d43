"""Run folders: where every method's trained model is written and read, in one place.

A run folder holds::

    model.safetensors         the fitted model: tensors, and JSON metadata {"run_version", "method", "config",
                              "dataset", "training", ...} in the same file's header (never pickle)
    run.json                  the same metadata, for people
    checkpoint.safetensors    NFMP only: the full training state every N steps (exact resume)
    log.jsonl                 NFMP only: one JSON line of losses per step

Run folders of earlier formats (1: before the modality plug-ins, 2: before the implicit motion field, and so on,
see :data:`RUN_VERSION`) are upgraded on reading; a folder of a newer format, or one whose modality this
installation does not know, is refused with a message that names it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from nfmp.checkpoint import load_checkpoint, save_checkpoint
from nfmp.errors import CheckpointError

MODEL_FILE = "model.safetensors"
STATE_FILE = "checkpoint.safetensors"
RUN_FILE = "run.json"
LOG_FILE = "log.jsonl"
RUN_VERSION = 11
"""11: ``tto.align``, ``tto.features``, the ``centroid`` test-time objective and a run's ``centroid_reading``; 10:
``motion_space`` (NFMP's ``model.motion_space``, the CNMP baselines' ``motion_space``), a run's
``tool_space``, ``tto.motion``; 9: ``model.scene`` / ``model.motion`` sections of the named modalities, ``model.motion_field``, ``auto``
spelled as such; 8: ``train.final_lr_fraction``; 7: ``tto.objective`` and ``tto.blur``; 6: ``train.steps`` counts passes over the demos, ``train.precision`` and
``tto.precision``; 5: ``model.surface``; 4: ``model.implicit.hold_start``; 3: ``model.implicit`` in the config
(2: modalities named in the config, ``scene_signature`` in the dataset summary; 1: RGB and explicit only)."""


def check_run_folder(run_dir: str | os.PathLike) -> None:
    """Refuse a run folder path that exists but is not a folder (e.g. ``--out`` names a file)."""
    if Path(run_dir).exists() and not Path(run_dir).is_dir():
        raise CheckpointError(run_dir, "exists and is not a folder; choose a folder for the run")


def model_path(path: str | os.PathLike) -> Path:
    """The ``model.safetensors`` of a run folder (or the file itself); :class:`CheckpointError` if there is none."""
    path = Path(path)
    if not path.is_dir():
        return path
    weights = path / MODEL_FILE
    if not weights.exists():
        if (path / STATE_FILE).exists():
            raise CheckpointError(path, "training has not finished (only checkpoint.safetensors); continue it with --resume")
        raise CheckpointError(path, "no model.safetensors here; is this an nfmp run folder?")
    return weights


def read_run(path: str | os.PathLike) -> tuple[Path, dict[str, torch.Tensor], dict]:
    """``(weights file, tensors, metadata)`` of a run folder or model file, the metadata upgraded to this format."""
    weights = model_path(path)
    tensors, meta = load_checkpoint(weights)
    return weights, tensors, upgrade_meta(meta, weights)


def read_state(path: Path) -> tuple[dict[str, torch.Tensor], dict]:
    """A training-state checkpoint (``checkpoint.safetensors``), its metadata upgraded like :func:`read_run`'s."""
    tensors, meta = load_checkpoint(path)
    return tensors, upgrade_meta(meta, path)


def write_run(run_dir: str | os.PathLike, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    """Write ``model.safetensors`` (atomically) and ``run.json`` into ``run_dir``."""
    run_dir = Path(run_dir)
    meta = stamped(meta)
    save_checkpoint(run_dir / MODEL_FILE, tensors, meta)
    write_run_json(run_dir, meta)


def write_run_json(run_dir: Path, meta: dict) -> None:
    """``run.json``: the run's metadata for people (the weights file carries the same)."""
    (Path(run_dir) / RUN_FILE).write_text(json.dumps(stamped(meta), indent=2) + "\n")


def stamped(meta: dict) -> dict:
    """``meta`` with this run format's version."""
    return {"run_version": RUN_VERSION, **meta}


def upgrade_meta(meta: dict, where: str | os.PathLike) -> dict:
    """Bring run metadata of an older run format to :data:`RUN_VERSION`, one step per format; refuse a newer one."""
    version = meta.get("run_version", 1)
    if not isinstance(version, int) or version > RUN_VERSION:
        raise CheckpointError(where, f"was written by a newer nfmp (run format {version!r}); this one reads up to {RUN_VERSION}")
    upgraded = json.loads(json.dumps(meta))
    for step in range(version, RUN_VERSION):
        if step in _UPGRADES:
            upgraded = _UPGRADES[step](upgraded)
    upgraded["run_version"] = RUN_VERSION
    return upgraded


def _from_v1(meta: dict) -> dict:
    """v1: RGB scenes and explicit motion only; the scene's modality sat in the model spec and its shape was
    ``scene_shape``. Entries that are missing are left missing, for the reader to report."""
    dataset = meta.get("dataset")
    if isinstance(dataset, dict) and "scene_shape" in dataset:
        dataset["scene_signature"] = dataset.pop("scene_shape")
    spec, config = meta.get("spec"), meta.get("config")
    if isinstance(spec, dict) and "scene_modality" in spec and isinstance(config, dict) and isinstance(config.get("model"), dict):
        config["model"] = {"scene_modality": spec.pop("scene_modality"), "motion_modality": "explicit", **config["model"]}
    return meta


def _from_v3(meta: dict) -> dict:
    """v3: implicit extraction moved the start of the trajectory too; ``hold_start`` False keeps that behaviour
    for such a run. (v2 and v4 had no implicit and no surface options: format 9 keeps only the options of the
    modalities a run names, so those runs need none.)"""
    implicit = _section(meta, "model", "implicit")
    if implicit is not None and "hold_start" not in implicit:
        implicit["hold_start"] = False
    return meta


def _from_v5(meta: dict) -> dict:
    """v5: ``train.steps`` counted optimiser steps and everything ran in fp32. A run that drew fewer demos per step
    than it had gets the pass count that gives its optimiser steps (rounded up where they do not divide; such a
    run's batches were drawn another way, so a resumed one does not repeat them); both precisions are ``fp32``."""
    train, tto, dataset = _section(meta, "train"), _section(meta, "tto"), meta.get("dataset")
    for section in (train, tto):
        if section is not None:
            section.setdefault("precision", "fp32")
    demos = len(dataset.get("demo_names", ())) if isinstance(dataset, dict) else 0
    if train is not None and isinstance(train.get("steps"), int) and isinstance(train.get("demos_per_step"), int):
        if 0 < train["demos_per_step"] < demos:
            train["steps"] = -(-train["steps"] * train["demos_per_step"] // demos)
    return meta


def _from_v6(meta: dict) -> dict:
    """v6: test-time optimisation minimised the scene field's loss alone; such a run keeps ``tto.objective``
    ``field``, as it was calibrated and scored (``--set tto.objective=blend`` switches it)."""
    tto = _section(meta, "tto")
    if tto is not None:
        tto.setdefault("objective", "field")
        tto.setdefault("blur", 0.08)  # the default of formats 7-9
    return meta


def _from_v7(meta: dict) -> dict:
    """v7: the learning rates were constant through training: ``train.final_lr_fraction`` 1."""
    train = _section(meta, "train")
    if train is not None:
        train.setdefault("final_lr_fraction", 1.0)
    return meta


def _from_v8(meta: dict) -> dict:
    """v8: every run carried every modality's options (``model.implicit``, ``model.surface``) beside the names
    ``model.scene_modality`` / ``model.motion_modality``, and ``model.motion`` sized the motion field. Now the
    sections ``model.scene`` and ``model.motion`` name the modality and carry its options alone, and the motion
    field's size is ``model.motion_field``. A ``tto.objective`` still ``auto`` is resolved when the run is read
    (:func:`nfmp.auto.resolved_config`)."""
    model = _section(meta, "model")
    if model is None or "scene_modality" not in model:
        return meta
    scene, motion = model.pop("scene_modality"), model.pop("motion_modality", "explicit")
    own = {"scene": model.pop("surface", None) if scene == "sdf" else None, "motion": model.pop("implicit", None) if motion == "implicit" else None}
    model.pop("surface", None)
    model.pop("implicit", None)
    if "motion" in model:
        model["motion_field"] = model.pop("motion")
    model["scene"] = {"name": scene, **(own["scene"] or {})}
    model["motion"] = {"name": motion, **(own["motion"] or {})}
    return meta


CNMP_METHODS_AT_V9 = ("tp-cnmp", "tp-cnmp-encoder", "c-cnmp", "c-cnmp-dcgan")
"""The methods whose config was a CNMP config when format 10 added ``motion_space`` to it."""


def _from_v9(meta: dict) -> dict:
    """v9: every method learned the dataset's own columns (``motion_space`` ``recorded``), and NFMP decoded the motion
    at the hull embedding (``tto.motion`` ``embedding``)."""
    config = meta.get("config")
    if not isinstance(config, dict):
        return meta
    if meta.get("method", "nfmp") == "nfmp" and isinstance(config.get("model"), dict):
        config["model"].setdefault("motion_space", "recorded")
        if isinstance(config.get("tto"), dict):
            config["tto"].setdefault("motion", "embedding")
    elif meta.get("method") in CNMP_METHODS_AT_V9:
        config.setdefault("motion_space", "recorded")
    return meta


def _from_v10(meta: dict) -> dict:
    """v10: NFMP took every scene as it was (``tto.align`` ``none``) and blended colours (``tto.features``)."""
    tto = _section(meta, "tto")
    if tto is not None:
        tto.setdefault("align", "none")
        tto.setdefault("features", "colour")
    return meta


_UPGRADES = {1: _from_v1, 3: _from_v3, 5: _from_v5, 6: _from_v6, 7: _from_v7, 8: _from_v8, 9: _from_v9, 10: _from_v10}
"""The step that brings metadata of format ``k`` to ``k + 1`` (a format missing here needs none)."""


def _section(meta: dict, *path: str) -> dict | None:
    """The ``config.<path>`` entry of an NFMP run's metadata when it is a mapping, else ``None``."""
    node = meta.get("config") if meta.get("method", "nfmp") == "nfmp" else None
    for key in path:
        node = node.get(key) if isinstance(node, dict) else None
    return node if isinstance(node, dict) else None
