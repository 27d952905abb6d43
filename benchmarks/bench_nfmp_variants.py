"""NFMP variants on one simulated task: train with ``--set`` overrides, then score TTO variants (joint error in
degrees and simulated success) on a benchmark folder's sets, and optionally the **oracle hull**: the convex
weights fitted to the true motion, which bounds what any scene-based TTO can reach with this model.

    .venv/bin/python benchmarks/bench_nfmp_variants.py --data BENCH/data/peg-in-hole --run RUN_DIR \\
        [--set train.seed=1 ...] [--tto lr=0.1,steps=300 ...] [--oracle] [--sets test_4,random_20]

``--data`` is a task folder of ``nfmp benchmark generalisation`` (``train_3``, ``test_4``, ``random_20``);
``--run`` is trained there (``demo`` preset and ``--set``) unless it already holds a model, e.g. one that
``nfmp train --preset paper`` made. The TTO time of each variant is printed too. One torch thread unless ``--threads``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from nfmp.config import preset, with_overrides
from nfmp.data import load_dataset
from nfmp.metrics import joint_error
from nfmp.eval.oracle import fit_hull_to_motion
from nfmp.motions import best_trajectories
from nfmp.predict import decode_motion, load_run
from nfmp.runs import MODEL_FILE
from nfmp.sim.execute import execute_trajectories
from nfmp.sim.tasks import get_task
from nfmp.sim.world import World
from nfmp.train import train
from nfmp.tto import test_time_optimise

SETS = ("train_3", "test_4", "random_20")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    parser.add_argument("--tto", action="append", default=[], help="comma-separated tto option=value pairs")
    parser.add_argument("--oracle", action="store_true")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--sets", default=",".join(SETS), help="comma-separated sets to score")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    sets = args.sets.split(",")
    task = load_dataset(args.data / SETS[0]).task
    if not (args.run / MODEL_FILE).exists():
        started = time.perf_counter()
        train(load_dataset(args.data / SETS[0]), with_overrides(preset("demo"), args.overrides), args.run, show_progress=False)
        print(f"trained in {time.perf_counter() - started:.0f} s")
    run = load_run(args.run)
    world = World(get_task(task).robot_config())
    datasets = {name: load_dataset(args.data / name) for name in sets}

    def scored(dataset, embeddings) -> str:
        predicted = best_trajectories(decode_motion(run.model, embeddings, 100)[0])
        error = np.degrees(joint_error(predicted, dataset.trajectories(100))).mean()
        success = execute_trajectories(task, dataset, predicted, world=world).success_rate
        return f"{error:.2f} deg, {100 * success:.0f} %"

    print("| setting | " + " | ".join(sets) + " | TTO time, all sets (s) |")
    print("|---|" + "---|" * (len(sets) + 1))
    for variant in args.tto or [""]:
        config = with_overrides(run.config, [f"tto.{pair}" for pair in variant.split(",") if pair]).tto
        cells, seconds = [], 0.0
        for dataset in datasets.values():
            started = time.perf_counter()
            embeddings = test_time_optimise(run.model, dataset.scenes(), config).embeddings
            seconds += time.perf_counter() - started
            cells.append(scored(dataset, embeddings))
        print(f"| TTO {variant or 'default'} | " + " | ".join(cells) + f" | {seconds:.0f} |", flush=True)
    if args.oracle:
        cells = [scored(d, fit_hull_to_motion(run.model, d.trajectories(100))) for d in datasets.values()]
        print("| oracle hull (fitted to the true motion) | " + " | ".join(cells) + " | |")
    world.close()


if __name__ == "__main__":
    main()
