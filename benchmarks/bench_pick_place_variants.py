"""Implicit-field settings on pick-place-wall (the paper's task C): which choices make both modes work in simulation.

Generates the 3x3 training grid and the 12 unseen scenes (or reuses them in ``--data``), trains NFMP with the
implicit motion field once per variant (``name=key=value;key=value``; the default list is the one that chose
the defaults of :class:`nfmp.motions.ImplicitOptions`) and scores every variant on the unseen scenes with
:func:`nfmp.eval.multi_valued.score_modes`, with the start of extraction held and free (``hold_start``) and at
each extraction ``--smoothness`` (inference-only settings, so one training serves them all):

    .venv/bin/python benchmarks/bench_pick_place_variants.py --data /tmp/ppw-bench [--seed 0] [--variant NAME=K=V;K=V ...] [--smoothness 0.001 0.01]

Prints one row per variant and start: best-mode success, both modes found and succeeding, position error (mm),
the mean distance of the extracted start from the cube (mm) and the training time.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from nfmp.config import preset, with_overrides
from nfmp.eval.multi_valued import SETS, TASK, predicted_modes, score_modes
from nfmp.eval.runner import generated_dataset, simulator_world
from nfmp.eval.statistics import machine
from nfmp.methods import NFMPMethod, load_method

OLD = "model.motion.time_scale=0.5;model.motion.clip=0.5;model.motion.noise_scales=0.005,0.02,0.08;model.motion.near_share=0.5"
FINE = "model.motion.clip=0.3;model.motion.noise_scales=0.003,0.01,0.04;model.motion.near_share=0.7"
VARIANTS = (
    f"previous defaults={OLD}",
    f"finer samples, time 0.5={FINE};model.motion.time_scale=0.5",
    f"finer samples, time 1={FINE};model.motion.time_scale=1.0",
    f"finer samples, time 2 (defaults)={FINE};model.motion.time_scale=2.0",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="folder for the datasets and runs (reused)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variant", action="append", help="NAME=key=value;key=value (repeatable; default: the list above)")
    parser.add_argument("--smoothness", type=float, nargs="+", default=[0.001, 0.01], help="extraction smoothness values to score")
    args = parser.parse_args()
    train = generated_dataset(args.data / "train_3", TASK, SETS["train_3"], 128, progress=True)
    test = generated_dataset(args.data / "test", TASK, SETS["test"], 128, progress=True)
    steps = train.metadata["trajectory_steps"]
    start = train.trajectory_groups(steps)[0][0, 0]
    world = simulator_world(TASK)
    print(f"{TASK}, seed {args.seed}, 12 unseen scenes; {machine('cpu')}")
    print("| variant | start | smoothness | best mode succeeds | both succeed | position error (mm) | start off the cube (mm) | train (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for spec in args.variant or VARIANTS:
        name, _, overrides = spec.partition("=")
        run_dir = args.data / "runs" / f"{name.replace(' ', '_').replace(',', '').replace('(', '').replace(')', '')}_seed_{args.seed}"
        if not (run_dir / "model.safetensors").exists():
            config = with_overrides(preset("demo"), ["model.motion.name=implicit", *overrides.split(";")])
            started = time.perf_counter()
            NFMPMethod(config).fit(train, run_dir, seed=args.seed, show_progress=False)
            seconds = time.perf_counter() - started
        else:
            seconds = float("nan")
        method = load_method(run_dir)
        motion = method.run.model.motion_field
        for hold in (False, True):
            for smoothness in args.smoothness:
                motion.settings = dataclasses.replace(motion.settings, hold_start=hold, smoothness=smoothness)
                modes, extraction, starts, _ = predicted_modes(method, test, steps)
                scores = score_modes(modes, test, world, steps, extraction, starts)
                off = 1000 * np.mean([np.linalg.norm(group[:, 0] - start, axis=-1).mean() for group in modes])
                print(
                    f"| {name} | {'held' if hold else 'free'} | {smoothness:g} | {100 * scores['success_best']:.0f} % | "
                    f"{100 * scores['both_succeed']:.0f} % | {scores['position_error_mm']:.1f} | {off:.1f} | {seconds:.0f} |",
                    flush=True,
                )
    world.close()


if __name__ == "__main__":
    main()
