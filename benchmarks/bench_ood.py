"""How often the out-of-distribution flag (:mod:`nfmp.ood`) fires on scenes it should and should not flag.

For the NFMP runs of a finished generalisation benchmark (``nfmp benchmark generalisation --out DIR``), calibrates
each run as training does (leave-one-out TTO of the training grid, the scene support) and predicts:

- in-range scenes, which should pass: the unseen test grids and random scenes of the benchmark, and 20 random
  in-range scenes with two small distractor cubes each (:func:`nfmp.sim.probes.distractor_scenes`);
- scenes that should be flagged: 20 with the task's objects well outside the training range
  (:func:`nfmp.sim.probes.out_of_range_scenes`), and an all-white, an all-black and a uniform-noise image.

Three tables:

1. per task and scene set, the reconstruction MSE (median, max over seeds and scenes) and the novelty (median, min
   and max), the share of scenes the error bound flags at the default margin and at other margins (computed from
   the same errors), the share the novelty flags, and the share the whole flag (error or novelty) flags;
2. with ``--beyond 0.04,0.08,...``: the flag rates on 20 out-of-range scenes at exactly each distance (m) beyond
   the bounds;
3. unless ``--novelty-probes 0``: the novelty alone (it needs no model) over 200 more probe scenes of each kind.

    .venv/bin/python benchmarks/bench_ood.py --bench DIR [--seeds 0,1,2] [--margins 1.0,1.25,1.5] [--tasks ...]
        [--beyond 0.04,0.08,0.16] [--novelty-probes 200] [--novelty-only]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nfmp.calibration import calibrate
from nfmp.data import load_dataset
from nfmp.eval.statistics import machine
from nfmp.predict import TrainedRun
from nfmp.tto import test_time_optimise
from nfmp.methods import load_method
from nfmp.ood import DEFAULT_MARGIN, Calibration
from nfmp.sim.probes import distractor_scenes, out_of_range_scenes

PROBES = 20


@dataclass
class Calibrated:
    """One seed's NFMP run of a task, calibrated as training does, and how long that took."""

    run: TrainedRun
    calibration: Calibration
    seconds: float

    def error_ratio(self, scenes: list[np.ndarray]) -> np.ndarray:
        """``(M,)`` each scene's reconstruction error / the largest leave-one-out error."""
        errors = test_time_optimise(self.run.model, scenes, self.run.config.tto).reconstruction_error
        return errors / max(self.calibration.error.leave_one_out)


def calibrated_runs(bench: Path, task: str, seeds: list[int]) -> list[Calibrated]:
    train = load_dataset(bench / "data" / task / "train_3")
    runs = []
    for seed in seeds:
        run = load_method(bench / "runs" / task / "nfmp" / f"seed_{seed}").run
        started = time.perf_counter()
        calibration = calibrate(run.model, train.scene_list(), run.config.tto)
        runs.append(Calibrated(run, calibration, time.perf_counter() - started))
    return runs


def scene_sets(data: Path, task: str, image_size: int) -> dict[str, tuple[list[np.ndarray], bool]]:
    """``{name: (scenes, should_be_flagged)}`` for one task."""
    sets = {f"unseen {f.name}": (load_dataset(f).scene_list(), False) for f in sorted(data.iterdir()) if f.name != "train_3"}
    sets["in range + 2 distractor cubes"] = (distractor_scenes(task, PROBES, seed=0, image_size=image_size)[0], False)
    sets["objects outside the range"] = (out_of_range_scenes(task, PROBES, seed=0, image_size=image_size)[0], True)
    shape = (image_size, image_size, 3)
    blank = [np.full(shape, 255, np.uint8), np.zeros(shape, np.uint8), np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)]
    sets["white, black, noise"] = (blank, True)
    return sets


