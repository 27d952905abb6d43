"""Statistics over seeds (mean, sample std, count) and their text, and the machine a benchmark ran on, in words."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np
import torch


def seed_statistics(results: dict, metrics: tuple[str, ...]) -> dict:
    """``method -> set -> seed -> scores`` to ``method -> set -> metric -> {mean, std, n}`` over the seeds (sample
    std, ddof 1; 0 for one seed)."""
    return {name: {set_name: metric_statistics(seeds, metrics) for set_name, seeds in sets.items()} for name, sets in results.items()}


def metric_statistics(seeds: dict, metrics: tuple[str, ...]) -> dict:
    """``seed -> scores`` to ``metric -> {mean, std, n}`` over the seeds (sample std, ddof 1; 0 for one seed)."""
    summary = {}
    for metric in metrics:
        values = np.array([seed[metric] for seed in seeds.values()])
        std = float(values.std(ddof=1)) if len(values) > 1 else 0.0
        summary[metric] = {"mean": float(values.mean()), "std": std, "n": len(values)}
    return summary


def mean_std(entry: dict, scale: float, digits: int) -> str:
    """``mean ± std`` of a :func:`seed_statistics` entry times ``scale``, just the mean for one seed."""
    text = f"{scale * entry['mean']:.{digits}f}"
    return text + (f" ± {scale * entry['std']:.{digits}f}" if entry["n"] > 1 else "")


def machine(device: str) -> str:
    """The CPU (and GPU when used), core count and torch version, in words."""
    cpu = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        models = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")]
        cpu = models[0] if models else cpu
    words = f"{cpu}, {os.cpu_count()} logical CPUs, torch {torch.__version__} with {torch.get_num_threads()} thread(s)"
    if device == "cuda":
        words += f", GPU {torch.cuda.get_device_name()}"
    return words
