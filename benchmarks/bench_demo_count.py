"""Training time and unseen-scene error against the number of training demos (issue 14, "many demonstrations";
issue 33: the diffusion baseline beside NFMP).

    .venv/bin/python benchmarks/bench_demo_count.py --bench BENCH --out DIR [--task wall-avoidance] \\
        [--method nfmp] [--counts grid,grid_5,9,27,60,125] [--passes 1500] [--steps S] [--seed 0] [--jobs 2]
    # one figure of every record in DIR/scores.json (and other DIRs): success and joint error against the count
    .venv/bin/python benchmarks/bench_demo_count.py plot DIR [DIR ...] --out docs/benchmark/demo_count.png

For every count N: N random scenes of the task (drawn with seed 11, not the test sets' seed) are generated into
``DIR/data/TASK/random_N`` (shared by every method); ``grid`` is the benchmark's own training grid
(``BENCH/data/TASK/train_3``: 9 demos on peg-in-hole, 27 on wall-avoidance), ``grid_G`` a grid of G values per
task parameter (``G ** m`` demos, in ``DIR/data/TASK/grid_G``). The ``--method`` is trained on each with its
``demo`` preset, then scored on the benchmark's unseen sets of ``BENCH/data/TASK`` (test grids and random scenes:
joint error and simulated success, :func:`nfmp.eval.runner.score`), per scene too, with whether the scene is a
training scene (test grids share some with training grids: ``grid_5`` is the 5x5 test grid) and whether its task
parameters lie inside the convex hull of the training scenes' (:func:`nfmp.metrics.inside_convex_hull`; inside, a
method interpolates; outside, it must extrapolate, which NFMP's test-time optimisation on the hull of its training
embeddings cannot); the table's hull columns count the scenes that are not training scenes. A record from before
these per-scene scores is scored again (its fitted run reused). NFMP's budget is ``--passes``
(``train.steps``, its default ``train.demos_per_step``, so N > 9 demos take ``passes * N / 9`` optimiser steps and
every demo is trained on as often as in a 9-demo run; runs in ``DIR/runs/TASK/passes_P/NAME/seed_S``); another
method's is ``--steps`` optimiser steps whatever N (default: its preset's; runs in
``DIR/runs/TASK/METHOD/steps_S/NAME/seed_S``). Each count is one unit, run in ``--jobs`` processes of one torch
thread (largest count first); finished units (method, budget, draw, count and seed) are reused from
``DIR/scores.json`` (which invocations running at once on one ``DIR`` share); a finished run without a record is
scored again, an unfinished one (a killed invocation's) started over (:func:`nfmp.eval.runner.fit_or_reuse`).
Writes ``DIR/table_passes_P.md`` (NFMP) or ``DIR/table_METHOD_steps_S.md`` and prints it; ``plot`` draws every
method and draw of the given folders' records (mean and range over seeds, the mean over the unseen sets; dotted,
the success inside the hull).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch

TRAIN_SEED = 11
TEST_SETS = ("test_4", "test_5", "random_20")


def budget_of(method: str, passes: int, steps: int | None) -> tuple[str, int | None]:
    """The run folder name of a budget and the option that sets it (``None``: the preset's steps)."""
    return (f"passes_{passes}", passes) if method == "nfmp" else (f"{method}/steps_{steps or 'preset'}", steps)


def training_grid(bench: Path, task: str) -> Path:
    """The benchmark's training grid of ``task`` (its one ``train_G`` folder)."""
    grids = sorted((bench / "data" / task).glob("train_*"))
    if len(grids) != 1:
        raise SystemExit(f"{bench / 'data' / task}: expected one train_G folder (an nfmp benchmark's data), found {len(grids)}")
    return grids[0]


def training_set(bench: Path, out: Path, task: str, unit: str):
    """The name and the demos of one unit's training set: ``grid`` the benchmark's training grid, ``grid_G`` G
    evenly spaced values per task parameter (the benchmark's own grid when G is its), a number that many random
    scenes (drawn with :data:`TRAIN_SEED`); generated into ``out/data/TASK/NAME`` once, shared by every method."""
    from nfmp.data import load_dataset
    from nfmp.sim.generate import generate

    own = training_grid(bench, task)
    if unit == "grid" or unit == own.name.replace("train_", "grid_"):
        return own.name.replace("train_", "grid_"), load_dataset(own)
    data_dir = out / "data" / task / (unit if unit.startswith("grid_") else f"random_{unit}")
    if (data_dir / "manifest.json").exists():
        return data_dir.name, load_dataset(data_dir)
    options = {"grid": int(unit.removeprefix("grid_"))} if unit.startswith("grid_") else {"grid": None, "random": int(unit)}
    return data_dir.name, generate(task, data_dir, seed=TRAIN_SEED, **options)


def run_count(bench: Path, out: Path, task: str, method_name: str, unit: str, passes: int, steps: int | None, seed: int) -> dict:
    """Generate (``unit`` a count: that many random scenes) or take (``grid``: the benchmark's training grid) one
    training set, train on it and score; returns its record."""
    torch.set_num_threads(1)
    from nfmp.data import load_dataset
    from nfmp.eval.runner import build_method, fit_or_reuse, score
    from nfmp.eval.statistics import machine
    from nfmp.metrics import inside_convex_hull, same_scenes
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    folder, budget = budget_of(method_name, passes, steps)
    started = time.perf_counter()
    name, train_set = training_set(bench, out, task, unit)
    generate_s = time.perf_counter() - started
    run_dir = out / "runs" / task / folder / name / f"seed_{seed}"
    overrides = [] if budget is None else [f"train.steps={budget}" if method_name == "nfmp" else f"steps={budget}"]
    method = fit_or_reuse(build_method(method_name, "demo", overrides), train_set, run_dir, seed, "cpu", False)
    log = run_dir / "log.jsonl"
    step_s = [json.loads(line)["step_s"] for line in log.read_text().splitlines()] if log.exists() else [method.training["seconds"] / method.training["steps"]]
    record = {
        "method": method_name,
        "task": task,
        "draw": "grid" if unit.startswith("grid") else "random",
        "count": len(train_set),
        "passes": passes if method_name == "nfmp" else None,
        "steps": steps,
        "seed": seed,
        "optimiser_steps": method.training["steps"],
        "train_s": method.training["seconds"],
        "median_step_ms": 1000 * statistics.median(step_s),
        "generate_s": generate_s,
        "machine": machine("cpu"),
        "date": time.strftime("%Y-%m-%d"),
        "scored": time.strftime("%Y-%m-%d"),
        "sets": {},
    }
    world = World(get_task(task).robot_config())
    try:
        for test in TEST_SETS:
            dataset = load_dataset(bench / "data" / task / test)
            record["sets"][test] = score(method, dataset, task, world, per_scene=True)
            tested, trained = dataset.task_parameter_matrix(), train_set.task_parameter_matrix()
            inside, seen = inside_convex_hull(tested, trained), same_scenes(tested, trained)
            for scene, interpolated, trained_on in zip(record["sets"][test]["scenes"], inside, seen):
                scene["inside_hull"], scene["seen"] = bool(interpolated), bool(trained_on)
    finally:
        world.close()
    return record


def key(record: dict) -> tuple:
    """A record's unit: method, budget, draw, count and seed (records from before methods were named are NFMP's,
    from before grids random draws)."""
    method = record.get("method", "nfmp")
    return (method, record["passes"] if method == "nfmp" else record.get("steps"), record.get("draw", "random"), record["count"], record["seed"])


def has_scenes(record: dict) -> bool:
    """Whether ``record`` holds per-scene scores (records from before 2026-12-24 do not)."""
    return all("scenes" in record["sets"][s] and all("seen" in scene for scene in record["sets"][s]["scenes"]) for s in TEST_SETS)


def hull_success(record: dict, inside: bool) -> tuple[int, float | None]:
    """The scenes of the test sets that are not training scenes (a test grid shares some with a training grid)
    inside (or outside) the convex hull of the training scenes' task parameters, and the fraction of them the run
    solves (``None`` for none)."""
    solved = [scene["success"] for s in TEST_SETS for scene in record["sets"][s]["scenes"] if scene["inside_hull"] == inside and not scene["seen"]]
    return len(solved), (float(np.mean(solved)) if solved else None)


def seen_scenes(record: dict) -> int:
    """How many scenes of the test sets are training scenes of ``record``'s run."""
    return sum(scene["seen"] for s in TEST_SETS for scene in record["sets"][s]["scenes"])


def table(records: list[dict]) -> str:
    header = "| method | training demos | seed | optimiser steps | train s | ms / step | " + " | ".join(f"{s} error (deg) / success" for s in TEST_SETS)
    rows = [header + " | unseen, inside the training hull: success (scenes) | unseen, outside | seen scenes |", "|---|---|---|---|---|---|" + "---|" * (len(TEST_SETS) + 3)]
    for r in sorted(records, key=lambda r: (r["count"], r.get("draw", "random"), r["seed"])):
        cells = [f"{r['sets'][s]['joint_error_deg']:.2f} / {100 * r['sets'][s]['success_rate']:.0f} %" for s in TEST_SETS]
        for inside in (True, False):
            count, rate = hull_success(r, inside) if has_scenes(r) else (0, None)
            cells.append(f"{100 * rate:.0f} % ({count})" if rate is not None else f"- ({count})")
        cells.append(str(seen_scenes(r)) if has_scenes(r) else "-")
        demos = f"{r['count']} ({r.get('draw', 'random')})"
        rows.append(f"| {r.get('method', 'nfmp')} | {demos} | {r['seed']} | {r['optimiser_steps']} | {r['train_s']:.0f} | {r['median_step_ms']:.0f} | " + " | ".join(cells) + " |")
    first = records[0]
    budget = f"{first['passes']} passes over the demos" if first.get("method", "nfmp") == "nfmp" else f"{first['optimiser_steps']} steps whatever the count"
    return "\n".join(rows) + f"\n\n{budget}; the test sets' columns include the seen scenes; machine: {first['machine']}."


def plot(folders: list[Path], out: Path) -> None:
    """Success and joint error (mean over :data:`TEST_SETS`) against the number of training demos, one line per
    method, budget and draw (random: line, grid: marker), mean and range over seeds, and dotted the success on the
    test scenes that are not training scenes and lie inside the convex hull of the training scenes' task
    parameters; one row per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = [r for folder in folders for r in json.loads((folder / "scores.json").read_text())]
    tasks = sorted({r.get("task", "wall-avoidance") for r in records})
    figure, axes = plt.subplots(len(tasks), 2, figsize=(9, 3.3 * len(tasks)), squeeze=False)
    colours: dict[str, str] = {}
    for row, task in zip(axes, tasks):
        groups: dict[tuple, dict[int, list[tuple[float, float]]]] = {}
        for r in records:
            if r.get("task", "wall-avoidance") == task:
                method, budget, draw, count, _ = key(r)
                inside = hull_success(r, True)[1] if has_scenes(r) else None
                values = (
                    np.mean([100 * r["sets"][s]["success_rate"] for s in TEST_SETS]),
                    np.mean([r["sets"][s]["joint_error_deg"] for s in TEST_SETS]),
                    np.nan if inside is None else 100 * inside,
                )
                groups.setdefault((method, budget, draw), {}).setdefault(count, []).append(values)
        for (method, budget, draw), by_count in sorted(groups.items(), key=lambda item: tuple(map(str, item[0]))):
            colour = colours.setdefault(f"{method} {budget}", f"C{len(colours)}")
            counts = sorted(by_count)
            label = f"{method} ({'passes' if method == 'nfmp' else 'steps'} {budget or 'preset'}), {draw}"
            for axis, column in zip(row, (0, 1)):
                values = [np.array([v[column] for v in by_count[c]]) for c in counts]
                mean = [v.mean() for v in values]
                style = dict(marker="s", linestyle="none", markersize=8) if draw == "grid" else dict(marker="o")
                axis.plot(counts, mean, color=colour, label=label, **style)
                axis.vlines(counts, [v.min() for v in values], [v.max() for v in values], color=colour, alpha=0.5)
            inside = [np.nanmean([v[2] for v in by_count[c]]) if any(np.isfinite(v[2]) for v in by_count[c]) else np.nan for c in counts]
            if np.isfinite(inside).any():
                row[0].plot(counts, inside, color=colour, linestyle=":", marker="x" if draw == "grid" else ".", label=f"{label}: unseen scenes inside the training hull")
        row[0].set_ylabel(f"{task}\nsuccess on unseen sets (%)")
        row[0].set_ylim(-3, 103)
        row[1].set_ylabel("joint error (deg)")
        row[1].set_yscale("log")
        for axis in row:
            axis.set_xscale("log")
            axis.set_xlim(7, 160)
            axis.set_xticks([9, 27, 60, 125], ["9", "27", "60", "125"])
            axis.grid(alpha=0.3, which="both")
    for axis in axes[-1]:
        axis.set_xlabel("training demos")
    handles, labels = axes[0][0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=2, fontsize=7, frameon=False)
    figure.tight_layout(rect=(0, 0.03 * (1 + len(labels) // 2) / len(tasks), 1, 1))  # room for the legend below the panels
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=110)
    print(f"wrote {out}")


def main() -> None:
    if sys.argv[1:2] == ["plot"]:
        plotter = argparse.ArgumentParser(prog="bench_demo_count.py plot", description="one figure of the records of DIR/scores.json")
        plotter.add_argument("folders", nargs="+", type=Path, help="output folders of runs of this script")
        plotter.add_argument("--out", type=Path, required=True)
        arguments = plotter.parse_args(sys.argv[2:])
        plot(arguments.folders, arguments.out)
        return
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True, help="an nfmp benchmark folder with data/TASK/{train_3,test_4,test_5,random_20}")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--task", default="wall-avoidance")
    parser.add_argument("--method", default="nfmp", help="nfmp (default) or a trained baseline, e.g. diffusion-policy")
    parser.add_argument("--counts", default="9,27,60,125", help="comma-separated numbers of random demos, and grid for the benchmark's training grid")
    parser.add_argument("--passes", type=int, default=1500, help="nfmp's train.steps: how often each demo is trained on (default: the demo preset's 1500)")
    parser.add_argument("--steps", type=int, help="another method's optimiser steps, whatever the count (default: its demo preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    units = [unit.strip() for unit in args.counts.split(",")]
    if not all(unit == "grid" or (unit.isdigit() and int(unit) >= 1) or (unit.startswith("grid_") and unit[5:].isdigit() and int(unit[5:]) >= 2) for unit in units):
        parser.error(f"--counts: expected positive numbers, grid and grid_G (G >= 2), got {args.counts!r}")
    args.out.mkdir(parents=True, exist_ok=True)
    scores_path = args.out / "scores.json"

    def stored() -> dict[tuple, dict]:
        return {key(r): r for r in json.loads(scores_path.read_text())} if scores_path.exists() else {}

    done = stored()
    mine: dict[tuple, dict] = {}
    budget = args.passes if args.method == "nfmp" else args.steps

    def unit_key(unit: str) -> tuple:
        from nfmp.data import load_dataset

        own = load_dataset(training_grid(args.bench, args.task))
        if unit == "grid":
            draw, count = "grid", len(own)
        elif unit.startswith("grid_"):
            draw, count = "grid", int(unit[5:]) ** len(own.task_parameter_names)
        else:
            draw, count = "random", int(unit)
        return (args.method, budget, draw, count, args.seed)

    keys = {unit: unit_key(unit) for unit in units}
    # a record from before the per-scene scores is scored again (its fitted run is reused)
    todo = sorted((unit for unit in units if keys[unit] not in done or not has_scenes(done[keys[unit]])), key=lambda unit: keys[unit][3], reverse=True)
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(run_count, args.bench, args.out, args.task, args.method, unit, args.passes, args.steps, args.seed) for unit in todo]
        for future in as_completed(futures):
            record = future.result()
            earlier = done.get(key(record))
            if earlier is not None:  # re-scored: the training measurements stay those of the fit
                record |= {name: earlier[name] for name in ("generate_s", "date") if name in earlier}
            mine[key(record)] = record
            # read again before writing: another invocation on the same --out may have added or re-scored records
            # since; of those, only the ones this invocation made replace the file's
            done = {**stored(), **mine}
            scores_path.write_text(json.dumps(sorted(done.values(), key=lambda r: tuple(map(str, key(r)))), indent=2) + "\n")
            print(f"{args.method} {record['count']} demos ({record['draw']}, seed {record['seed']}): {record['train_s']:.0f} s", flush=True)
    text = table([r for k, r in done.items() if k[:2] == (args.method, budget) and r.get("task", args.task) == args.task])
    name = f"table_passes_{args.passes}.md" if args.method == "nfmp" else f"table_{args.method}_steps_{args.steps or 'preset'}.md"
    (args.out / name).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
