"""The out-of-distribution flag under a real camera's perturbations (issue 31): false flags on in-range scenes and
flags on objects far past the range, clean and under ``--perturb realistic``, with ``tto.align`` none and reference.

For the NFMP runs of a robustness benchmark folder (``nfmp benchmark robustness --out DIR``), each predicts:

- in-range scenes, which should pass: the folder's ``test_clean``, ``test_realistic`` (and any ``--sets``);
- scenes that should be flagged: for every task parameter and each side of its range, ``--probes`` scenes with that
  parameter ``--beyond`` shares of its range past the bounds (:func:`nfmp.sim.probes.beyond_range`, a side the
  simulator cannot build left out), generated clean and under the realistic perturbations.

Markdown table to stdout, raw numbers to ``--json``: per task, set and alignment, the share flagged, and the
median (max) novelty and judged error over the largest leave-one-out error.

    OMP_NUM_THREADS=1 python benchmarks/bench_ood_perturbed.py --bench DIR --out WORK [--tasks peg-in-hole,wall-avoidance]
        [--training clean] [--seeds 0] [--beyond 0.5] [--probes 5] [--sets test_realistic_x2] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from nfmp.data import load_dataset
from nfmp.errors import ConfigError
from nfmp.eval.statistics import machine
from nfmp.methods import load_method
from nfmp.sim.generate import generate
from nfmp.sim.perturb import Perturbations
from nfmp.sim.probes import beyond_range
from nfmp.sim.tasks import get_task

ALIGNMENTS = ("none", "reference")


def probe_sets(task_name: str, work: Path, beyond: float, probes: int, image_size: int) -> dict:
    """``{name: dataset}`` of the probes past the range of every parameter and side, clean and realistic."""
    task = get_task(task_name)
    realistic = Perturbations.parse("realistic", task.scene_modality)
    sets = {}
    for parameter in task.parameters:
        for side in ("+", "-"):
            try:
                scenes = beyond_range(task_name, f"{side}{parameter.name}", beyond, probes, seed=len(sets))
            except ConfigError:  # beyond what the simulator builds (e.g. a wall lower than 1 cm)
                continue
            for kind, perturbations in (("clean", None), ("realistic", realistic)):
                folder = work / "data" / task_name / f"{parameter.name}{side}{beyond:g}_{kind}"
                dataset = load_dataset(folder) if (folder / "manifest.json").exists() else generate(
                    task_name, folder, grid=None, scenes=scenes, outside_range=True, image_size=image_size, perturbations=perturbations
                )
                sets[f"{parameter.name} {side}{beyond:g} of its range, {kind}"] = dataset
    return sets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--tasks", default="peg-in-hole,wall-avoidance")
    parser.add_argument("--training", default="clean")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--beyond", type=float, default=0.5)
    parser.add_argument("--probes", type=int, default=5)
    parser.add_argument("--sets", default="", help="more in-range sets of the benchmark folder to judge")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    results: dict = {"machine": machine("cpu"), "tasks": {}}
    print("| task | set | should flag | align | flagged | novelty, % median (max) | error / largest leave-one-out, median (max) |")
    print("|---|---|---|---|---|---|---|")
    for task_name in args.tasks.split(","):
        data = args.bench / "data" / task_name
        in_range = {name: load_dataset(data / name) for name in ["test_clean", "test_realistic", *filter(None, args.sets.split(","))]}
        size = int(next(iter(in_range.values())).metadata["image_size"])
        sets = {name: (dataset, False) for name, dataset in in_range.items()}
        sets.update({name: (dataset, True) for name, dataset in probe_sets(task_name, args.out, args.beyond, args.probes, size).items()})
        runs = [load_method(args.bench / "runs" / task_name / args.training / "nfmp" / f"seed_{seed}") for seed in map(int, args.seeds.split(","))]
        rows = results["tasks"].setdefault(task_name, {})
        for name, (dataset, should_flag) in sets.items():
            for align in ALIGNMENTS:
                flagged, novelty, ratio = [], [], []
                for method in runs:
                    method.run.config = method.run.config.replace(tto=dataclasses.replace(method.run.config.tto, align=align))
                    verdict = method.predict(dataset.scene_list(), None, 100).verdict
                    flagged.extend((~verdict.in_distribution).tolist())
                    novelty.extend(np.asarray(verdict.novelty).tolist())
                    ratio.extend((np.asarray(verdict.error) / (verdict.error_bound / method.run.calibration.error.margin)).tolist())
                rows.setdefault(name, {})[align] = {"should_flag": should_flag, "flagged": flagged, "novelty": novelty, "ratio": ratio}
                print(
                    f"| {task_name} | {name} ({len(dataset)} x {len(runs)} seeds) | {'yes' if should_flag else 'no'} | {align} | "
                    f"**{100 * np.mean(flagged):.0f} %** | {100 * np.median(novelty):.2f} ({100 * np.max(novelty):.2f}) | {np.median(ratio):.2f} ({np.max(ratio):.2f}) |",
                    flush=True,
                )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
