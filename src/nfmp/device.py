"""Choosing the torch device from a command-line name, and the numeric precision the fields run in there."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path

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


def bf16_problem(device: torch.device) -> str | None:
    """Why bfloat16 autocast would not pay off on ``device`` (``None`` when it would): a CUDA GPU must support
    bf16; a CPU must have AMX or AVX-512 BF16 instructions (read from ``/proc/cpuinfo``), without which bf16
    matrix products are emulated and slower than fp32."""
    if device.type == "cuda":
        return None if torch.cuda.is_bf16_supported() else f"the GPU {torch.cuda.get_device_name(device)} has no bf16 support"
    flags, model = _cpu_flags_and_model()
    if flags is None:
        return "this system does not say which instructions its CPU has (no /proc/cpuinfo), so bf16 cannot be checked"
    if flags & {"amx_bf16", "avx512_bf16"}:
        return None
    return f"the CPU ({model}) has neither AMX nor AVX-512 BF16 instructions: bf16 would be emulated, slower than fp32"


def _cpu_flags_and_model() -> tuple[set[str] | None, str]:
    """The instruction-set flags and model name of the first CPU in ``/proc/cpuinfo`` (``None``, ``""`` without it)."""
    path = Path("/proc/cpuinfo")
    if not path.exists():
        return None, ""
    first = path.read_text().split("\n\n", 1)[0]
    entries = {key.strip(): value.strip() for key, _, value in (line.partition(":") for line in first.splitlines())}
    return set(entries.get("flags", "").split()), entries.get("model name", "unknown CPU")


def precision_context(device: torch.device, precision: str, option: str) -> Callable[[], AbstractContextManager]:
    """A factory of the context the fields run in for ``precision`` (``fp32``: nothing; ``bf16``: autocast on
    ``device``); raise :class:`ConfigError` naming ``option`` where bf16 does not pay off (:func:`bf16_problem`)."""
    if precision == "fp32":
        return nullcontext
    problem = bf16_problem(device) if precision == "bf16" else f"unknown precision {precision!r}"
    if problem:
        raise ConfigError(f"{option}={precision} was asked for, but {problem}; use {option}=fp32")
    return lambda: torch.autocast(device_type=device.type, dtype=torch.bfloat16)
