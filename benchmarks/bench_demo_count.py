"""Training time and unseen-scene error against the number of training demos (issue 14, "many demonstrations";
issue 33: the diffusion baseline beside NFMP).

    .venv/bin/python benchmarks/bench_demo_count.py --bench BENCH --out DIR [--task wall-avoidance] \\
        [--method nfmp] [--counts 9,27,60,125] [--passes 1500] [--steps S] [--seed 0] [--jobs 2]

For every count N: N random scenes of the task (drawn with seed 11, not the test sets' seed) are generated into
``DIR/data/random_N`` (shared by every method) and the ``--method`` is trained on them with its ``demo`` preset,
then scored on the benchmark's unseen sets of ``BENCH/data/TASK`` (test grids and random scenes: joint error and
simulated success, :func:`nfmp.eval.runner.score`). NFMP's budget is ``--passes`` (``train.steps``, its default
``train.demos_per_step``, so N > 9 demos take ``passes * N / 9`` optimiser steps and every demo is trained on as
often as in a 9-demo run; runs in ``DIR/runs/passes_P/random_N``); another method's is ``--steps`` optimiser steps
whatever N (default: its preset's; runs in ``DIR/runs/METHOD/steps_S/random_N``). Each count is one unit, run in
``--jobs`` processes of one torch thread (largest count first); finished units are reused from ``DIR/scores.json``.
Writes ``DIR/table_passes_P.md`` (NFMP) or ``DIR/table_METHOD_steps_S.md`` and prints it.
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


def budget_of(method: str, passes: int, steps: int | None) -> tuple[str, int | None]:
    """The run folder name of a budget and the option that sets it (``None``: the preset's steps)."""
    return (f"passes_{passes}", passes) if method == "nfmp" else (f"{method}/steps_{steps or 'preset'}", steps)


def run_count(bench: Path, out: Path, task: str, method_name: str, count: int, passes: int, steps: int | None, seed: int) -> dict:
    """Generate, train and score one training-set size; returns its record."""
    torch.set_num_threads(1)
    from nfmp.data import load_dataset
    from nfmp.eval.runner import build_method, score
    from nfmp.eval.statistics import machine
    from nfmp.methods import load_method
    from nfmp.sim.generate import generate
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    folder, budget = budget_of(method_name, passes, steps)
    data_dir, run_dir = out / "data" / f"random_{count}", out / "runs" / folder / f"random_{count}" / f"seed_{seed}"
    started = time.perf_counter()
    train_set = load_dataset(data_dir) if (data_dir / "manifest.json").exists() else generate(task, data_dir, grid=None, random=count, seed=TRAIN_SEED)
    generate_s = time.perf_counter() - started
    if (run_dir / "model.safetensors").exists():
        method = load_method(run_dir)
    else:
        overrides = [] if budget is None else [f"train.steps={budget}" if method_name == "nfmp" else f"steps={budget}"]
        method = build_method(method_name, "demo", overrides)
        method.fit(train_set, run_dir, seed=seed, show_progress=False)
    log = run_dir / "log.jsonl"
    step_s = [json.loads(line)["step_s"] for line in log.read_text().splitlines()] if log.exists() else [method.training["seconds"] / method.training["steps"]]
    record = {
        "method": method_name,
        "count": count,
        "passes": passes if method_name == "nfmp" else None,
        "steps": steps,
        "seed": seed,
        "optimiser_steps": method.training["steps"],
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


def key(record: dict) -> tuple:
    """A record's unit: method, budget and count (records from before methods were named are NFMP's)."""
    method = record.get("method", "nfmp")
    return (method, record["passes"] if method == "nfmp" else record.get("steps"), record["count"])


def table(records: list[dict]) -> str:
    header = "| method | training demos | optimiser steps | train s | ms / step | " + " | ".join(f"{s} error (deg) / success" for s in TEST_SETS) + " |"
    rows = [header, "|---|---|---|---|---|" + "---|" * len(TEST_SETS)]
    for r in sorted(records, key=lambda r: r["count"]):
        cells = [f"{r['sets'][s]['joint_error_deg']:.2f} / {100 * r['sets'][s]['success_rate']:.0f} %" for s in TEST_SETS]
        rows.append(f"| {r.get('method', 'nfmp')} | {r['count']} | {r['optimiser_steps']} | {r['train_s']:.0f} | {r['median_step_ms']:.0f} | " + " | ".join(cells) + " |")
    first = records[0]
    budget = f"{first['passes']} passes over the demos" if first.get("method", "nfmp") == "nfmp" else f"{first['optimiser_steps']} steps whatever the count"
    return "\n".join(rows) + f"\n\n{budget}, seed {first['seed']}; machine: {first['machine']}."


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="an nfmp benchmark folder with data/TASK/{test_4,test_5,random_20}")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--task", default="wall-avoidance")
    parser.add_argument("--method", default="nfmp", help="nfmp (default) or a trained baseline, e.g. diffusion-policy")
    parser.add_argument("--counts", default="9,27,60,125")
    parser.add_argument("--passes", type=int, default=1500, help="nfmp's train.steps: how often each demo is trained on (default: the demo preset's 1500)")
    parser.add_argument("--steps", type=int, help="another method's optimiser steps, whatever the count (default: its demo preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    scores_path = args.out / "scores.json"
    done = {key(r): r for r in json.loads(scores_path.read_text())} if scores_path.exists() else {}
    budget = args.passes if args.method == "nfmp" else args.steps
    todo = sorted((c for c in map(int, args.counts.split(",")) if (args.method, budget, c) not in done), reverse=True)
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(run_count, args.bench, args.out, args.task, args.method, count, args.passes, args.steps, args.seed) for count in todo]
        for future in as_completed(futures):
            record = future.result()
            done[key(record)] = record
            scores_path.write_text(json.dumps(sorted(done.values(), key=lambda r: tuple(map(str, key(r)))), indent=2) + "\n")
            print(f"{args.method} {record['count']} demos: {record['train_s']:.0f} s", flush=True)
    text = table([r for k, r in done.items() if k[:2] == (args.method, budget)])
    name = f"table_passes_{args.passes}.md" if args.method == "nfmp" else f"table_{args.method}_steps_{args.steps or 'preset'}.md"
    (args.out / name).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
