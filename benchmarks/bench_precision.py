"""Precision protocol of issue 13: NFMP variants (training and TTO options) on both simulated tasks, every seed,
every benchmark set, scored by joint error and simulated success, with the **oracle hull** (convex weights fitted
to the true motion) beside each model so that the TTO's share and the fields' share of the error stay apart.

    .venv/bin/python benchmarks/bench_precision.py --bench BENCH --out DIR \\
        --variant default: --variant one-band:model.deformation.bands=1 \\
        --variant vertex:tto.keep_start=true [--tasks peg-in-hole,wall-avoidance] [--seeds 0,1,2] [--jobs 2]

``BENCH`` is a folder of ``nfmp benchmark generalisation`` (its ``data/TASK/SET`` datasets). A variant is
``NAME:OPTION=VALUE,...``; options under ``tto.`` change only the test-time optimisation, any other option is a
training option (``--set`` syntax) and trains a model of its own (``demo`` preset, seed ``train.seed``) into
``DIR/runs/TASK/NAME/seed_S``, reused when it exists. Variants without training options reuse the benchmark's own
NFMP runs (``BENCH/runs/TASK/nfmp/seed_S``) when they exist. Every score is appended to ``DIR/scores.jsonl``
(finished scores are not recomputed) and the table is written to ``DIR/table.md``. Units run in ``--jobs``
worker processes of one torch thread each.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

SETS = ("train_3", "test_4", "test_5", "random_20")


@dataclass(frozen=True)
class Variant:
    """A named list of training options (``--set`` syntax) and TTO options (``tto.`` names)."""

    name: str
    train: tuple[str, ...]
    tto: tuple[str, ...]

    @classmethod
    def parse(cls, text: str) -> Variant:
        name, _, options = text.partition(":")
        pairs = tuple(p for p in options.split(",") if p)
        if not name or any("=" not in p for p in pairs):
            raise SystemExit(f"--variant {text!r}: expected NAME:OPTION=VALUE,...")
        return cls(name, tuple(p for p in pairs if not p.startswith("tto.")), tuple(p for p in pairs if p.startswith("tto.")))


def run_folder(bench: Path, out: Path, task: str, variant: Variant, seed: int) -> Path:
    """Where a variant's model for one task and seed lives (the benchmark's own run when it trains nothing new)."""
    own = bench / "runs" / task / "nfmp" / f"seed_{seed}"
    if not variant.train and (own / "model.safetensors").exists():
        return own
    return out / "runs" / task / (variant.name if variant.train else "default") / f"seed_{seed}"


def score_unit(bench: Path, out: Path, task: str, variant: Variant, seed: int, sets: tuple[str, ...]) -> list[dict]:
    """Train (when needed) and score one (task, variant, seed): one record per set, with the oracle hull's score."""
    torch.set_num_threads(1)
    from nfmp.config import preset, with_overrides
    from nfmp.data import load_dataset
    from nfmp.metrics import joint_error
    from nfmp.eval.oracle import fit_hull_to_motion
    from nfmp.motions import best_trajectories
    from nfmp.predict import decode_motion, load_run
    from nfmp.runs import MODEL_FILE
    from nfmp.sim.execute import execute_trajectories
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World
    from nfmp.train import train
    from nfmp.tto import scene_reconstruction_error, test_time_optimise

    folder = run_folder(bench, out, task, variant, seed)
    train_seconds = None
    if not (folder / MODEL_FILE).exists():
        config = with_overrides(preset("demo"), [*variant.train, f"train.seed={seed}"])
        started = time.perf_counter()
        train(load_dataset(bench / "data" / task / SETS[0]), config, folder, show_progress=False)
        train_seconds = time.perf_counter() - started
    run = load_run(folder)
    tto = with_overrides(run.config, list(variant.tto)).tto
    world = World(get_task(task).robot_config())
    records = []
    try:
        for name in sets:
            dataset = load_dataset(bench / "data" / task / name)
            truth = dataset.trajectories(100)
            scenes = dataset.scenes()
            started = time.perf_counter()
            result = test_time_optimise(run.model, scenes, tto)
            tto_seconds = (time.perf_counter() - started) / len(dataset)
            record = {"task": task, "variant": variant.name, "seed": seed, "set": name, "tto_s_per_scene": tto_seconds,
                      "train_s": train_seconds}
            oracle = fit_hull_to_motion(run.model, truth)
            scene_errors = {
                "tto": result.reconstruction_error,
                "oracle": scene_reconstruction_error(run.model, run.modality.bank(scenes), oracle),
            }
            for kind, z in (("tto", result.embeddings), ("oracle", oracle)):
                record[f"{kind}_scene_error"] = float(np.median(scene_errors[kind]))
                predicted = best_trajectories(decode_motion(run.model, z, 100)[0])
                record[f"{kind}_error_deg"] = float(np.degrees(joint_error(predicted, truth)).mean())
                report = execute_trajectories(task, dataset, predicted, world=world)
                record[f"{kind}_success"] = report.success_rate
                offsets = [r.details["tip_offset_mm"] for r in report.scenes if "tip_offset_mm" in r.details]
                record[f"{kind}_tip_offset_mm"] = float(np.median(offsets)) if offsets else None
            # The share of scenes that the scene loss would rather explain with the TTO's weights than with the
            # oracle's: where it is high, a better optimiser of the scene loss cannot reach the oracle's motion.
            record["scene_prefers_tto"] = float(np.mean(scene_errors["tto"] < scene_errors["oracle"]))
            records.append(record)
    finally:
        world.close()
    return records


