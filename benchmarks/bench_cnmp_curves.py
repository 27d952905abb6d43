"""Learning curves of the trained baselines (CNMP and diffusion) on a benchmark task: training-demo and
unseen-scene joint error (degrees) against the training step, over seeds, for one config. The budgets of the CNMP
and diffusion presets and the curves in docs/baselines.md come from this script.

    # a task's datasets as `nfmp benchmark` writes them (DATA/train_3, DATA/test_4, ...)
    .venv/bin/python benchmarks/bench_cnmp_curves.py run --data BENCH/data/peg-in-hole --method tp-cnmp \\
        --preset demo [--set lr_decay=none --set steps=30000] [--seeds 3] [--threads 1] [--test test_4] \\
        [--every 1000] [--execute] [--keep RUNS] --out curves/peg-tp.json
    # one figure from several runs (one panel per file, three per row, train dashed, test solid, mean and range over seeds)
    .venv/bin/python benchmarks/bench_cnmp_curves.py plot curves/*.json --out docs/baselines_curves.png

``run`` prints the mean and the worst seed at every check and writes everything to ``--out`` (JSON). With the
preset's cosine decay only the last row is what that budget gives (the learning rate is still high earlier); for a
CNMP curve of the error against the budget, run with ``--set lr_decay=none``. A diffusion baseline's checks use its
EMA weights (what a run of that many steps would keep, but for the learning rate's decay). ``--execute`` also replays
every check's predictions in the simulated task and records the success rates beside the errors: the budget of a
baseline is where its success levels off, which its joint error need not show (DP3 on task D: unseen-pose error
level from 16k steps, success 0 % at 20k, 42 % at 40k). ``--keep RUNS`` keeps each seed's final run in
``RUNS/seed_S`` (to score it further, e.g. ``nfmp evaluate RUNS/seed_0 --data ... --execute``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from nfmp.config import with_overrides
from nfmp.data import load_dataset
from nfmp.eval.statistics import machine
from nfmp.methods import METHODS
from nfmp.metrics import joint_error, unit_factor


def run(args: argparse.Namespace) -> None:
    torch.set_num_threads(args.threads)
    if args.execute:
        from nfmp.sim.execute import execute_trajectories
    train_set = load_dataset(args.data / args.train)
    test_set = load_dataset(args.data / args.test)
    method_cls = METHODS[args.method]
    config = with_overrides(method_cls.presets[args.preset], args.set + ([f"validate_every={args.every}"] if args.every else []))
    factor, _ = unit_factor(train_set.units)
    steps = config.trajectory_steps
    sets = {"train": train_set, "test": test_set}
    expected = {name: dataset.trajectories(steps) for name, dataset in sets.items()}
    seeds: dict[str, dict] = {}
    for seed in range(args.seeds):
        curve: dict[str, list[float]] = {"step": [], "train": [], "test": []} | ({"train_success": [], "test_success": []} if args.execute else {})

        def monitor(step: int, method) -> None:
            curve["step"].append(step)
            for name, dataset in sets.items():
                predicted = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), steps).trajectories
                curve[name].append(float(joint_error(predicted, expected[name]).mean() * factor))
                if args.execute:
                    curve[f"{name}_success"].append(execute_trajectories(dataset.task, dataset, predicted).success_rate)
            executed = f" (success {100 * curve['train_success'][-1]:.0f} % / {100 * curve['test_success'][-1]:.0f} %)" if args.execute else ""
            print(f"seed {seed} step {step}: train {curve['train'][-1]:.2f} deg, {args.test} {curve['test'][-1]:.2f} deg{executed}", flush=True)

        started = time.perf_counter()
        with tempfile.TemporaryDirectory() as folder:
            run_dir = args.keep / f"seed_{seed}" if args.keep else Path(folder) / "run"
            method_cls(config).fit(train_set, run_dir, seed=seed, show_progress=False, monitor=monitor)
        seeds[str(seed)] = {**curve, "seconds": time.perf_counter() - started}
        print(f"seed {seed}: train {curve['train'][-1]:.2f} deg, {args.test} {curve['test'][-1]:.2f} deg, {seeds[str(seed)]['seconds']:.0f} s", flush=True)
    report = {
        "label": args.label or f"{args.method} {args.data.name} {' '.join(args.set)}".strip(),
        "task": args.data.name,
        "method": args.method,
        "test_set": args.test,
        "overrides": args.set,
        "config": dataclasses.asdict(config),
        "machine": machine("cpu"),
        "date": time.strftime("%Y-%m-%d"),
        "seeds": seeds,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"{report['label']} ({report['machine']})")
    executed = [f"{name} success mean | {name} success min" for name in ("train", args.test)] if args.execute else []
    print(" | ".join([f"| step | train mean | train max | {args.test} mean | {args.test} max", *executed]) + " |")
    print("|---|---|---|---|---|" + "---|---|" * len(executed))
    for row, step in enumerate(next(iter(seeds.values()))["step"]):
        cells = [f"{step}"]
        for name in ("train", "test"):
            errors = np.array([s[name][row] for s in seeds.values()])
            cells += [f"{errors.mean():.2f}", f"{errors.max():.2f}"]
        if args.execute:
            for name in ("train_success", "test_success"):
                rates = 100 * np.array([s[name][row] for s in seeds.values()])
                cells += [f"{rates.mean():.0f} %", f"{rates.min():.0f} %"]
        print("| " + " | ".join(cells) + " |")


def plot(args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reports = [json.loads(Path(path).read_text()) for path in args.files]
    columns = min(3, len(reports))
    rows = -(-len(reports) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.2 * rows), squeeze=False)
    for axis in axes.flat[len(reports):]:
        axis.set_visible(False)
    for axis, report in zip(axes.flat, reports):
        seeds = list(report["seeds"].values())
        steps = np.array(seeds[0]["step"])
        for name, style in (("train", "--"), ("test", "-")):
            values = np.array([s[name] for s in seeds])
            label = "training demos" if name == "train" else report["test_set"]
            axis.plot(steps, values.mean(0), style, label=label)
            axis.fill_between(steps, values.min(0), values.max(0), alpha=0.2)
        axis.set_yscale("log")
        axis.set_title(report["label"], fontsize=8)
        axis.set_xlabel("training step")
        axis.grid(alpha=0.3, which="both")
    for row in axes:
        row[0].set_ylabel("joint error (deg)")
    axes[0][0].legend(fontsize=7)
    figure.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    runner = commands.add_parser("run", help="train over seeds and record the curves")
    runner.add_argument("--data", type=Path, required=True, help="a task's data folder (holding train_3, test_4, ...)")
    trained = [name for name, cls in METHODS.items() if cls.family in ("cnmp", "diffusion")]
    runner.add_argument("--method", default="tp-cnmp", choices=trained)
    runner.add_argument("--preset", default="demo")
    runner.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override of the method (repeatable)")
    runner.add_argument("--seeds", type=int, default=3)
    runner.add_argument("--threads", type=int, default=1)
    runner.add_argument("--train", default="train_3")
    runner.add_argument("--test", default="test_4")
    runner.add_argument("--every", type=int, help="check every N steps (default: the config's validate_every)")
    runner.add_argument("--execute", action="store_true", help="also replay every check's predictions in simulation and record the success rates (the sim extra; simulated datasets)")
    runner.add_argument("--keep", type=Path, metavar="RUNS", help="keep each seed's run in RUNS/seed_S (default: thrown away)")
    runner.add_argument("--label")
    runner.add_argument("--out", type=Path, required=True)
    runner.set_defaults(handler=run)
    plotter = commands.add_parser("plot", help="one panel per curves file")
    plotter.add_argument("files", nargs="+")
    plotter.add_argument("--out", type=Path, required=True)
    plotter.set_defaults(handler=plot)
    args = parser.parse_args()
    args.handler(args)


if __name__ == "__main__":
    main()
