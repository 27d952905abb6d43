"""Inverse kinematics at prediction (issue 28): accuracy and time per trajectory, on one torch thread.

Two measurements on an ``nfmp benchmark generalisation`` folder ``BENCH``:

1. **Round trip** of every demonstration of every set: forward kinematics to tool poses, then the IK of
   :class:`nfmp.kinematics.tool_space.ToolSpace` back to joints (seeded at the demonstrated start nearest the path,
   as at prediction): the largest residual (mm, deg), the largest joint difference from the demonstration, and the
   time per 100-row trajectory (median over the demos, each solved ``--repeats`` times).
2. **Predictions**: every run in tool space under ``BENCH/runs`` predicts every set again; the largest position and
   rotation residual over every row of every predicted trajectory, and the rows beyond tolerance (1 mm, 0.5 deg).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_kinematics.py --bench BENCH [--tasks peg-in-hole,wall-avoidance]

Prints Markdown tables.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch


def round_trip(bench: Path, task: str, repeats: int) -> dict:
    from nfmp.data import load_dataset
    from nfmp.kinematics.tool_space import ToolSpace

    sets = sorted(p.name for p in (bench / "data" / task).iterdir())
    space = ToolSpace.of_dataset(load_dataset(bench / "data" / task / "train_3"))
    worst_mm = worst_deg = worst_joint = 0.0
    seconds = []
    for name in sets:
        dataset = load_dataset(bench / "data" / task / name).one_trajectory_per_demo()
        joints = dataset.trajectories(100)
        paths = space.learned_dataset(dataset).trajectories(100)
        for path, truth in zip(paths, joints):
            for _ in range(repeats):
                started = time.perf_counter()
                solved = space.joint_motion(path[None])
                seconds.append(time.perf_counter() - started)
            worst_mm = max(worst_mm, 1000 * float(solved.position_residuals.max()))
            worst_deg = max(worst_deg, float(np.degrees(solved.rotation_residuals.max())))
            worst_joint = max(worst_joint, float(np.degrees(np.abs(solved.joints[0] - truth).max())))
    return {"task": task, "trajectories": len(seconds) // repeats, "mm": worst_mm, "deg": worst_deg, "joint_deg": worst_joint, "ms": 1000 * float(np.median(seconds))}


def predictions(bench: Path, task: str) -> list[dict]:
    from nfmp.data import load_dataset
    from nfmp.kinematics.tool_space import POSITION_TOLERANCE, ROTATION_TOLERANCE
    from nfmp.methods import load_method

    rows = []
    for run_dir in sorted((bench / "runs" / task).glob("*/seed_*")):
        method = load_method(run_dir)
        if method.tool_space is None:
            continue
        worst_mm = worst_deg = 0.0
        beyond = total = 0
        for set_dir in sorted((bench / "data" / task).iterdir()):
            dataset = load_dataset(set_dir)
            motion = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), 100).tool_motion
            worst_mm = max(worst_mm, 1000 * float(motion.position_residuals.max()))
            worst_deg = max(worst_deg, float(np.degrees(motion.rotation_residuals.max())))
            beyond += int(((motion.position_residuals > POSITION_TOLERANCE) | (motion.rotation_residuals > ROTATION_TOLERANCE)).sum())
            total += motion.position_residuals.size
        rows.append({"task": task, "run": f"{run_dir.parent.name}/{run_dir.name}", "mm": worst_mm, "deg": worst_deg, "beyond": beyond, "rows": total})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True)
    parser.add_argument("--tasks", default="peg-in-hole,wall-avoidance")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    tasks = args.tasks.split(",")
    print("| task | demonstrations | largest residual (mm) | (deg) | largest joint difference (deg) | IK per 100-row trajectory (ms, median) |")
    print("|---|---|---|---|---|---|")
    for task in tasks:
        r = round_trip(args.bench, task, args.repeats)
        print(f"| {task} | {r['trajectories']} | {r['mm']:.2e} | {r['deg']:.2e} | {r['joint_deg']:.2e} | {r['ms']:.1f} |")
    print("\n| task | run | largest residual (mm) | (deg) | rows beyond tolerance |\n|---|---|---|---|---|")
    for task in tasks:
        for r in predictions(args.bench, task):
            print(f"| {task} | {r['run']} | {r['mm']:.3f} | {r['deg']:.3f} | {r['beyond']} of {r['rows']} |")


if __name__ == "__main__":
    main()
