"""Success on the scenes a test set shares with the training grid, and on the ones it does not.

The benchmark's test grids overlap the 3x3 training grid: test 4x4 holds its 4 corners, test 5x5 all 9 of its
scenes (the same task parameters, so the same image). A method that only reproduces its demos succeeds there and
nowhere else; its success over a whole grid then overstates what it does for scenes it has never seen. This
re-scores the finished runs of an ``nfmp benchmark generalisation`` folder scene by scene (the same prediction and
simulated replay as the benchmark) and splits every set into the scenes whose task parameters equal a training
scene's and the others:

    .venv/bin/python benchmarks/bench_seen_scenes.py --bench BENCH --task peg-in-hole [--methods diffusion-policy,nfmp] \\
        [--sets test_4,test_5,random_20] [--json FILE]

Prints one row per method and set: success on the shared scenes, on the others, and over the set (mean over the
seeds found in ``BENCH/runs/TASK/METHOD/seed_*``, with each seed's count of successes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from bench_demo_count import training_grid

SHARED_TOLERANCE = 1e-6
"""Task parameters closer than this (per parameter, in the task's units) name the same scene."""


def shared_with_training(test_parameters: np.ndarray, train_parameters: np.ndarray) -> np.ndarray:
    """``(S,)`` bool: which of the ``(S, m)`` test scenes have the task parameters of one of the ``(N, m)`` training
    scenes."""
    gaps = np.abs(test_parameters[:, None, :] - train_parameters[None, :, :]).max(axis=-1)  # (S, N)
    return gaps.min(axis=1) < SHARED_TOLERANCE


def score_runs(bench: Path, task: str, methods: list[str], sets: list[str]) -> list[dict]:
    """One record per method, set and seed: ``successes`` on the shared and the other scenes and their counts."""
    from nfmp.data import load_dataset
    from nfmp.methods import load_method
    from nfmp.sim.execute import execute_trajectories
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    data = bench / "data" / task
    train_parameters = load_dataset(training_grid(bench, task)).task_parameter_matrix()
    records = []
    world = World(get_task(task).robot_config())
    try:
        for method_name in methods:
            runs = sorted((bench / "runs" / task / method_name).glob("seed_*/model.safetensors"))
            if not runs:
                raise SystemExit(f"{bench / 'runs' / task / method_name}: no finished run (seed_*/model.safetensors)")
            for model in runs:
                method = load_method(model.parent)
                for set_name in sets:
                    dataset = load_dataset(data / set_name)
                    predicted = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), method.dataset.trajectory_steps).trajectories
                    success = np.array([scene.success for scene in execute_trajectories(task, dataset, predicted, world=world).scenes])
                    shared = shared_with_training(dataset.task_parameter_matrix(), train_parameters)
                    records.append({
                        "method": method_name, "set": set_name, "seed": model.parent.name,
                        "shared": int(shared.sum()), "shared_successes": int(success[shared].sum()),
                        "others": int((~shared).sum()), "other_successes": int(success[~shared].sum()),
                    })  # fmt: skip
                    print(f"{method_name} {model.parent.name} {set_name}: {records[-1]}", flush=True)
    finally:
        world.close()
    return records


def table(records: list[dict]) -> str:
    rows = ["| method | set | shared with the training grid | the others (unseen) | whole set | successes per seed (shared; others) |", "|---|---|---|---|---|---|"]
    for method in dict.fromkeys(r["method"] for r in records):
        for set_name in dict.fromkeys(r["set"] for r in records):
            group = [r for r in records if r["method"] == method and r["set"] == set_name]
            if not group:
                continue

            def rate(successes: str, count: str) -> str:
                total = sum(r[count] for r in group)
                return f"{100 * sum(r[successes] for r in group) / total:.0f} % of {group[0][count]}" if total else "none"

            whole = sum(r["shared_successes"] + r["other_successes"] for r in group) / sum(r["shared"] + r["others"] for r in group)
            seeds = ", ".join(f"{r['shared_successes']}; {r['other_successes']}" for r in group)
            rows.append(f"| {method} | {set_name} | {rate('shared_successes', 'shared')} | {rate('other_successes', 'others')} | {100 * whole:.0f} % | {seeds} |")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="an nfmp benchmark generalisation folder (data/ and runs/)")
    parser.add_argument("--task", default="peg-in-hole")
    parser.add_argument("--methods", default="diffusion-policy", help="comma-separated methods with runs in the folder")
    parser.add_argument("--sets", default="test_4,test_5,random_20")
    parser.add_argument("--json", type=Path, help="also write the records here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    records = score_runs(args.bench, args.task, args.methods.split(","), args.sets.split(","))
    if args.json:
        args.json.write_text(json.dumps(records, indent=1) + "\n")
    print(table(records))


if __name__ == "__main__":
    main()
