"""What ``nfmp generate --perturb`` costs: generation time of the same scenes clean and perturbed.

    OMP_NUM_THREADS=1 python benchmarks/bench_perturb_cost.py --runs 3 [--tasks peg-in-hole,wall-avoidance]

For every task, the training grid (3 values per parameter) is generated clean, with ``--perturb realistic`` and with
twice the realistic levels, and clean with one ray per pixel (``--supersampling 1``, what the default 4 x 4 rays
cost), ``--runs`` times each in turn in one world (the robot is loaded once); the medians and the overheads over
clean are printed as a Markdown table.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nfmp.eval.statistics import machine
from nfmp.sim.camera import DEFAULT_SUPERSAMPLING
from nfmp.sim.generate import generate_dataset
from nfmp.sim.perturb import Perturbations
from nfmp.sim.tasks import get_task
from nfmp.sim.world import World


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--tasks", default="peg-in-hole,wall-avoidance")
    parser.add_argument("--grid", type=int, default=3)
    args = parser.parse_args()
    print(machine("cpu"))
    print("| task | demos | clean (s) | realistic (s) | overhead | 2x realistic (s) | overhead | clean, 1 ray per pixel (s) | 4 x 4 rays cost |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.tasks.split(","):
        task = get_task(name)
        realistic = Perturbations.parse("realistic", task.scene_modality)
        variants = {"clean": (None, DEFAULT_SUPERSAMPLING), "realistic": (realistic, DEFAULT_SUPERSAMPLING), "twice": (realistic.scaled(2.0), DEFAULT_SUPERSAMPLING), "one ray": (None, 1)}
        world = World(task.robot_config())
        seconds: dict[str, list[float]] = {key: [] for key in variants}
        try:
            for _ in range(args.runs):
                for key, (perturbations, supersampling) in variants.items():
                    started = time.perf_counter()
                    dataset = generate_dataset(name, grid=args.grid, world=world, perturbations=perturbations, supersampling=supersampling)
                    seconds[key].append(time.perf_counter() - started)
        finally:
            world.close()
        median = {key: float(np.median(values)) for key, values in seconds.items()}
        clean = median["clean"]
        print(
            f"| {name} | {len(dataset)} | {clean:.2f} | {median['realistic']:.2f} | {100 * (median['realistic'] / clean - 1):+.0f} % "
            f"| {median['twice']:.2f} | {100 * (median['twice'] / clean - 1):+.0f} % | {median['one ray']:.2f} | {100 * (clean / median['one ray'] - 1):+.0f} % |",
            flush=True,
        )


if __name__ == "__main__":
    main()