def rates(runs: list[Calibrated], scenes: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Error ratios ``(seeds, M)``, novelty ``(seeds, M)`` (the same for every seed: it depends on the training images
    alone) and whether the whole flag fires ``(seeds, M)`` at the default margin."""
    ratio = np.stack([r.error_ratio(scenes) for r in runs])
    support = runs[0].calibration.support
    novelty = np.broadcast_to(support.novelty(np.stack(scenes)), ratio.shape)
    return ratio, novelty, (ratio > DEFAULT_MARGIN) | (novelty > support.limit)


def flag_table(task: str, data: Path, runs: list[Calibrated], margins: list[float]) -> None:
    """Table 1 for one task."""
    sets = scene_sets(data, task, runs[0].run.dataset.scene_signature[0])
    leave_one_out = np.array([max(r.calibration.error.leave_one_out) for r in runs])
    limit = runs[0].calibration.support.limit
    for name, (scenes, should_flag) in sets.items():
        ratio, novelty, flagged = rates(runs, scenes)
        mse = ratio * leave_one_out[:, None]
        by_margin = " | ".join(f"{100 * (ratio > m).mean():.0f} %" for m in margins)
        print(f"| {task} | {name} ({len(scenes)} x {len(runs)} seeds) | {'yes' if should_flag else 'no'} | "
              f"{1e4 * np.median(mse):.1f} ({1e4 * mse.max():.1f}) | {by_margin} | "
              f"{_percent_spread(novelty)} | "
              f"{100 * (novelty > limit).mean():.0f} % | {100 * flagged.mean():.0f} % |", flush=True)
    print(f"| {task} | leave-one-out maximum per seed: {', '.join(f'{1e4 * v:.1f}' for v in leave_one_out)}; calibration "
          f"{np.median([r.seconds for r in runs]):.1f} s per run; novelty limit {100 * limit:g} % of the image | | | " + " | " * (len(margins) + 3), flush=True)


def beyond_table(task: str, runs: list[Calibrated], distances: list[float]) -> None:
    """Table 2 for one task."""
    size = runs[0].run.dataset.scene_signature[0]
    for distance in distances:
        scenes = out_of_range_scenes(task, PROBES, seed=0, image_size=size, beyond=(distance, distance))[0]
        ratio, novelty, flagged = rates(runs, scenes)
        limit = runs[0].calibration.support.limit
        print(f"| {task} | {100 * distance:.0f} cm | {100 * (ratio > DEFAULT_MARGIN).mean():.0f} % | "
              f"{100 * (novelty > limit).mean():.0f} % | {100 * flagged.mean():.0f} % |", flush=True)


def novelty_table(bench: Path, task: str, count: int) -> None:
    """Table 3 for one task (probe seed 1, other scenes than table 1's)."""
    train = load_dataset(bench / "data" / task / "train_3")
    support = train.modality.fit_support(train.scene_list())
    size = train.demos[0].scene.shape[0]
    for name, probe, should_flag in [("in range + 2 distractor cubes", distractor_scenes, False), ("objects outside the range", out_of_range_scenes, True)]:
        novelty = support.novelty(np.stack(probe(task, count, seed=1, image_size=size)[0]))
        print(f"| {task} | {name} ({count}) | {'yes' if should_flag else 'no'} | {_percent_spread(novelty)} | "
              f"{100 * (novelty > support.limit).mean():.1f} % |", flush=True)


def _percent_spread(novelty: np.ndarray) -> str:
    """``median (min-max)`` of shares of the image, in percent."""
    return f"{100 * np.median(novelty):.2f} ({100 * novelty.min():.2f}-{100 * novelty.max():.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="a finished benchmark folder")
    parser.add_argument("--seeds", default="0,1,2", help="NFMP runs to use (default 0,1,2)")
    parser.add_argument("--margins", default="1.0,1.25,1.5", help="margins to report besides the default")
    parser.add_argument("--tasks", help="comma-separated tasks (default: every task of the benchmark)")
    parser.add_argument("--beyond", help="comma-separated distances (m) beyond the bounds for table 2 (default: no table 2)")
    parser.add_argument("--novelty-probes", type=int, default=200, help="probe scenes per kind for table 3 (0: no table 3)")
    parser.add_argument("--novelty-only", action="store_true", help="table 3 only (no model, minutes)")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    margins = sorted({DEFAULT_MARGIN, *(float(m) for m in args.margins.split(","))})
    tasks = sorted(t.name for t in (args.bench / "runs").iterdir()) if args.tasks is None else args.tasks.split(",")
    print(machine("cpu"))
    runs = {} if args.novelty_only else {task: calibrated_runs(args.bench, task, seeds) for task in tasks}
    if runs:
        print("\n| task | scenes | should flag | MSE x 1e-4 median (max) | " + " | ".join(f"error flags, margin {m:g}" for m in margins)
              + " | novelty, % of the image, median (min-max) | novelty flags | flagged (error or novelty) |")
        print("|---|---|---|---|" + "---|" * (len(margins) + 3))
        for task in tasks:
            flag_table(task, args.bench / "data" / task, runs[task], margins)
    if runs and args.beyond:
        print(f"\nObjects at exactly this distance beyond the bounds ({PROBES} scenes x {len(seeds)} seeds), default margin and limit:\n")
        print("| task | beyond the bounds | error flags | novelty flags | flagged (error or novelty) |")
        print("|---|---|---|---|---|")
        for task in tasks:
            beyond_table(task, runs[task], [float(d) for d in args.beyond.split(",")])
    if args.novelty_probes:
        print(f"\nNovelty over {args.novelty_probes} more probe scenes per kind (probe seed 1; no model involved):\n")
        print("| task | scenes | should flag | novelty, % of the image, median (min-max) | flagged |")
        print("|---|---|---|---|---|")
        for task in tasks:
            novelty_table(args.bench, task, args.novelty_probes)


if __name__ == "__main__":
    main()
