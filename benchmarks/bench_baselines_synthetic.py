"""The CNMP baselines and the reference methods on the synthetic task: fit on the 3x3 grid (32 px), score the
joint error (degrees) on the training grid and on the unseen 4x4 grid, print a Markdown table row per method:

    .venv/bin/python benchmarks/bench_baselines_synthetic.py [--seed 0] [--threads 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import torch

from nfmp.data.synthetic import grid_dataset
from nfmp.metrics import joint_error
from nfmp.methods import CNMP_PRESETS, METHODS

VALIDATION = dataclasses.replace(CNMP_PRESETS["demo"], selection="validation", lr_decay="none")
CASES = {
    "`tp-cnmp`": ("tp-cnmp", CNMP_PRESETS["demo"]),
    "`tp-cnmp-encoder`": ("tp-cnmp-encoder", METHODS["tp-cnmp-encoder"].presets["demo"]),
    "`tp-cnmp`, validation selection": ("tp-cnmp", VALIDATION),
    "`c-cnmp`": ("c-cnmp", CNMP_PRESETS["demo"]),
    "`c-cnmp`, validation selection": ("c-cnmp", VALIDATION),
    "`nearest`": ("nearest", None),
    "`tp-interp`": ("tp-interp", None),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    train_set, test_set = grid_dataset(3), grid_dataset(4)

    def error(method, dataset) -> float:
        predicted = method.predict(dataset.scenes(), dataset.task_parameter_matrix(), 100).trajectories
        return float(np.degrees(joint_error(predicted, dataset.trajectories(100))).mean())

    print("| method | budget | train 3x3 | test 4x4 | steps chosen / run on the split | fit time |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for index, (label, (name, config)) in enumerate(CASES.items()):
            method = METHODS[name](config)
            info = method.fit(train_set, Path(folder) / f"run_{index}", seed=args.seed, show_progress=False)
            steps = f"{info['best_step']:,} / {info['selection_steps']:,}" if "selection_steps" in info else "-"
            budget = f"`{config.preset}`" if config is not None else "-"
            print(f"| {label} | {budget} | {error(method, train_set):.2f} | {error(method, test_set):.2f} | {steps} | {info['seconds']:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
