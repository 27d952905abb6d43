"""Training time and unseen-scene error against the number of training demos (issue 14, "many demonstrations").

    .venv/bin/python benchmarks/bench_demo_count.py --bench BENCH --out DIR [--task wall-avoidance] \\
        [--counts 9,27,60,125] [--passes 1500] [--seed 0] [--jobs 2]

For every count N: N random wall-avoidance scenes (drawn with seed 11, not the test sets' seed) are generated into
``DIR/data/random_N`` and NFMP (``demo`` preset with ``train.steps = passes``, its default
``train.demos_per_step``, so N > 9 demos take ``passes * N / 9`` optimiser steps and every demo is trained on as
often as in a 9-demo run) is trained into
``DIR/runs/random_N/seed_S``, then scored on the benchmark's unseen sets of ``BENCH/data/TASK`` (test grids and
random scenes: joint error and simulated success, :func:`nfmp.eval.runner.score`). Runs go to ``DIR/runs/passes_P/random_N``.
Each count is one unit, run in ``--jobs`` processes of one torch thread (largest count first); finished units are
reused from ``DIR/scores.json``. Writes ``DIR/table_passes_P.md`` and prints it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import torch

TRAIN_SEED = 11
TEST_SETS = ("test_4", "test_5", "random_20")


def run_count(bench: Path, out: Path, task: str, count: int, passes: int, seed: int) -> dict:
    """Generate, train and score one training-set size; returns its record."""
    torch.set_num_threads(1)
    from nfmp.config import preset, with_overrides
    from nfmp.data import load_dataset
    from nfmp.eval.runner import score
    from nfmp.eval.statistics import machine
    from nfmp.methods import NFMPMethod, load_method
    from nfmp.sim.generate import generate
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    data_dir, run_dir = out / "data" / f"random_{count}", out / "runs" / f"passes_{passes}" / f"random_{count}" / f"seed_{seed}"
    started = time.perf_counter()
    train_set = load_dataset(data_dir) if (data_dir / "manifest.json").exists() else generate(task, data_dir, grid=None, random=count, seed=TRAIN_SEED)
    generate_s = time.perf_counter() - started
    if (run_dir / "model.safetensors").exists():
        method = load_method(run_dir)
    else:
        method = NFMPMethod(with_overrides(preset("demo"), [f"train.steps={passes}"]))
        method.fit(train_set, run_dir, seed=seed, show_progress=False)
    step_s = [json.loads(line)["step_s"] for line in (run_dir / "log.jsonl").read_text().splitlines()]
    record = {
        "count": count,
        "passes": method.config.train.steps,
        "seed": seed,
        "optimiser_steps": method.training["steps"],
        "demos_per_step": method.config.train.demos_per_step,
        "train_s": method.training["seconds"],
        "median_step_ms": 1000 * statistics.median(step_s),
        "generate_s": generate_s,
        "machine": machine("cpu"),
        "sets": {},
    }
    world = World(get_task(task).robot_config())
    try:
        for name in TEST_SETS:
            record["sets"][name] = score(method, load_dataset(bench / "data" / task / name), task, world)
    finally:
        world.close()
    return record


def table(records: list[dict]) -> str:
    header = "| training demos | optimiser steps | train s | ms / step | " + " | ".join(f"{s} error (deg) / success" for s in TEST_SETS) + " |"
    rows = [header, "|---|---|---|---|" + "---|" * len(TEST_SETS)]
    for r in sorted(records, key=lambda r: r["count"]):
        cells = [f"{r['sets'][s]['joint_error_deg']:.2f} / {100 * r['sets'][s]['success_rate']:.0f} %" for s in TEST_SETS]
        rows.append(f"| {r['count']} | {r['optimiser_steps']} | {r['train_s']:.0f} | {r['median_step_ms']:.0f} | " + " | ".join(cells) + " |")
    first = records[0]
    return "\n".join(rows) + f"\n\n{first['passes']} passes over the demos, seed {first['seed']}; machine: {first['machine']}."


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="an nfmp benchmark folder with data/TASK/{test_4,test_5,random_20}")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--task", default="wall-avoidance")
    parser.add_argument("--counts", default="9,27,60,125")
    parser.add_argument("--passes", type=int, default=1500, help="train.steps: how often each demo is trained on (default: the demo preset's 1500)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    scores_path = args.out / "scores.json"
    done = {(r["passes"], r["count"]): r for r in json.loads(scores_path.read_text())} if scores_path.exists() else {}
    todo = sorted((c for c in map(int, args.counts.split(",")) if (args.passes, c) not in done), reverse=True)
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(run_count, args.bench, args.out, args.task, count, args.passes, args.seed) for count in todo]
        for future in as_completed(futures):
            record = future.result()
            done[args.passes, record["count"]] = record
            scores_path.write_text(json.dumps(sorted(done.values(), key=lambda r: (r["passes"], r["count"])), indent=2) + "\n")
            print(f"{record['count']} demos: {record['train_s']:.0f} s", flush=True)
    text = table([r for (passes, _), r in done.items() if passes == args.passes])
    (args.out / f"table_passes_{args.passes}.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
