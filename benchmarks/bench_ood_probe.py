"""How far apart the scene reconstruction errors of in-distribution and out-of-distribution scenes lie: the data an
out-of-distribution flag (issue 12) has to separate.

For the NFMP runs of a finished generalisation benchmark (``nfmp benchmark generalisation --out DIR``), prints per
task the TTO reconstruction MSE of the training scenes (with their own learned embeddings, after TTO, and after a
leave-one-out TTO on the hull of the other training embeddings, which imitates an unseen scene), of the unseen
test grids and random scenes, and of scenes that no training scene resembles: all white, all black, uniform
noise, and a training scene shifted 20 pixels sideways (its objects moved outside anything seen):

    .venv/bin/python benchmarks/bench_ood_probe.py --bench DIR [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from nfmp.data import load_dataset
from nfmp.eval.benchmark import machine
from nfmp.infer import scene_reconstruction_error
from nfmp.methods import load_method


def leave_one_out_errors(method, scenes: list) -> np.ndarray:
    """TTO error of training scene i on the convex hull of the other training embeddings, for every i: ``(N,)``."""
    model, errors = method.run.model, []
    codes = model.embeddings
    try:
        for i, scene in enumerate(scenes):
            model.embeddings = torch.nn.Parameter(torch.cat([codes[:i], codes[i + 1 :]]), requires_grad=False)
            errors.append(method.infer([scene], 100).tto.reconstruction_error[0])
    finally:
        model.embeddings = codes
    return np.array(errors)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="a finished benchmark folder")
    parser.add_argument("--seed", type=int, default=0, help="which NFMP run (default 0)")
    args = parser.parse_args()
    print(machine("cpu"))
    print("| task | scenes | reconstruction MSE x 1e-4: median (max) |")
    print("|---|---|---|")
    for task_dir in sorted((args.bench / "runs").iterdir()):
        method = load_method(task_dir / "nfmp" / f"seed_{args.seed}")
        run, data = method.run, args.bench / "data" / task_dir.name
        train = load_dataset(data / "train_3")
        own = scene_reconstruction_error(run.model, run.modality, run.modality.bank(train.scene_list()), run.model.embeddings.detach())
        rows = {
            "training, own embeddings": own,
            "training, after TTO": method.infer(train.scene_list(), 100).tto.reconstruction_error,
            "training, leave-one-out TTO": leave_one_out_errors(method, train.scene_list()),
        }
        for folder in sorted(p for p in data.iterdir() if p.name != "train_3"):
            rows[f"unseen {folder.name}"] = method.infer(load_dataset(folder).scene_list(), 100).tto.reconstruction_error
        height, width, _ = train.demos[0].scene.shape
        odd = {
            "all white": np.full((height, width, 3), 255, np.uint8),
            "all black": np.zeros((height, width, 3), np.uint8),
            "uniform noise": np.random.default_rng(0).integers(0, 256, (height, width, 3), dtype=np.uint8),
            "a training scene shifted 20 px": np.roll(train.demos[len(train) // 2].scene, 20, axis=1),
        }
        for name, error in zip(odd, method.infer(list(odd.values()), 100).tto.reconstruction_error):
            rows[name] = np.array([error])
        for name, errors in rows.items():
            print(f"| {task_dir.name} | {name} | {1e4 * np.median(errors):.2f} ({1e4 * errors.max():.2f}) |", flush=True)


if __name__ == "__main__":
    main()
