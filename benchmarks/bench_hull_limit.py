"""How far the hull of the training motions can get at best (issue 13): for NFMP runs trained on a full grid of
task parameters (the benchmark's ``train_3``), each unseen scene gets the **multilinear interpolation weights of its
true task parameters** on that grid (bilinear on peg-in-hole's 3x3, trilinear on wall-avoidance's 3x3x3: the
weights a perfect test-time optimisation would find if the motion were linear between neighbouring
demonstrations), and is scored three ways: the motion field decoded at those weights' embedding (what NFMP
produces), the demonstrated joint trajectories blended with those weights (no network at all), and the
demonstrations' **tool-centre paths** blended with them, then followed by inverse kinematics with the tool pointing
down (a motion represented in the task's space). A fourth row blends the tool-centre paths with the weights of the
``blend`` test-time optimisation (``tto.objective=blend``) instead of the ideal ones. Joint error and simulated
success per set, mean over seeds:

    .venv/bin/python benchmarks/bench_hull_limit.py --bench BENCH --runs RUNS [--tasks peg-in-hole,wall-avoidance] \\
        [--seeds 0,1,2] [--jobs 2]

``BENCH`` holds the datasets (``BENCH/data/TASK/SET``), ``RUNS/TASK/seed_S`` the runs (e.g. a
``bench_precision.py`` output's ``runs/TASK/default``). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

SETS = ("test_4", "test_5", "random_20")


def grid_weights(train: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Multilinear interpolation weights ``(Q, N)`` of ``queries (Q, d)`` on the full grid ``train (N, d)`` (every
    combination of each parameter's distinct values); queries outside the grid are clipped to it."""
    axes = [np.unique(train[:, j]) for j in range(train.shape[1])]
    weights = np.ones((len(queries), len(train)))
    for j, values in enumerate(axes):
        cell = np.clip(np.searchsorted(values, queries[:, j]) - 1, 0, len(values) - 2)
        share = np.clip((queries[:, j] - values[cell]) / (values[cell + 1] - values[cell]), 0.0, 1.0)
        at = np.searchsorted(values, train[:, j])  # (N,) index of each training demo's value on axis j
        weights *= np.where(at[None] == cell[:, None], 1.0 - share[:, None], 0.0) + np.where(at[None] == cell[:, None] + 1, share[:, None], 0.0)
    return weights


KINDS = (
    ("decoded", "grid interpolation, motion field decoded"),
    ("blended", "grid interpolation, demos' joint angles blended"),
    ("tcp", "grid interpolation, demos' tool paths blended, IK"),
    ("tto_tcp", "blend TTO's weights, demos' tool paths blended, IK"),
)
"""Each scoring: (record key, table label)."""


def score(bench: Path, runs: Path, task: str, seed: int) -> list[dict]:
    torch.set_num_threads(1)
    from nfmp.data import load_dataset
    from nfmp.metrics import joint_error
    from nfmp.motions import best_trajectories
    from nfmp.predict import decode_motion, load_run
    from nfmp.sim.execute import execute_trajectories
    from nfmp.sim.experts import follow_path
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World
    from nfmp.tto import test_time_optimise

    run = load_run(runs / task / f"seed_{seed}")
    blend = dataclasses.replace(run.config.tto, objective="blend")
    train = load_dataset(bench / "data" / task / "train_3")
    demos = train.trajectories(100)
    world = World(get_task(task).robot_config())
    tool_paths = np.stack([world.robot.tcp_positions(q) for q in demos])  # (N, T, 3) m

    def followed(weights: np.ndarray) -> np.ndarray:
        """Blended tool paths followed by IK, each seeded with the start of its heaviest demo."""
        paths = np.tensordot(weights, tool_paths, 1)
        return np.stack([follow_path(world.robot, path, demos[np.argmax(row), 0])[0] for path, row in zip(paths, weights)])

    records = []
    try:
        for name in SETS:
            dataset = load_dataset(bench / "data" / task / name)
            truth = dataset.trajectories(100)
            weights = grid_weights(train.task_parameter_matrix(), dataset.task_parameter_matrix())
            embeddings = torch.from_numpy(weights).float() @ run.model.embeddings.detach()
            found = test_time_optimise(run.model, dataset.scenes(), blend).weights
            motions = {
                "decoded": best_trajectories(decode_motion(run.model, embeddings, 100)[0]),
                "blended": np.tensordot(weights, demos, 1),
                "tcp": followed(weights),
                "tto_tcp": followed(found),
            }
            record = {"task": task, "seed": seed, "set": name}
            for kind, motion in motions.items():
                record[f"{kind}_error_deg"] = float(np.degrees(joint_error(motion, truth)).mean())
                record[f"{kind}_success"] = execute_trajectories(task, dataset, motion, world=world).success_rate
            records.append(record)
    finally:
        world.close()
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True)
    parser.add_argument("--runs", type=Path, required=True)
    parser.add_argument("--tasks", default="peg-in-hole,wall-avoidance")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    units = [(t, int(s)) for t in args.tasks.split(",") for s in args.seeds.split(",")]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        records = [r for future in [pool.submit(score, args.bench, args.runs, t, s) for t, s in units] for r in future.result()]
    print("| task | weights | " + " | ".join(SETS) + " |\n|---|---|" + "---|" * len(SETS))
    for task in args.tasks.split(","):
        for kind, label in KINDS:
            cells = []
            for name in SETS:
                rows = [r for r in records if r["task"] == task and r["set"] == name]
                success = [100 * r[f"{kind}_success"] for r in rows]
                cells.append(f"{np.mean([r[f'{kind}_error_deg'] for r in rows]):.2f}, {np.mean(success):.0f} % (min {min(success):.0f})")
            print(f"| {task} | {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
