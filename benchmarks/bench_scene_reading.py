"""How precisely the scene is read, and how much each motion representation keeps of it (issue 28).

For NFMP runs on a full training grid (the benchmark's ``train_3``), every unseen scene gets interpolation weights
on the training demos from several **readings** of its image, and each reading is scored by three **motions**,
turned into joints (tool poses by inverse kinematics of the dataset's robot) and replayed in the simulator:

readings (convex weights ``(M, N)`` on the N training demos):
  ideal          the multilinear interpolation weights of the scene's true task parameters on the grid: what a
                 perfect reading would find if the task were linear between neighbouring demos
  blend          the default test-time optimisation (``tto.objective=blend``): non-negative least squares of the
                 blurred renders of the training embeddings against the blurred scene
  blend@S        the same with the blur ``tto.blur=S`` (``--blurs``)
  images@S       the same with the blurred training **images** as the basis instead of the field's renders
  blend-near     ``blend`` among the 2^m training demos whose blurred render is nearest the blurred scene
                 (m task parameters: a grid cell's corners), the others at weight 0
  blend-field    ``blend``'s weights refined by the paper's field objective (``tto.objective=field`` warm-started
                 there, 75 Adam steps)
  centroid       ``tto.objective=centroid``: the nearest convex combination of the training images whose centroids
                 of changed pixels average to the scene's (:mod:`nfmp.scenes.centroid`)
motions:
  tool-blend     the demonstrations' own tool poses blended with the weights (no network: the reading alone)
  decoded        the motion field decoded at the weights' embedding (what ``nfmp predict`` does), in the run's
                 motion space (tool poses, or joint angles for ``model.motion_space=recorded``)
  vertex-blend   the motion field decoded at each training embedding, blended with the weights (same space)

The ``ideal`` rows are the limit of the hull of the training motions in each representation (issue 13's
``bench_hull_limit.py`` measured them for joint-space runs; this script replaces it).

Joint error (deg) and simulated success per set, mean over seeds (lowest seed):

    .venv/bin/python benchmarks/bench_scene_reading.py --bench BENCH [--task peg-in-hole] [--seeds 0,1,2] \
        [--blurs 0.12,0.16] [--jobs 2]

``BENCH`` is an ``nfmp benchmark generalisation`` folder (``data/TASK/SET``, ``runs/TASK/nfmp/seed_S``). Prints a
Markdown table and writes every record to ``BENCH/scene_reading.jsonl``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

SETS = ("test_4", "test_5", "random_20")
MOTIONS = ("tool-blend", "decoded", "vertex-blend")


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


def score(bench: Path, task: str, seed: int, blurs: tuple[float, ...]) -> list[dict]:
    """Every (set, reading, motion) of one seed's run: joint error and simulated success."""
    torch.set_num_threads(1)
    from nfmp.blend import blend_basis, blend_weights
    from nfmp.data import load_dataset
    from nfmp.kinematics.tool_space import JointMotion, ToolSpace
    from nfmp.metrics import joint_error
    from nfmp.motions import best_trajectories
    from nfmp.predict import decode_motion, load_run
    from nfmp.scenes.batch import SceneBatch
    from nfmp.sim.execute import execute_trajectories
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World
    from nfmp.tto import test_time_optimise

    run = load_run(bench / "runs" / task / "nfmp" / f"seed_{seed}")
    train = load_dataset(bench / "data" / task / "train_3")
    space = ToolSpace.of_dataset(train)
    demo_tools = space.learned_dataset(train).trajectories(100)  # (N, T, 9)

    def joints(motion: np.ndarray, tool: bool) -> JointMotion:
        """``motion (M, T, n)`` as joints: by IK for tool poses; joint angles as they are (residual 0)."""
        if tool:
            return space.joint_motion(motion)
        return JointMotion(motion, motion, np.zeros(motion.shape[:2]), np.zeros(motion.shape[:2]))

    codes = run.model.embeddings.detach()
    vertex_tools = best_trajectories(decode_motion(run.model, codes, 100)[0])  # (N, T, 9)
    blend = dataclasses.replace(run.config.tto, objective="blend")
    training_scenes = SceneBatch(run.modality, train.scene_list())
    centroid_reading = run.modality.fit_centroid_reading(train.scene_list())
    near = 2 ** len(train.task_parameter_names)
    world = World(get_task(task).robot_config())
    records = []
    try:
        for name in SETS:
            dataset = load_dataset(bench / "data" / task / name)
            truth = dataset.trajectories(100)
            batch = SceneBatch(run.modality, dataset.scene_list())
            renders = blend_basis(run.model, batch, blend).numpy()
            targets = batch.blend_targets(blend.blur)
            default = test_time_optimise(run.model, batch, blend, basis=torch.from_numpy(renders)).weights

            def nearest(target: np.ndarray) -> np.ndarray:
                allowed = np.zeros(len(renders), bool)
                allowed[np.argsort(((renders - target) ** 2).sum(axis=1))[:near]] = True
                return blend_weights(renders, target, allowed)[0]

            field = dataclasses.replace(blend, objective="field")
            readings = {
                "ideal": grid_weights(train.task_parameter_matrix(), dataset.task_parameter_matrix()),
                "blend": default,
                "blend-near": np.stack([nearest(target) for target in targets]),
                "blend-field": test_time_optimise(run.model, batch, field, start_weights=default).weights,
                "centroid": test_time_optimise(run.model, batch, dataclasses.replace(blend, objective="centroid"), reading=centroid_reading).weights,
            }
            for blur in blurs:
                blurred = dataclasses.replace(blend, blur=blur)
                readings[f"blend@{blur:g}"] = test_time_optimise(run.model, batch, blurred).weights
                images = np.stack(training_scenes.blend_targets(blur))
                readings[f"images@{blur:g}"] = np.stack([blend_weights(images, target)[0] for target in batch.blend_targets(blur)])
            for reading, weights in readings.items():
                embeddings = torch.from_numpy(weights).float() @ codes
                tools = {  # (M, T, 9) tool poses, or joint angles for a run in joint space
                    "tool-blend": np.tensordot(weights, demo_tools, 1),
                    "decoded": best_trajectories(decode_motion(run.model, embeddings, 100)[0]),
                    "vertex-blend": np.tensordot(weights, vertex_tools, 1),
                }
                for motion, paths in tools.items():
                    solved = joints(paths, motion == "tool-blend" or run.tool_space is not None)
                    records.append(
                        {
                            "task": task, "seed": seed, "set": name, "reading": reading, "motion": motion,
                            "error_deg": float(np.degrees(joint_error(solved.joints, truth)).mean()),
                            "success": execute_trajectories(task, dataset, solved.joints, world=world).success_rate,
                            "ik_residual_mm": float(1000 * solved.position_residuals.max()),
                        }
                    )
    finally:
        world.close()
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True)
    parser.add_argument("--task", default="peg-in-hole")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--blurs", default="0.12,0.16", help="blurs (share of the image side) of the blend@ and images@ readings")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    blurs = tuple(float(b) for b in args.blurs.split(","))
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        records = [r for future in [pool.submit(score, args.bench, args.task, s, blurs) for s in seeds] for r in future.result()]
    with open(args.bench / "scene_reading.jsonl", "a") as log:
        log.writelines(json.dumps(r) + "\n" for r in records)
    print("| reading | motion | " + " | ".join(SETS) + " | largest IK residual (mm) |\n|---|---|" + "---|" * (len(SETS) + 1))
    for reading in dict.fromkeys(r["reading"] for r in records):
        for motion in MOTIONS:
            cells = []
            for name in SETS:
                rows = [r for r in records if r["set"] == name and r["reading"] == reading and r["motion"] == motion]
                success = [100 * r["success"] for r in rows]
                cells.append(f"{np.mean([r['error_deg'] for r in rows]):.2f}, {np.mean(success):.0f} % (min {min(success):.0f})")
            residual = max(r["ik_residual_mm"] for r in records if r["reading"] == reading and r["motion"] == motion)
            print(f"| {reading} | {motion} | " + " | ".join(cells) + f" | {residual:.3f} |")


if __name__ == "__main__":
    main()