def table(records: list[dict], variants: list[str], tasks: list[str], sets: tuple[str, ...]) -> str:
    """Markdown: per variant and task, each set's joint error and success (mean over seeds, lowest seed), then over
    the unseen sets (all but the first): the oracle hull's error and success, the share of scenes whose scene loss
    prefers the TTO's weights to the oracle's, per unseen set the median final tip offset from the slot centre of
    the TTO's and the oracle's motions (peg-in-hole; mean over seeds), and the time costs."""
    lines = [
        "| variant | task | " + " | ".join(sets) + " | oracle hull, unseen | scene loss prefers TTO | tip offset (TTO, oracle) per unseen set (mm) | train (s) | TTO (s/scene) |",
        "|---|---|" + "---|" * (len(sets) + 5),
    ]
    for variant in variants:
        for task in tasks:
            mine = [r for r in records if r["variant"] == variant and r["task"] == task]
            if not mine:
                continue
            cells = []
            for name in sets:
                rows = [r for r in mine if r["set"] == name]
                success = [100 * r["tto_success"] for r in rows]
                cells.append(f"{np.mean([r['tto_error_deg'] for r in rows]):.2f}, {np.mean(success):.0f} % (min {min(success):.0f})" if rows else "")
            unseen = [r for r in mine if r["set"] != sets[0]]

            def mean(key: str, rows: list[dict] = unseen) -> float:
                values = [r[key] for r in rows if r.get(key) is not None]
                return float(np.mean(values)) if values else float("nan")

            per_set = [[r for r in unseen if r["set"] == name] for name in sets[1:]]
            tip = " / ".join(
                f"{mean('tto_tip_offset_mm', rows):.0f}, {mean('oracle_tip_offset_mm', rows):.0f}" for rows in per_set if rows
            ) if unseen and unseen[0].get("tto_tip_offset_mm") is not None else ""
            trained = [r["train_s"] for r in mine if r["train_s"] is not None and r["set"] == sets[0]]
            lines.append(
                f"| {variant} | {task} | " + " | ".join(cells)
                + f" | {mean('oracle_error_deg'):.2f}, {100 * mean('oracle_success'):.0f} % | {100 * mean('scene_prefers_tto'):.0f} % | {tip} | "
                + (f"{np.median(trained):.0f}" if trained else "(benchmark's)") + f" | {np.median([r['tto_s_per_scene'] for r in mine]):.2f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--variant", action="append", required=True, help="NAME:OPTION=VALUE,... (repeatable)")
    parser.add_argument("--tasks", default="peg-in-hole,wall-avoidance")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--sets", default=",".join(SETS))
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    variants = [Variant.parse(v) for v in args.variant]
    tasks, seeds, sets = args.tasks.split(","), [int(s) for s in args.seeds.split(",")], tuple(args.sets.split(","))
    args.out.mkdir(parents=True, exist_ok=True)
    scores = args.out / "scores.jsonl"
    records = [json.loads(line) for line in scores.read_text().splitlines()] if scores.exists() else []
    done = {(r["task"], r["variant"], r["seed"]) for r in records}
    # Training variants first, wall-avoidance (the longest) first, so that the workers stay busy to the end.
    units = sorted(
        [(t, v, s) for v in variants for t in tasks for s in seeds if (t, v.name, s) not in done],
        key=lambda u: (not u[1].train, u[0] != "wall-avoidance"),
    )
    with ProcessPoolExecutor(max_workers=args.jobs) as pool, open(scores, "a") as log:
        futures = [pool.submit(score_unit, args.bench, args.out, t, v, s, sets) for t, v, s in units]
        for future in futures:
            for record in future.result():
                log.write(json.dumps(record) + "\n")
                log.flush()
                records.append(record)
                print(json.dumps(record), flush=True)
    (args.out / "table.md").write_text(table(records, [v.name for v in variants], tasks, sets))
    print((args.out / "table.md").read_text())


if __name__ == "__main__":
    main()
