"""Safe checkpoints: tensors in safetensors, everything else as JSON in the same file's header. Never pickle.

Every checkpoint records a SHA-256 digest of its tensors (names, dtypes, shapes and bytes) and loading verifies it,
so a file damaged after it was written is refused instead of giving NaN or wrong trajectories; a floating-point
tensor with NaN or infinite values is refused too. (Files written before the digest existed load without it.)
"""

from __future__ import annotations

import hashlib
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
_DIGEST_KEY = "tensors_sha256"


def tensor_digest(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 (hex) of every tensor's name, dtype, shape and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach().contiguous().cpu()
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def save_checkpoint(path: str | os.PathLike, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    """Write ``tensors`` and the JSON-serialisable ``meta`` to ``path`` atomically (write, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    header = {_META_KEY: json.dumps({"format": FORMAT_NAME, "version": FORMAT_VERSION, **meta, _DIGEST_KEY: tensor_digest(tensors)})}
    tmp = path.with_name(path.name + ".tmp")
    try:
        save_file(tensors, str(tmp), metadata=header)
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a failed write leaves the previous file and no .tmp behind
        raise


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict]:
    """Read a checkpoint written by :func:`save_checkpoint`: ``(tensors, meta)``.

    Raises :class:`CheckpointError` naming the file if it is missing, truncated, corrupt, damaged (its tensors do
    not match their recorded digest), holds non-finite weights, or is not an nfmp checkpoint.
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
    recorded = meta.pop(_DIGEST_KEY, None)
    if recorded is not None and recorded != tensor_digest(tensors):
        raise CheckpointError(path, "its tensors do not match the digest recorded when it was written: the file is damaged")
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise CheckpointError(path, f"tensor {name!r} has NaN or infinite values")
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
