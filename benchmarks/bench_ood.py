"""How often the out-of-distribution flag (:mod:`nfmp.ood`) fires on scenes it should and should not flag.

For the NFMP runs of a finished generalisation benchmark (``nfmp benchmark generalisation --out DIR``), calibrates
each run as training does (leave-one-out TTO of the training grid) and predicts:

- in-range scenes, which should pass: the unseen test grids and random scenes of the benchmark, and 20 random
  in-range scenes with two small distractor cubes each (:func:`nfmp.sim.probes.distractor_scenes`);
- scenes that should be flagged: 20 with the task's objects well outside the training range
  (:func:`nfmp.sim.probes.out_of_range_scenes`), and an all-white, an all-black and a uniform-noise image.

Prints per task the bound and, per scene set, the reconstruction MSE (median, max over seeds) and the share of
scenes flagged at the default margin and at other margins (computed from the same errors):

    .venv/bin/python benchmarks/bench_ood.py --bench DIR [--seeds 0,1,2] [--margins 1.0,1.25,1.5]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from nfmp.data import load_dataset
from nfmp.eval.benchmark import machine
from nfmp.infer import test_time_optimise
from nfmp.methods import load_method
from nfmp.ood import DEFAULT_MARGIN, calibrate
from nfmp.sim.probes import distractor_scenes, out_of_range_scenes

PROBES = 20


def scene_sets(data: Path, task: str, image_size: int) -> dict[str, tuple[list[np.ndarray], bool]]:
    """``{name: (scenes, should_be_flagged)}`` for one task."""
    sets = {f"unseen {f.name}": (load_dataset(f).scene_list(), False) for f in sorted(data.iterdir()) if f.name != "train_3"}
    sets["in range + 2 distractor cubes"] = (distractor_scenes(task, PROBES, seed=0, image_size=image_size)[0], False)
    sets["objects outside the range"] = (out_of_range_scenes(task, PROBES, seed=0, image_size=image_size)[0], True)
    shape = (image_size, image_size, 3)
    blank = [np.full(shape, 255, np.uint8), np.zeros(shape, np.uint8), np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)]
    sets["white, black, noise"] = (blank, True)
    return sets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="a finished benchmark folder")
    parser.add_argument("--seeds", default="0,1,2", help="NFMP runs to use (default 0,1,2)")
    parser.add_argument("--margins", default="1.0,1.25,1.5", help="margins to report besides the default")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    margins = sorted({DEFAULT_MARGIN, *(float(m) for m in args.margins.split(","))})
    print(machine("cpu"))
    print("| task | scenes | should flag | MSE x 1e-4 median (max) | " + " | ".join(f"flagged, margin {m:g}" for m in margins) + " |")
    print("|---|---|---|---|" + "---|" * len(margins))
    for task_dir in sorted((args.bench / "runs").iterdir()):
        data = args.bench / "data" / task_dir.name
        train = load_dataset(data / "train_3")
        sets = scene_sets(data, task_dir.name, train.demos[0].scene.shape[0])
        errors: dict[str, list[np.ndarray]] = {name: [] for name in sets}
        leave_one_out, seconds = [], []
        for seed in seeds:
            run = load_method(task_dir / "nfmp" / f"seed_{seed}").run
            started = time.perf_counter()
            bound = calibrate(run.model, run.modality, train.scene_list(), run.config.tto)
            seconds.append(time.perf_counter() - started)
            leave_one_out.append(max(bound.leave_one_out))
            for name, (scenes, _) in sets.items():
                errors[name].append(test_time_optimise(run.model, run.modality, scenes, run.config.tto).reconstruction_error / max(bound.leave_one_out))
        for name, (scenes, should_flag) in sets.items():
            ratio = np.stack(errors[name])  # (seeds, scenes): error / leave-one-out maximum of that seed's run
            mse = ratio * np.array(leave_one_out)[:, None]
            rates = " | ".join(f"{100 * (ratio > m).mean():.0f} %" for m in margins)
            print(f"| {task_dir.name} | {name} ({len(scenes)} x {len(seeds)} seeds) | {'yes' if should_flag else 'no'} | "
                  f"{1e4 * np.median(mse):.1f} ({1e4 * mse.max():.1f}) | {rates} |", flush=True)
        print(f"| {task_dir.name} | leave-one-out maximum per seed: {', '.join(f'{1e4 * v:.1f}' for v in leave_one_out)}; "
              f"calibration {np.median(seconds):.1f} s per run | | | " + " | " * len(margins), flush=True)


if __name__ == "__main__":
    main()
