"""Random generators seeded from a seed, a purpose and a scene's content (:func:`content_generator`), so that
what is drawn for one scene depends on that scene alone, not on the other scenes beside it or on its place among
them."""

from __future__ import annotations

import hashlib

import torch


def content_generator(seed: int, purpose: str, digest: bytes) -> torch.Generator:
    """A CPU generator seeded from ``seed``, what it is for (``purpose``, so that two uses of one scene draw
    different numbers) and the scene's content ``digest`` (any bytes that equal scenes share, e.g. a SHA-256)."""
    key = hashlib.sha256(f"{seed} {purpose} ".encode() + digest).digest()
    return torch.Generator().manual_seed(int.from_bytes(key[:8], "little") >> 1)
