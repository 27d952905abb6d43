"""How often the out-of-distribution flag (:mod:`nfmp.ood`) fires on every task, and what its verdict is worth.

For the NFMP runs of finished benchmarks (``nfmp benchmark generalisation --out DIR``; tasks C and D from their
own benchmark folders), each run is copied and calibrated as training does today (:func:`nfmp.calibration.calibrate_run`),
then predicts, and every prediction of a simulated scene is replayed in simulation:

- in-range scenes, which should pass: the unseen sets of the benchmark (task D: with depth noise too, and its
  unseen poses with the depth of ``--perturb realistic``: 3 mm noise, 5 % dropout at depth edges), in-range
  scenes with distractors (tasks A, B: two cubes, :func:`nfmp.sim.probes.distractor_scenes`, images only; task C:
  the benchmark's distractor set and a set with 5 distractors);
- scenes that should be flagged: for every task parameter, each side of its range, scenes with that parameter at
  ``--beyond`` shares of its range past the bounds (:func:`nfmp.sim.probes.beyond_range`, generated with
  ``outside_range``), and for image tasks an all-white, an all-black and a uniform-noise image.

Tables (Markdown, to stdout; the raw numbers to ``--json``): per task and set, the judged reconstruction error as a
multiple of the largest leave-one-out error (median, max), the share the whole flag (error or novelty) flags at
each margin of ``--margins`` (computed from the same errors), the share it flags as calibrated (or at the margins
of ``--judge-margin``), the novelty, and the success in simulation of the passed and of the flagged scenes.

    .venv/bin/python benchmarks/bench_ood.py --bench DIR [--bench DIR ...] --out WORK [--seeds 0,1,2]
        [--tasks ...] [--beyond 0.25,0.5] [--probes 5] [--margins 0.5,1.25,2.5,4] [--judge-margin rgb=4,sdf=0.5]
        [--json FILE] [--from-json FILE]
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from nfmp.calibration import calibrate_run
from nfmp.data import load_dataset
from nfmp.eval.statistics import machine
from nfmp.methods import load_method
from nfmp.sim.execute import execute_trajectories
from nfmp.sim.generate import generate_dataset
from nfmp.sim.perturb import Perturbations
from nfmp.sim.probes import beyond_range, distractor_scenes
from nfmp.sim.tasks import get_task

STEPS = 100


def nfmp_runs(bench: Path, task: str, seeds: list[int], work: Path) -> tuple[list[Path], float]:
    """Copies of the task's NFMP runs (an implicit one where the benchmark has it) calibrated as training does
    now, and the median calibration time (s)."""
    methods = bench / "runs" / task
    method = next(name for name in ("nfmp-implicit", "nfmp") if (methods / name).is_dir())
    train = load_dataset(next(f for f in sorted((bench / "data" / task).iterdir()) if f.name.startswith("train")))
    copies, seconds = [], []
    for seed in seeds:
        copy = work / "runs" / task / f"seed_{seed}"
        if copy.exists():
            shutil.rmtree(copy)
        shutil.copytree(methods / method / f"seed_{seed}", copy)
        started = time.perf_counter()
        calibrate_run(copy, train)
        seconds.append(time.perf_counter() - started)
        copies.append(copy)
    return copies, float(np.median(seconds))


def scene_sets(bench: Path, task_name: str, beyond: list[float], probes: int) -> dict[str, tuple[object, bool]]:
    """``{name: (dataset or list of images, should_be_flagged)}`` for one task."""
    data = bench / "data" / task_name
    train = load_dataset(next(f for f in sorted(data.iterdir()) if f.name.startswith("train")))
    size = int(train.metadata.get("image_size", 128))
    sets: dict[str, tuple[object, bool]] = {f"unseen {f.name}": (load_dataset(f), False) for f in sorted(data.iterdir()) if not f.name.startswith("train")}
    task = get_task(task_name)
    if task_name in ("peg-in-hole", "wall-avoidance"):
        sets["in range + 2 distractor cubes (images)"] = (distractor_scenes(task_name, 20, seed=0, image_size=size)[0], False)
    if task_name == "pick-place-wall":
        sets["in range + 5 distractors"] = (generate_dataset(task_name, grid=None, random=12, seed=5, distractors=5, image_size=size), False)
    if task.scene_modality == "sdf":
        realistic = Perturbations.parse("realistic", "sdf")
        sets["unseen test, depth as --perturb realistic"] = (generate_dataset(task_name, grid=None, named="test", perturbations=realistic), False)
    for parameter in task.parameters:
        for side in ("+", "-"):
            for fraction in beyond:
                try:
                    scenes = beyond_range(task_name, f"{side}{parameter.name}", fraction, probes, seed=len(sets))
                except Exception:  # beyond what the simulator builds (e.g. a wall of 0 blocks)
                    continue
                dataset = generate_dataset(task_name, grid=None, scenes=scenes, outside_range=True, image_size=size)
                sets[f"{parameter.name} {side}{fraction:g} of its range"] = (dataset, True)
    if task.scene_modality == "rgb":
        shape = (size, size, 3)
        blank = [np.full(shape, 255, np.uint8), np.zeros(shape, np.uint8), np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)]
        sets["white, black, noise"] = (blank, True)
    return sets


def measure(task_name: str, runs: list[Path], sets: dict) -> dict:
    """Per set and seed: judged error / largest leave-one-out error, novelty, in distribution, success (or None)."""
    results = {}
    for name, (scenes, should_flag) in sets.items():
        rows = []
        for run_dir in runs:
            method = load_method(run_dir)
            observations = scenes.scene_list() if hasattr(scenes, "scene_list") else scenes
            prediction = method.predict(observations, None, STEPS)
            verdict = prediction.verdict
            largest = verdict.error_bound / method.run.calibration.error.margin
            success = None
            if hasattr(scenes, "scene_list"):
                success = [s.success for s in execute_trajectories(task_name, scenes, prediction.trajectories).scenes]
            rows.append(
                {
                    "ratio": (np.asarray(verdict.error) / largest).tolist(),
                    "novelty": None if verdict.novelty is None else np.asarray(verdict.novelty).tolist(),
                    "novelty_limit": verdict.novelty_limit,
                    "in_distribution": verdict.in_distribution.tolist(),
                    "success": success,
                }
            )
        results[name] = {"should_flag": should_flag, "seeds": rows}
        print(f"measured {task_name} / {name}", flush=True)
    return results


def print_tables(measured: dict, margins: list[float], judged: dict[str, float] | None = None) -> None:
    """The tables of ``measured``; the passed scenes are those each run's calibration passed, or with ``judged``
    (``{scene modality: margin}``) those within that margin of the largest leave-one-out error (and the novelty limit)."""
    print("| task | scenes | should flag | error / largest leave-one-out, median (max) | " + " | ".join(f"flagged, margin {m:g}" for m in margins)
          + " | flagged | novelty, median (max) | novelty flags | success of passed | success of flagged |")
    print("|---|---|---|---|" + "---|" * (len(margins) + 5))
    for task, entry in measured.items():
        for name, result in entry["sets"].items():
            seeds = result["seeds"]
            ratio = np.concatenate([s["ratio"] for s in seeds])
            novelty = np.concatenate([s["novelty"] for s in seeds]) if seeds[0]["novelty"] is not None else np.zeros_like(ratio)
            limit = seeds[0]["novelty_limit"] if seeds[0]["novelty"] is not None else np.inf
            flags = [100 * ((ratio > m) | (novelty > limit)).mean() for m in margins]
            cells = " | ".join(f"{f:.0f} %" for f in flags)
            passed = np.concatenate([s["in_distribution"] for s in seeds])
            modality = get_task(task).scene_modality
            if judged is not None and modality in judged:
                passed = (ratio <= judged[modality]) & (novelty <= limit)
            cells += f" | **{100 * (~passed).mean():.0f} %**"
            if seeds[0]["success"] is not None:
                success = np.concatenate([s["success"] for s in seeds]).astype(bool)
                of_passed = f"{100 * success[passed].mean():.0f} % of {passed.sum()}" if passed.any() else "none passed"
                of_flagged = f"{100 * success[~passed].mean():.0f} % of {(~passed).sum()}" if (~passed).any() else "none flagged"
            else:
                of_passed = of_flagged = "(images only)"
            scale, unit = (100, " %") if modality == "rgb" else (1, "")  # images: a share of the image; surfaces: shares of the moments' ranges
            novelty_cell = f"{scale * np.median(novelty):.2f}{unit} ({scale * novelty.max():.2f}{unit})" if seeds[0]["novelty"] is not None else "(none)"
            nov_flags = f"{100 * (novelty > limit).mean():.0f} %" if seeds[0]["novelty"] is not None else "-"
            print(f"| {task} | {name} ({len(seeds[0]['ratio'])} x {len(seeds)} seeds) | {'yes' if result['should_flag'] else 'no'} | "
                  f"{np.median(ratio):.2f} ({ratio.max():.2f}) | {cells} | {novelty_cell} | {nov_flags} | {of_passed} | {of_flagged} |")
        print(f"| {task} | calibration {entry['calibration_s']:.1f} s per run (median) | | | " + " | " * (len(margins) + 5))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, action="append", default=[], help="a finished benchmark folder (repeat for several)")
    parser.add_argument("--out", type=Path, help="work folder for the calibrated run copies")
    parser.add_argument("--seeds", default="0,1,2", help="NFMP runs to use (default 0,1,2)")
    parser.add_argument("--tasks", help="comma-separated tasks (default: every task of the benchmarks)")
    parser.add_argument("--beyond", default="0.25,0.5", help="shares of a parameter's range beyond its bounds (default 0.25,0.5)")
    parser.add_argument("--probes", type=int, default=5, help="scenes per parameter, side and distance (default 5)")
    parser.add_argument("--margins", default="0.5,1.25,2.5,4", help="margins of the flag columns (computed from the same errors)")
    parser.add_argument("--json", type=Path, help="write the raw numbers here")
    parser.add_argument("--from-json", type=Path, help="print the tables of an earlier --json instead of measuring")
    parser.add_argument("--judge-margin", help="e.g. rgb=4,sdf=0.5: count as passed the scenes within these margins (default: each run's calibration)")
    args = parser.parse_args()
    margins = sorted(float(m) for m in args.margins.split(","))
    judged = None if args.judge_margin is None else {k: float(v) for k, v in (item.split("=") for item in args.judge_margin.split(","))}
    if args.from_json:
        print_tables(json.loads(args.from_json.read_text()), margins, judged)
        return
    print(machine("cpu"))
    seeds = [int(s) for s in args.seeds.split(",")]
    wanted = None if args.tasks is None else args.tasks.split(",")
    measured = {}
    for bench in args.bench:
        for task in sorted(t.name for t in (bench / "runs").iterdir()):
            if wanted is not None and task not in wanted:
                continue
            runs, seconds = nfmp_runs(bench, task, seeds, args.out)
            sets = scene_sets(bench, task, [float(b) for b in args.beyond.split(",")], args.probes)
            measured[task] = {"calibration_s": seconds, "sets": measure(task, runs, sets)}
            if args.json:
                args.json.write_text(json.dumps(measured) + "\n")
    print_tables(measured, margins, judged)


if __name__ == "__main__":
    main()
