"""Success on the scenes a test set shares with the training grid, and on the ones it does not.

The benchmark's test grids overlap the 3x3 training grid: test 4x4 holds its 4 corners, test 5x5 all 9 of its
scenes (the same task parameters, so the same image). A method that only reproduces its demos succeeds there and
nowhere else; its success over a whole grid then overstates what it does for scenes it has never seen. This
re-scores the finished runs of an ``nfmp benchmark generalisation`` folder scene by scene (the same prediction and
simulated replay as the benchmark) and splits every set into the scenes whose task parameters equal a training
scene's and the others:

    .venv/bin/python benchmarks/bench_seen_scenes.py --bench BENCH --task peg-in-hole [--methods diffusion-policy,nfmp] \\
        [--sets test_4,test_5,random_20] [--sampling-seeds 0,1,2,3] [--json FILE]

Prints one row per method and set: success on the shared scenes, on the others, and over the set (mean over the
seeds found in ``BENCH/runs/TASK/METHOD/seed_*``, with each seed's count of successes). ``--sampling-seeds`` scores
a sampling method (the diffusion baselines) once per sampling seed (its inference option ``sampling_seed``) and
adds the whole set's success under each (mean over the training seeds): how much of a success rate is the noise
drawn rather than the model.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from bench_demo_count import training_grid


def score_runs(bench: Path, task: str, methods: list[str], sets: list[str], sampling_seeds: list[int | None]) -> list[dict]:
    """One record per method, set, seed and sampling seed (``None``: the run's own): ``successes`` on the shared
    and the other scenes, their counts and the set's joint error (degrees)."""
    from nfmp.data import load_dataset
    from nfmp.errors import ConfigError
    from nfmp.eval.runner import score
    from nfmp.methods import load_method
    from nfmp.metrics import same_scenes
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
            for model, sampling_seed in ((model, s) for model in runs for s in sampling_seeds):
                method = load_method(model.parent)
                if sampling_seed is not None:
                    try:
                        method.configure_inference([f"sampling_seed={sampling_seed}"])
                    except ConfigError as err:
                        raise SystemExit(f"--sampling-seeds: {err}") from None
                for set_name in sets:
                    dataset = load_dataset(data / set_name)
                    scores = score(method, dataset, task, world, per_scene=True)
                    success = np.array([scene["success"] for scene in scores["scenes"]])
                    shared = same_scenes(dataset.task_parameter_matrix(), train_parameters)
                    records.append({
                        "method": method_name, "set": set_name, "seed": model.parent.name, "sampling_seed": sampling_seed,
                        "shared": int(shared.sum()), "shared_successes": int(success[shared].sum()),
                        "others": int((~shared).sum()), "other_successes": int(success[~shared].sum()),
                        "joint_error_deg": scores["joint_error_deg"],
                    })  # fmt: skip
                    print(f"{method_name} {model.parent.name} {set_name}: {records[-1]}", flush=True)
    finally:
        world.close()
    return records


def table(records: list[dict]) -> str:
    """Markdown: per method and set, success on the shared scenes, the others and the whole set and the joint
    error (means over seeds and sampling seeds), each seed's successes, and the whole set's success under each
    sampling seed."""
    rows = [
        "| method | set | shared with the training grid | the others (unseen) | whole set | joint error (deg) | successes per seed (shared; others) | whole set by sampling seed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method in dict.fromkeys(r["method"] for r in records):
        for set_name in dict.fromkeys(r["set"] for r in records):
            group = [r for r in records if r["method"] == method and r["set"] == set_name]
            if not group:
                continue

            def rate(successes: str, count: str) -> str:
                total = sum(r[count] for r in group)
                return f"{100 * sum(r[successes] for r in group) / total:.0f} % of {group[0][count]}" if total else "none"

            def whole(part: list[dict]) -> float:
                return 100 * sum(r["shared_successes"] + r["other_successes"] for r in part) / sum(r["shared"] + r["others"] for r in part)

            seeds = ", ".join(f"{r['shared_successes']}; {r['other_successes']}" for r in group)
            by_sampling = " / ".join(f"{whole([r for r in group if r['sampling_seed'] == s]):.0f}" for s in dict.fromkeys(r["sampling_seed"] for r in group))
            error = np.mean([r["joint_error_deg"] for r in group])
            rows.append(
                f"| {method} | {set_name} | {rate('shared_successes', 'shared')} | {rate('other_successes', 'others')} | {whole(group):.0f} % | {error:.2f} | {seeds} | {by_sampling} % |"
            )
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="an nfmp benchmark generalisation folder (data/ and runs/)")
    parser.add_argument("--task", default="peg-in-hole")
    parser.add_argument("--methods", default="diffusion-policy", help="comma-separated methods with runs in the folder")
    parser.add_argument("--sets", default="test_4,test_5,random_20")
    parser.add_argument("--sampling-seeds", default="", help="comma-separated sampling seeds to score a sampling method under (default: the run's own)")
    parser.add_argument("--json", type=Path, help="also write the records here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    try:
        sampling_seeds = [int(s) for s in args.sampling_seeds.split(",")] if args.sampling_seeds else [None]
    except ValueError:
        parser.error(f"--sampling-seeds takes comma-separated integers, got {args.sampling_seeds!r}")
    records = score_runs(args.bench, args.task, args.methods.split(","), args.sets.split(","), sampling_seeds)
    if args.json:
        args.json.write_text(json.dumps(records, indent=1) + "\n")
    print(table(records))


if __name__ == "__main__":
    main()
