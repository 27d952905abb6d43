"""Compare test-time optimisation settings on one trained model: the authors' uniform start against starting from
the best training embedding (one or three starts), with and without replaying the coarse-to-fine schedule.

Trains NFMP on the synthetic 3x3 task (or loads ``--run``), then runs TTO on the training scenes (reconstruction)
and on the unseen 4x4 scenes, printing the joint error and the wall time of each setting as a Markdown table:

    .venv/bin/python benchmarks/bench_tto_init.py [--seed 0] [--run RUN_DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import numpy as np

from nfmp.config import preset, with_overrides
from nfmp.data.synthetic import grid_dataset
from nfmp.metrics import joint_error
from nfmp.motions import best_trajectories
from nfmp.predict import decode_motion, load_run
from nfmp.train import train
from nfmp.tto import test_time_optimise

SETTINGS = {
    "uniform start (authors)": {"init": "uniform", "starts": 1},
    "uniform start, schedule replayed": {"init": "uniform", "starts": 1, "anneal_until": 0.5},
    "best training embedding": {},
    "best training embedding, schedule replayed": {"anneal_until": 0.5},
    "3 best training embeddings": {"starts": 3},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run", help="an already trained run on the synthetic 3x3 task")
    args = parser.parse_args()
    train_set, test_set = grid_dataset(3), grid_dataset(4)
    with tempfile.TemporaryDirectory() as folder:
        run_dir = args.run
        if run_dir is None:
            config = with_overrides(
                preset("demo"),
                ["train.steps=1000", "train.pixels_per_scene=1024", "train.lr_embeddings=1e-3", f"train.seed={args.seed}",
                 "tto.steps=120", "tto.pixels_per_scene=1024", "tto.lr=0.05"],
            )
            run_dir = f"{folder}/run"
            train(train_set, config, run_dir, show_progress=False)
        run = load_run(run_dir)
        print(f"synthetic task, seed {args.seed}, date {time.strftime('%Y-%m-%d')}")
        print("| TTO setting | training scenes (deg) | unseen 4x4 (deg) | unseen scene MSE | TTO wall time, 16 scenes (s) |")
        print("|---|---|---|---|---|")
        for label, changes in SETTINGS.items():
            config = dataclasses.replace(run.config.tto, **changes)
            row = []
            for dataset in (train_set, test_set):
                started = time.perf_counter()
                result = test_time_optimise(run.model, dataset.scenes(), config)
                seconds = time.perf_counter() - started
                motion = best_trajectories(decode_motion(run.model, result.embeddings, 100)[0])
                row.append((float(np.degrees(joint_error(motion, dataset.trajectories(100))).mean()), result, seconds))
            print(
                f"| {label} | {row[0][0]:.2f} | {row[1][0]:.2f} | {row[1][1].reconstruction_error.mean():.2e} | {row[1][2]:.1f} |"
            )


if __name__ == "__main__":
    main()
