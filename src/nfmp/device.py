"""Choosing the torch device from a command-line name."""

from __future__ import annotations

import torch

from nfmp.errors import ConfigError


def resolve_device(name: str) -> torch.device:
    """``cpu`` or ``cuda``; raise :class:`ConfigError` for anything else or a missing GPU."""
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError("--device cuda was asked for, but PyTorch sees no CUDA GPU here")
        return torch.device("cuda")
    raise ConfigError(f"unknown device {name!r}; choose cpu or cuda")
