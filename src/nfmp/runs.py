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

import dataclasses
import json
import os
from pathlib import Path

import torch

from nfmp.checkpoint import load_checkpoint, save_checkpoint
from nfmp.config import ImplicitConfig, SurfaceConfig, TTOConfig
from nfmp.errors import CheckpointError

MODEL_FILE = "model.safetensors"
STATE_FILE = "checkpoint.safetensors"
RUN_FILE = "run.json"
LOG_FILE = "log.jsonl"
RUN_VERSION = 8
"""8: ``train.final_lr_fraction``; 7: ``tto.objective`` and ``tto.blur``; 6: ``train.steps`` counts passes over the demos, ``train.precision`` and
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
    """Bring run metadata of an older run format to :data:`RUN_VERSION`; refuse a newer one."""
    version = meta.get("run_version", 1)
    if not isinstance(version, int) or version > RUN_VERSION:
        raise CheckpointError(where, f"was written by a newer nfmp (run format {version!r}); this one reads up to {RUN_VERSION}")
    if version == 1:
        meta = _upgrade_from_v1(meta)
    if version <= 2:
        meta = _upgrade_from_v2(meta)
    if version <= 3:
        meta = _upgrade_from_v3(meta)
    if version <= 4:
        meta = _upgrade_from_v4(meta)
    if version <= 5:
        meta = _upgrade_from_v5(meta)
    if version <= 6:
        meta = _upgrade_from_v6(meta)
    if version <= 7:
        meta = _upgrade_from_v7(meta)
    return meta


def _upgrade_from_v1(meta: dict) -> dict:
    """v1: RGB scenes and explicit motion only; the scene's modality sat in the model spec and its shape was
    ``scene_shape``. Entries that are missing are left missing, for the reader to report."""
    meta = json.loads(json.dumps(meta))
    dataset = meta.get("dataset")
    if isinstance(dataset, dict) and "scene_shape" in dataset:
        dataset["scene_signature"] = dataset.pop("scene_shape")
    spec, config = meta.get("spec"), meta.get("config")
    if isinstance(spec, dict) and "scene_modality" in spec and isinstance(config, dict) and isinstance(config.get("model"), dict):
        config["model"] = {"scene_modality": spec.pop("scene_modality"), "motion_modality": "explicit", **config["model"]}
    meta["run_version"] = 2
    return meta


def _upgrade_from_v2(meta: dict) -> dict:
    """v2: no implicit motion modality, so an NFMP config has no ``model.implicit`` options; the defaults stand in
    (an explicit run never reads them)."""
    return _with_model_defaults(meta, "implicit", ImplicitConfig(), 3)


def _upgrade_from_v3(meta: dict) -> dict:
    """v3: implicit extraction moved the start of the trajectory too; ``model.implicit.hold_start`` False keeps
    that behaviour for such a run."""
    meta = json.loads(json.dumps(meta))
    model = _nfmp_model_config(meta)
    implicit = model.get("implicit") if isinstance(model, dict) else None
    if isinstance(implicit, dict) and "hold_start" not in implicit:
        implicit["hold_start"] = False
    meta["run_version"] = 4
    return meta


def _upgrade_from_v4(meta: dict) -> dict:
    """v4: no surface scene modality, so an NFMP config has no ``model.surface`` options; the defaults stand in
    (an RGB run never reads them)."""
    return _with_model_defaults(meta, "surface", SurfaceConfig(), 5)


def _upgrade_from_v5(meta: dict) -> dict:
    """v5: ``train.steps`` counted optimiser steps and everything ran in fp32. A run that drew fewer demos per step
    than it had gets the pass count that gives its optimiser steps (rounded up where they do not divide; such a
    run's batches were drawn another way, so a resumed one does not repeat them); both precisions are ``fp32``."""
    meta = json.loads(json.dumps(meta))
    config = meta.get("config")
    if meta.get("method", "nfmp") == "nfmp" and isinstance(config, dict):
        train, tto, dataset = config.get("train"), config.get("tto"), meta.get("dataset")
        for section in (train, tto):
            if isinstance(section, dict):
                section.setdefault("precision", "fp32")
        demos = len(dataset.get("demo_names", ())) if isinstance(dataset, dict) else 0
        if isinstance(train, dict) and isinstance(train.get("steps"), int) and isinstance(train.get("demos_per_step"), int):
            if 0 < train["demos_per_step"] < demos:
                train["steps"] = -(-train["steps"] * train["demos_per_step"] // demos)
    meta["run_version"] = 6
    return meta


def _upgrade_from_v6(meta: dict) -> dict:
    """v6: test-time optimisation minimised the scene field's loss alone; such a run keeps ``tto.objective``
    ``field``, as it was calibrated and scored (``--set tto.objective=blend`` switches it)."""
    meta = json.loads(json.dumps(meta))
    config = meta.get("config")
    tto = config.get("tto") if meta.get("method", "nfmp") == "nfmp" and isinstance(config, dict) else None
    if isinstance(tto, dict):
        tto.setdefault("objective", "field")
        tto.setdefault("blur", TTOConfig.blur)
    meta["run_version"] = 7
    return meta


def _upgrade_from_v7(meta: dict) -> dict:
    """v7: the learning rates were constant through training: ``train.final_lr_fraction`` 1."""
    meta = json.loads(json.dumps(meta))
    config = meta.get("config")
    train = config.get("train") if meta.get("method", "nfmp") == "nfmp" and isinstance(config, dict) else None
    if isinstance(train, dict):
        train.setdefault("final_lr_fraction", 1.0)
    meta["run_version"] = RUN_VERSION
    return meta


def _with_model_defaults(meta: dict, section: str, defaults: object, version: int) -> dict:
    """A copy of ``meta`` at run format ``version`` whose NFMP config has the ``model.<section>`` options of the
    dataclass ``defaults`` where it had none."""
    meta = json.loads(json.dumps(meta))
    model = _nfmp_model_config(meta)
    if isinstance(model, dict) and section not in model:
        model[section] = dataclasses.asdict(defaults)
    meta["run_version"] = version
    return meta


def _nfmp_model_config(meta: dict) -> dict | None:
    """The ``config.model`` entry of an NFMP run's metadata, if it has one."""
    config = meta.get("config")
    return config.get("model") if isinstance(config, dict) and meta.get("method", "nfmp") == "nfmp" else None
