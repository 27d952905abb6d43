"""Re-planning at camera rate (issue 14): a demo-preset NFMP run on the peg-in-hole 3x3 training grid follows a
simulated sequence in which the box moves --step-mm per frame. Every frame is planned cold (the run's TTO config,
from its best training demo) and by :class:`nfmp.replan.Replanner` warm-started from the previous frame with a few
settings of steps x pixels x learning rate, and with the blend objective (``tto.objective=blend``, which solves
every frame exactly on a basis rendered at the first frame); per setting the latency (median and p95 over the frames after the first, ms; the
process CPU time of every thread too: with --threads 1, a measure of the work that other load on a shared
machine hardly inflates) and the joint error
to the expert (mean over every frame, degrees) against cold, and how many frames the recheck restarted from a
training demo. Then the default on the same frames with a jump (frames 0..49, then 99 down to 50), with and without
the recheck. Prints Markdown tables:

    .venv/bin/python benchmarks/bench_replan.py [--run RUN_DIR] [--work DIR] [--frames 100] [--step-mm 2] [--threads 2]

Without --run it generates the training grid and trains a demo-preset run in --work (3-4 minutes on one core).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from nfmp.config import preset
from nfmp.data import load_dataset
from nfmp.errors import NfmpError
from nfmp.eval.statistics import machine
from nfmp.metrics import joint_error
from nfmp.predict import load_run
from nfmp.replan import ReplanConfig, Replanner
from nfmp.sim.generate import generate
from nfmp.train import train

HEADER = (
    "| planning | latency median (ms) | p95 (ms) | CPU time median (ms) | speed-up | joint error mean (deg) | error / cold | restarts from a demo |\n"
    "|---|---|---|---|---|---|---|---|"
)
SETTINGS = ((5, 256, 0.03), (5, 1024, 0.03), (10, 256, 0.03), (10, 1024, 0.03), (8, 1024, 0.05), (10, 512, 0.05), (20, 1024, 0.03), (75, 1024, 0.1))
"""Warm-start settings measured: (TTO steps, pixels per step, lr)."""


def sequence(work: Path, frames: int, step_mm: float, seed: int):
    """The peg-in-hole sequence of ``frames`` frames, generated into ``work`` unless it is there already."""
    folder = work / f"peg_sequence_{frames}_{step_mm:g}mm_seed{seed}"
    try:
        dataset = load_dataset(folder)
        if dataset.metadata.get("sequence") == frames and dataset.metadata.get("step_mm") == step_mm and dataset.metadata.get("seed") == seed:
            return dataset
    except NfmpError:
        pass
    return generate("peg-in-hole", folder, overwrite=True, grid=None, sequence=frames, step_mm=step_mm, seed=seed, progress=True)


def replay(planner: Replanner, scenes: list, experts: np.ndarray, cold: bool) -> dict:
    """Plan every frame (``cold``: each from scratch); latency in ms of the frames after the first (every frame
    when ``cold``), joint error in degrees of every frame, and the count of frames restarted from a demo."""
    planner.reset()
    frames, cpu = [], []
    for scene in scenes:
        if cold:
            planner.reset()
        started = time.process_time()
        frames.append(planner.plan(scene))
        cpu.append(time.process_time() - started)
    errors = np.degrees(joint_error(np.stack([f.trajectory for f in frames]), experts))
    kept = [cold or f.start != "cold" for f in frames]
    latency = 1000 * np.array([f.seconds for f in frames])[kept]
    return {"latency": latency, "cpu": 1000 * np.array(cpu)[kept], "errors": errors, "restarts": sum(f.start == "demo" for f in frames)}


def row(label: str, result: dict, reference: dict | None) -> str:
    median, p95 = np.percentile(result["latency"], [50, 95])
    mean = result["errors"].mean()
    ratio = "1" if reference is None else f"{mean / reference['errors'].mean():.3f}"
    speed = "1" if reference is None else f"{np.median(reference['latency']) / median:.1f}x"
    return f"| {label} | {median:.1f} | {p95:.1f} | {np.median(result['cpu']):.1f} | {speed} | {mean:.3f} | {ratio} | {result['restarts']} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, help="a demo-preset peg-in-hole NFMP run trained on the 3x3 grid (default: train one in --work)")
    parser.add_argument("--work", type=Path, default=Path("/tmp/bench_replan"), help="folder for the generated data and run")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--step-mm", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=0, help="seed of the sequence")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"machine: {machine('cpu')}")
    run_dir = args.run
    if run_dir is None:
        run_dir = args.work / "run"
        if not (run_dir / "model.safetensors").exists():
            grid = generate("peg-in-hole", args.work / "train_3", overwrite=True, grid=3, progress=True)
            train(grid, preset("demo"), run_dir, show_progress=True)
    run = load_run(run_dir)
    frames = sequence(args.work, args.frames, args.step_mm, args.seed)
    scenes, experts = frames.scene_list(), frames.trajectories(run.dataset.trajectory_steps)
    print(f"run {run_dir} ({run.config.preset} preset, tto {run.config.tto.steps} steps x {run.config.tto.pixels_per_scene} px); "
          f"{len(scenes)} frames, box moving {args.step_mm:g} mm per frame, seed {args.seed}\n")

    Replanner(run).plan(scenes[0])  # warm-up: first calls allocate
    cold = replay(Replanner(run), scenes, experts, cold=True)
    print(HEADER)
    print(row(f"cold TTO, {run.config.tto.steps} steps x {run.config.tto.pixels_per_scene} px", cold, None), flush=True)
    for steps, pixels, lr in SETTINGS:
        result = replay(Replanner(run, ReplanConfig(steps, pixels, lr)), scenes, experts, cold=False)
        print(row(f"warm, {steps} steps x {pixels} px, lr {lr:g}", result, cold), flush=True)
    blend = dataclasses.replace(run, config=run.config.replace(tto=dataclasses.replace(run.config.tto, objective="blend")))
    result = replay(Replanner(blend), scenes, experts, cold=False)  # the first frame renders the basis, kept after
    print(row(f"tto.objective blend (every frame solved exactly, blur {blend.config.tto.blur:g})", result, cold), flush=True)

    default = ReplanConfig()
    half = len(scenes) // 2
    order = list(range(half)) + list(range(len(scenes) - 1, half - 1, -1))  # one jump, from frame half-1 to the last
    jumped_scenes, jumped_experts = [scenes[i] for i in order], experts[order]
    parameters = frames.task_parameter_matrix()
    jump = 1000 * float(np.linalg.norm(parameters[len(scenes) - 1] - parameters[half - 1]))
    print(f"\nwith a jump of {jump:.0f} mm after frame {half - 1} (then the frames backwards), default "
          f"{default.steps} steps x {default.pixels_per_scene} px, lr {default.lr:g}; joint error over the {len(scenes) - half} frames from the jump on:\n")
    print(HEADER)
    after = {**cold, "errors": cold["errors"][order][half:], "restarts": 0}
    print(row("cold TTO", after, None))
    for recheck in (True, False):
        result = replay(Replanner(run, dataclasses.replace(default, recheck=recheck)), jumped_scenes, jumped_experts, cold=False)
        result["errors"] = result["errors"][half:]
        print(row(f"warm, recheck {'on' if recheck else 'off'}", result, after), flush=True)


if __name__ == "__main__":
    main()
