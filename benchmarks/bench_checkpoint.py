"""What the checkpoint integrity check costs: the SHA-256 digest of a model's tensors and the finiteness scan,
against the whole load, for the NFMP model of every preset (9 training scenes, RGB, 6 joints):

    .venv/bin/python benchmarks/bench_checkpoint.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import torch

from nfmp.checkpoint import load_checkpoint, save_checkpoint, tensor_digest
from nfmp.config import PRESETS
from nfmp.eval.statistics import machine
from nfmp.model import NFMP, ModelSpec


def _median_ms(action, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        action()
        times.append(1000.0 * (time.perf_counter() - started))
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(machine("cpu"))
    print("| preset | weights (MB) | digest (ms) | finiteness scan (ms) | whole load, checks included (ms) |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for name, config in PRESETS.items():
            model_config = dataclasses.replace(config.model, scene_modality="rgb")
            tensors = {f"model.{k}": v for k, v in NFMP(model_config, ModelSpec(9, 2, 3, 6)).state_dict().items()}
            path = Path(folder) / f"{name}.safetensors"
            save_checkpoint(path, tensors, {"preset": name})
            size = sum(t.numel() * t.element_size() for t in tensors.values()) / 1e6
            digest = _median_ms(lambda: tensor_digest(tensors), args.repeats)
            scan = _median_ms(lambda: [torch.isfinite(t).all() for t in tensors.values() if t.is_floating_point()], args.repeats)
            load = _median_ms(lambda: load_checkpoint(path), args.repeats)
            print(f"| {name} | {size:.1f} | {digest:.1f} | {scan:.1f} | {load:.1f} |", flush=True)


if __name__ == "__main__":
    main()
