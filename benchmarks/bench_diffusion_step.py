"""What one training step of a diffusion baseline costs on this machine, and what that makes its fits cost: floating
point operations per step (counted by torch's ``FlopCounterMode``), milliseconds per step (timed), the rate they
give, and the minutes of a fit at the config's budget. It answers whether a faster implementation could bring the
baseline's fits (and so the full benchmark with it) under a time limit, or whether the work itself is too much.

    .venv/bin/python benchmarks/bench_diffusion_step.py --data BENCH/data/peg-in-hole BENCH/data/wall-avoidance \\
        [--method diffusion-policy] [--preset demo] [--set KEY=VALUE] [--train train_3] [--threads 1] \\
        [--steps 200] [--seeds 3] [--workers 2] --out step_cost.json

Each task's training set is fitted four times through the method's own ``fit``: twice counted (1 and 11 steps) and
twice timed (20 and ``20 + --steps`` steps, nothing counted); the differences are one step's cost without the fit's
set-up and its final check. The step's work grows with the distinct scenes of a batch (each is encoded once), so
the mean over the steps is what a fit of that set pays. The projection at the end is the sum over the tasks of
``--seeds`` fits at the config's ``steps``, spread over ``--workers`` cores; the timing is only as good as the
machine is idle (the load average is printed beside it).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from nfmp.config import with_overrides
from nfmp.data import load_dataset
from nfmp.eval.statistics import machine
from nfmp.methods import METHODS

COUNTED_STEPS = 10
TIMING_WARMUP = 20


def _fit(method_cls, config, dataset, steps: int) -> float:
    """Fit ``dataset`` for ``steps`` steps (one check, after the last) and return its wall seconds."""
    step_config = with_overrides(config, [f"steps={steps}", f"validate_every={steps}", f"warmup_steps={min(config.warmup_steps, steps)}"])
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        method_cls(step_config).fit(dataset, Path(folder) / "run", seed=0, show_progress=False)
        return time.perf_counter() - started


def _counted(method_cls, config, dataset, steps: int) -> float:
    """The floating point operations of a fit of ``steps`` steps."""
    with FlopCounterMode(display=False) as counter:
        _fit(method_cls, config, dataset, steps)
    return float(counter.get_total_flops())


def step_cost(method_cls, config, dataset, timed_steps: int) -> dict:
    """One training step's GFLOP, milliseconds and GFLOP/s on ``dataset`` (see the module's docstring)."""
    gflop = (_counted(method_cls, config, dataset, 1 + COUNTED_STEPS) - _counted(method_cls, config, dataset, 1)) / COUNTED_STEPS / 1e9
    load_before = os.getloadavg()[0]
    short = _fit(method_cls, config, dataset, TIMING_WARMUP)
    long = _fit(method_cls, config, dataset, TIMING_WARMUP + timed_steps)
    ms = (long - short) / timed_steps * 1e3
    fit_minutes = ms * config.steps / 6e4
    return {
        "demos": len(dataset), "gflop_per_step": gflop, "ms_per_step": ms, "gflop_per_s": gflop / ms * 1e3,
        "fit_minutes": fit_minutes, "load_before": load_before, "load_after": os.getloadavg()[0],
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    diffusion = [name for name, cls in METHODS.items() if cls.family == "diffusion"]
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="task data folders (holding train_3, ...)")
    parser.add_argument("--method", default="diffusion-policy", choices=diffusion)
    parser.add_argument("--preset", default="demo")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override of the method (repeatable)")
    parser.add_argument("--train", default="train_3")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=200, help="timed steps per task")
    parser.add_argument("--seeds", type=int, default=3, help="fits per task in the projection")
    parser.add_argument("--workers", type=int, default=2, help="cores (one-thread workers) in the projection")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if args.steps < 1 or args.seeds < 1 or args.workers < 1:
        parser.error("--steps, --seeds and --workers must be at least 1")
    torch.set_num_threads(args.threads)
    method_cls = METHODS[args.method]
    config = with_overrides(method_cls.presets[args.preset], args.set)
    tasks = {}
    for folder in args.data:
        tasks[folder.name] = step_cost(method_cls, config, load_dataset(folder / args.train), args.steps)
        row = tasks[folder.name]
        print(
            f"{folder.name} ({row['demos']} demos): {row['gflop_per_step']:.2f} GFLOP a step, {row['ms_per_step']:.0f} ms "
            f"({row['gflop_per_s']:.0f} GFLOP/s; load {row['load_before']:.2f} -> {row['load_after']:.2f}), "
            f"a {config.steps}-step fit {row['fit_minutes']:.0f} min",
            flush=True,
        )
    total = sum(row["fit_minutes"] for row in tasks.values()) * args.seeds / args.workers
    print(f"{args.seeds} seeds of every task on {args.workers} workers: {total:.0f} min of {args.method} fits ({machine('cpu')})")
    report = {
        "method": args.method, "preset": args.preset, "overrides": args.set, "steps": config.steps, "threads": args.threads,
        "seeds": args.seeds, "workers": args.workers, "tasks": tasks, "projected_minutes": total,
        "machine": machine("cpu"), "date": time.strftime("%Y-%m-%d"),
    }  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
