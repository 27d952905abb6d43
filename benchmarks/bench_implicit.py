"""Multi-valued motion on the synthetic two-way task: the implicit motion field against the explicit one.

Every scene of :func:`nfmp.data.synthetic.grid_dataset` with ``sides=(-1, 1)`` has two right motions, the same reach
with joint 2 swinging out to one side or the other (0.45-0.6 rad at mid-motion). Trains NFMP with each motion
modality on the 3x3 grid (the ``demo`` preset) and scores the unseen 4x4 grid:

- implicit: the share of scenes where both modes are found (two results, each nearer its own side's expert), the
  mean per-step joint error of each side's expert to its matched mode, and the extraction time per scene;
- explicit: the error of its one trajectory to the nearer expert (it learns the mean of the two, no detour);
- the nearest training demonstration (by task parameters) of the same side, as a reference.

    .venv/bin/python benchmarks/bench_implicit.py [--seeds 0 1 2] [--steps 1500]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from nfmp.config import preset, with_overrides
from nfmp.data.synthetic import TWO_WAY_IMPLICIT, expert_motion, grid_dataset, grid_points
from nfmp.eval.statistics import machine
from nfmp.metrics import joint_error, match_modes
from nfmp.predict import decode_motion, load_run, predict
from nfmp.train import train


def experts(points: list[tuple[float, float]], steps: int) -> np.ndarray:
    """``(M, 2, steps, 3)`` both sides' expert trajectories of every scene."""
    return np.stack([[expert_motion(x, y, steps, side) for side in (-1, 1)] for x, y in points])


def score_implicit(run_dir: Path, test, points, steps: int) -> dict:
    run = load_run(run_dir)
    result = predict(run, test.scene_list())
    started = time.perf_counter()
    decode_motion(run.model, result.tto.embeddings, steps)
    seconds = (time.perf_counter() - started) / len(points)
    both, errors = [], []
    for solutions, sides in zip(result.solutions, experts(points, steps)):
        distances, assigned = match_modes(solutions.trajectories, sides)
        if (assigned < 0).any():
            both.append(False)
            errors.extend(distances.min(axis=1))
            continue
        right, other = distances[[0, 1], assigned], distances[[0, 1], assigned[::-1]]
        both.append(bool((right < other).all()))
        errors.extend(right)
    return {"both": float(np.mean(both)), "error": float(np.mean(errors)), "modes": [len(s.costs) for s in result.solutions], "seconds": seconds}


def score_explicit(run_dir: Path, test, points, steps: int) -> float:
    result = predict(load_run(run_dir), test.scene_list())
    return float(np.mean([match_modes(p[None], sides)[0].min() for p, sides in zip(result.trajectories, experts(points, steps))]))


def nearest_demo_error(points, steps: int) -> float:
    """Each side's expert against the same side of the training scene nearest in task parameters."""
    train_points = np.array(grid_points(3))
    train_truth, truth = experts(grid_points(3), steps), experts(points, steps)
    nearest = [int(np.argmin(np.linalg.norm(train_points - point, axis=1))) for point in points]
    return float(joint_error(truth.reshape(-1, steps, 3), train_truth[nearest].reshape(-1, steps, 3)).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=1500, help="training steps (demo preset: 1500)")
    args = parser.parse_args()
    train_set, test = grid_dataset(3, sides=(-1, 1)), grid_dataset(4, sides=(-1, 1))
    points, steps = grid_points(4), 100
    print(machine("cpu"))
    rows = {"implicit": [], "explicit": [], "train_s": {"implicit": [], "explicit": []}}
    with tempfile.TemporaryDirectory() as folder:
        for seed in args.seeds:
            for modality in ("implicit", "explicit"):
                settings = list(TWO_WAY_IMPLICIT) if modality == "implicit" else []
                config = with_overrides(preset("demo"), [f"model.motion.name={modality}", f"train.steps={args.steps}", f"train.seed={seed}", *settings])
                run_dir = Path(folder) / f"{modality}_{seed}"
                started = time.perf_counter()
                train(train_set, config, run_dir, show_progress=False)
                rows["train_s"][modality].append(time.perf_counter() - started)
                score = score_implicit(run_dir, test, points, steps) if modality == "implicit" else score_explicit(run_dir, test, points, steps)
                rows[modality].append(score)
                print(f"  seed {seed} {modality}: {score}", flush=True)
    implicit = rows["implicit"]
    both, error = np.array([s["both"] for s in implicit]), np.array([s["error"] for s in implicit])
    explicit = np.array(rows["explicit"])
    print(f"\nUnseen 4x4 two-way grid (16 scenes x 2 sides), {len(args.seeds)} seeds, demo preset, {args.steps} steps; mean ± std over seeds:\n")
    print("| method | both modes found | mean joint error to the matched expert (rad) | extraction per scene (s) | training (s) |")
    print("|---|---|---|---|---|")
    print(f"| NFMP implicit | {100 * both.mean():.0f} ± {100 * both.std():.0f} % | {error.mean():.3f} ± {error.std():.3f} | "
          f"{np.median([s['seconds'] for s in implicit]):.2f} | {np.median(rows['train_s']['implicit']):.0f} |")
    print(f"| NFMP explicit (one trajectory, to the nearer expert) | - | {explicit.mean():.3f} ± {explicit.std():.3f} | - | {np.median(rows['train_s']['explicit']):.0f} |")
    print(f"| nearest training demo, same side (task parameters) | - | {nearest_demo_error(points, steps):.3f} | - | - |")
    print(f"\nmodes found per scene, seed {args.seeds[0]}: {implicit[0]['modes']}")


if __name__ == "__main__":
    main()
