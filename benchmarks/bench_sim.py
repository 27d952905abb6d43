"""Simulator benchmark: generation time per demo, rendering time per image, and the expert's joint spread.

    .venv/bin/python benchmarks/bench_sim.py [--runs 3] [--images docs/images]

Prints a Markdown snippet. Generation time covers a whole demo: build the scene, render it (128 px), plan the
expert (100 IK solves) and replay it with physics to check success. Rendering is TinyRenderer on the CPU.
``--images`` also writes a 256 px scene picture per task (the pictures in docs/benchmark.md).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from PIL import Image

from nfmp.sim.camera import CameraConfig
from nfmp.sim.experts import home_joints, plan_expert
from nfmp.sim.generate import generate_dataset
from nfmp.sim.tasks import TASKS, get_task
from nfmp.sim.world import World

PICTURE_SCENES = {
    "peg-in-hole": {"x": 0.7, "y": 0.1},
    "wall-avoidance": {"wall_1_height": 0.26, "gap_y": 0.15, "wall_3_height": 0.155},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="repetitions per measurement (median reported)")
    parser.add_argument("--images", type=Path, help="also write <task>.png scene pictures (256 px) here")
    args = parser.parse_args()

    rows = []
    spreads = []
    for name in TASKS:
        task = get_task(name)
        world = World(task.robot_config())
        per_demo = []
        for _ in range(args.runs):
            start = time.perf_counter()
            dataset = generate_dataset(name, grid=2, world=world)
            per_demo.append((time.perf_counter() - start) / len(dataset))
        renders = {}
        task.build(world, task.grid(3)[len(task.grid(3)) // 2])
        world.robot.reset(home_joints(task, world.robot))
        for size in (128, 256):
            world.camera = CameraConfig(image_size=size)
            world.render()
            times = []
            for _ in range(5 * args.runs):
                start = time.perf_counter()
                world.render()
                times.append(time.perf_counter() - start)
            renders[size] = statistics.median(times)
        corners = task.grid(2)
        low = plan_expert(task, world.robot, corners[0]).trajectory
        high = plan_expert(task, world.robot, corners[-1]).trajectory
        spreads.append((name, np.degrees(np.abs(high - low).max(axis=0))))
        if args.images:
            args.images.mkdir(parents=True, exist_ok=True)
            task.build(world, PICTURE_SCENES[name])
            world.robot.reset(home_joints(task, world.robot))
            world.camera = CameraConfig(image_size=256)
            Image.fromarray(world.render()).save(args.images / f"{name}.png", optimize=True)
        world.close()
        rows.append((name, statistics.median(per_demo), renders[128], renders[256]))

    print("## Simulator\n")
    print(f"Command: `.venv/bin/python benchmarks/bench_sim.py --runs {args.runs}`; median of {args.runs} runs "
          f"(renders: median of {5 * args.runs}). Python {platform.python_version()}, {platform.machine()}.\n")
    print("| task | generation per demo (s) | render 128x128 (ms) | render 256x256 (ms) |")
    print("|---|---|---|---|")
    for name, demo, r128, r256 in rows:
        print(f"| {name} | {demo:.2f} | {1000 * r128:.1f} | {1000 * r256:.1f} |")
    print("\nLargest joint difference (deg) between the expert trajectories of the first and last grid corner:\n")
    print("| task | shoulder_pan | shoulder_lift | elbow | wrist_1 | wrist_2 | wrist_3 |")
    print("|---|---|---|---|---|---|---|")
    for name, spread in spreads:
        print(f"| {name} | " + " | ".join(f"{v:.1f}" for v in spread) + " |")


if __name__ == "__main__":
    main()
