"""Safe checkpoints: tensors in safetensors, everything else as JSON in the same file's header. Never pickle."""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from nfmp.errors import CheckpointError

FORMAT_NAME = "nfmp-checkpoint"
FORMAT_VERSION = 1
_META_KEY = "nfmp"


def save_checkpoint(path: str | os.PathLike, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    """Write ``tensors`` and the JSON-serialisable ``meta`` to ``path`` atomically (write, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {_META_KEY: json.dumps({"format": FORMAT_NAME, "version": FORMAT_VERSION, **meta})}
    tmp = path.with_name(path.name + ".tmp")
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp), metadata=header)
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict]:
    """Read a checkpoint written by :func:`save_checkpoint`: ``(tensors, meta)``.

    Raises :class:`CheckpointError` naming the file if it is missing, truncated, corrupt or not an nfmp checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "checkpoint file does not exist")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as handle:
            header = handle.metadata() or {}
            tensors = {key: handle.get_tensor(key) for key in handle.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise CheckpointError(path, f"not a readable safetensors file (corrupt or truncated?): {err}") from None
    if _META_KEY not in header:
        raise CheckpointError(path, "a safetensors file, but not an nfmp checkpoint (no nfmp metadata)")
    try:
        meta = json.loads(header[_META_KEY])
    except json.JSONDecodeError as err:
        raise CheckpointError(path, f"nfmp metadata is not valid JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise CheckpointError(path, "not an nfmp checkpoint (wrong format tag)")
    if meta.get("version") != FORMAT_VERSION:
        raise CheckpointError(path, f"checkpoint format version {meta.get('version')!r}; this nfmp reads {FORMAT_VERSION}")
    return tensors, meta


def load_module_state(module: torch.nn.Module, tensors: dict[str, torch.Tensor], prefix: str, where: str) -> None:
    """Load ``prefix``-ed entries of ``tensors`` into ``module``, checking names and shapes exactly."""
    expected = module.state_dict()
    given = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
    missing = sorted(set(expected) - set(given))
    unexpected = sorted(set(given) - set(expected))
    if missing or unexpected:
        raise CheckpointError(where, f"weights do not match the model: missing {missing[:3]}, unexpected {unexpected[:3]}")
    for key, tensor in given.items():
        if tensor.shape != expected[key].shape:
            raise CheckpointError(where, f"weight {key!r} has shape {tuple(tensor.shape)}, the model expects {tuple(expected[key].shape)}")
    module.load_state_dict(given)
