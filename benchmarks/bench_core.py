"""Time one training step (9 demos) and test-time optimisation per scene (16 scenes together; the step-based
``field`` objective per step and, for images, the ``blend`` objective per call) for each preset
and hypernetwork form, on 128x128 RGB scenes and on surface scenes (``sdf``: 50,000 signed-distance samples per
scene, as fused depth gives them), with peak memory.

Each configuration runs in its own process (so peak RSS is its own); the step times are medians. Run:

    .venv/bin/python benchmarks/bench_core.py [--repeats 10] [--only paper] [--modality rgb|sdf] \
        [--precision fp32,bf16] [--device cpu|cuda]

(``--precision fp32,bf16`` times every configuration in both precisions, one after the other in the same run; bf16
is skipped, with the reason, where the hardware lacks it: :func:`nfmp.device.bf16_problem`) and it prints a
Markdown table for BENCHMARKS.md. Nothing else should run on the machine meanwhile: two torch processes on 2
cores slow each other down many times over.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time

VARIANTS = [
    ("demo", "fused", "rgb"),
    ("paper", "fused", "rgb"),
    ("paper", "per-tensor", "rgb"),
    ("official", "per-tensor", "rgb"),
    ("official", "fused", "rgb"),
    ("demo", "fused", "sdf"),
    ("paper", "fused", "sdf"),
]
SURFACE_SAMPLES = 50000


def measure(preset_name: str, form: str, modality: str, precision: str, device: str, repeats: int, pixels: int | None, tto_steps: int) -> dict:
    """Runs in the child process: returns the timings of one configuration."""
    import numpy as np
    import torch

    from nfmp.codecs import SurfaceSamples
    from nfmp.config import preset, with_overrides
    from nfmp.data import Demonstration, DemonstrationSet, Trajectory
    from nfmp.train import Trainer
    from nfmp.tto import test_time_optimise

    # The step-based TTO (``field``) is timed per step; the ``blend`` objective, the default for images, is timed
    # on its own below (it takes no steps).
    overrides = [f"model.hyper.form={form}", "train.demos_per_step=0", f"train.precision={precision}", f"tto.precision={precision}", "tto.objective=field"]
    if pixels:
        overrides += [f"train.pixels_per_scene={pixels}", f"tto.pixels_per_scene={pixels}"]
    config = with_overrides(preset(preset_name), overrides)
    rng = np.random.default_rng(0)

    bounds = np.array([[0.0, 0.0, 0.0], [0.4, 0.4, 0.3]])

    def scene():
        if modality == "rgb":
            return rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
        points = rng.uniform(bounds[0], bounds[1], (SURFACE_SAMPLES, 3)).astype(np.float32)
        return SurfaceSamples(points, rng.normal(0.0, 0.02, SURFACE_SAMPLES).astype(np.float32), bounds)

    def demos(count: int, prefix: str) -> list[Demonstration]:
        return [Demonstration(f"{prefix}{i}", scene(), [Trajectory(rng.normal(size=(100, 6)))]) for i in range(count)]

    dataset = DemonstrationSet("bench", modality, [f"j{i}" for i in range(6)], "rad", demos(9, "d"))
    with tempfile.TemporaryDirectory() as folder:
        trainer = Trainer(dataset, config, folder, device=device)
        step_times = []
        for index in range(repeats + 3):
            started = time.perf_counter()
            trainer.train_step()
            if device == "cuda":
                torch.cuda.synchronize()
            if index >= 3:
                step_times.append(time.perf_counter() - started)
    scenes = [d.scene for d in demos(16, "t")]

    def tto_seconds(steps: int, objective: str = "field") -> float:
        """Median of 3 runs: one run of a few steps is too short to time on a shared machine."""
        tto = dataclasses.replace(config.tto, steps=steps, objective=objective)
        seconds = []
        for _ in range(3):
            started = time.perf_counter()
            test_time_optimise(trainer.model, scenes, tto, batch_size=16)
            seconds.append(time.perf_counter() - started)
        return float(np.median(seconds))

    # TTO has a fixed part (scoring every training embedding to pick the start, the final full-image error) and a
    # per-step part: two runs of different lengths separate them.
    short = tto_seconds(2)
    per_step = (tto_seconds(2 + tto_steps) - short) / tto_steps
    fixed = max(short - 2 * per_step, 0.0)
    blend = tto_seconds(config.tto.steps, "blend") / 16 if trainer.model.scene_modality.blendable else None
    return {
        "preset": preset_name,
        "form": form,
        "modality": modality,
        "precision": precision,
        "device": device,
        "parameters": sum(p.numel() for p in trainer.model.parameters()),
        "pixels": config.train.pixels_per_scene,
        "train_step_ms": 1000 * float(np.median(step_times)),
        "train_step_ms_min": 1000 * float(np.min(step_times)),
        "tto_steps": config.tto.steps,
        "tto_pixels": config.tto.pixels_per_scene,
        "tto_step_ms_16_scenes": 1000 * per_step,
        "tto_fixed_s_16_scenes": fixed,
        "tto_s_per_scene": (fixed + per_step * config.tto.steps) / 16,
        "tto_blend_s_per_scene": blend,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "threads": torch.get_num_threads(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=10, help="timed training steps per configuration")
    parser.add_argument("--tto-steps", type=int, default=10, help="timed TTO steps (scaled to the preset's count)")
    parser.add_argument("--only", help="only this preset")
    parser.add_argument("--modality", choices=["rgb", "sdf"], help="only this scene modality")
    parser.add_argument("--pixels", type=int, help="pixels (samples) per scene for every preset (default: each preset's own)")
    parser.add_argument("--precision", default="fp32", help="comma-separated: fp32, bf16 (default fp32)")
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(*args.child, args.repeats, args.pixels, args.tto_steps)))
        return
    import torch

    from nfmp.device import bf16_problem

    precisions = args.precision.split(",")
    problem = bf16_problem(torch.device(args.device)) if "bf16" in precisions else None
    if problem:
        print(f"bf16 skipped: {problem}", file=sys.stderr)
        precisions.remove("bf16")
    rows = []
    for (preset_name, form, modality), precision in itertools.product(VARIANTS, precisions):
        if (args.only and preset_name != args.only) or (args.modality and modality != args.modality):
            continue
        command = [sys.executable, __file__, "--child", preset_name, form, modality, precision, args.device]
        command += ["--repeats", str(args.repeats), "--tto-steps", str(args.tto_steps)]
        if args.pixels:
            command += ["--pixels", str(args.pixels)]
        output = subprocess.run(command, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(output.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), file=sys.stderr)
    from nfmp.eval.statistics import machine

    print(f"\nmachine: {machine(args.device)}, Python {platform.python_version()}, date {time.strftime('%Y-%m-%d')}")
    print("| preset | hypernet | scenes | precision | parameters | train pixels/scene | train step, 9 demos (median ms) | TTO pixels/scene | field TTO step, 16 scenes (ms) | field TTO fixed, 16 scenes (s) | field TTO per scene (s, preset's steps) | blend TTO per scene (s) | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['preset']} | {r['form']} | {r['modality']} | {r['precision']} | {r['parameters'] / 1e6:.2f} M | {r['pixels']} | {r['train_step_ms']:.0f} | "
            f"{r['tto_pixels']} | {r['tto_step_ms_16_scenes']:.0f} | {r['tto_fixed_s_16_scenes']:.1f} | {r['tto_s_per_scene']:.2f} ({r['tto_steps']} steps) | "
            f"{'n/a' if r['tto_blend_s_per_scene'] is None else format(r['tto_blend_s_per_scene'], '.3f')} | {r['peak_rss_mb']:.0f} |"
        )


if __name__ == "__main__":
    main()
