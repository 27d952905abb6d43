"""The LeRobot round trip on the simulated peg-in-hole benchmark: every set (training grid 3, test grids 4 and 5,
random 20) exported with ``nfmp export lerobot`` and imported back with ``nfmp import lerobot``, checked against the
original (scenes: mean and largest absolute error in grey levels; trajectories: equal), then the full benchmark
(NFMP, 3 seeds) on the original and on the round-tripped sets, in the same conditions, one after the other. Run:

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_lerobot_roundtrip.py --source BENCH/data/peg-in-hole --out DIR \
        [--seeds 3] [--jobs 2] [--codec h264] [--lossless]

``--source`` is a benchmark's data folder of the task (``nfmp benchmark generalisation --out BENCH`` makes it; the
sets are copied, not changed; finished runs in ``DIR/original`` are reused, so a copy of an earlier DIR/original
skips its training). Prints the comparison and the two success tables as Markdown for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np

from nfmp.data import load_dataset
from nfmp.eval.backends import Backend
from nfmp.eval.benchmark import BENCHMARK_PRESETS, run_benchmark
from nfmp.interop.lerobot_export import LeRobotExportConfig, export_lerobot
from nfmp.interop.lerobot_import import import_lerobot

TASK = "peg-in-hole"


def round_trip(source: Path, out: Path, codec: str, lossless: bool) -> list[dict]:
    """Copy every set of ``source`` to ``out/original``, export and import it into ``out/roundtrip``; per set the
    differences."""
    rows = []
    for folder in sorted(p for p in source.iterdir() if (p / "manifest.json").exists()):
        original = out / "original" / "data" / TASK / folder.name
        if not original.exists():
            shutil.copytree(folder, original)
        exported = out / "lerobot" / folder.name
        back = out / "roundtrip" / "data" / TASK / folder.name
        started = time.perf_counter()
        export_lerobot(original, exported, LeRobotExportConfig(codec=codec, lossless=lossless), overwrite=True, progress=False)
        import_lerobot(exported, back, overwrite=True, progress=False)
        seconds = time.perf_counter() - started
        a, b = load_dataset(original), load_dataset(back)
        errors = [np.abs(x.scene.astype(float) - y.scene) for x, y in zip(a.demos, b.demos)]
        rows.append({
            "set": folder.name, "demos": len(a), "seconds": seconds,
            "names_equal": [d.name for d in a.demos] == [d.name for d in b.demos],
            "trajectories_equal": all(np.array_equal(s.values, t.values) for x, y in zip(a.demos, b.demos) for s, t in zip(x.trajectories, y.trajectories)),
            "largest_time_difference": max(float(np.abs(s.times - t.times).max()) for x, y in zip(a.demos, b.demos) for s, t in zip(x.trajectories, y.trajectories)),
            "parameters_equal": all(x.task_parameters == y.task_parameters for x, y in zip(a.demos, b.demos)),
            "robot_equal": (a.robot is None and b.robot is None) or (a.robot is not None and b.robot is not None and a.robot.urdf == b.robot.urdf),
            "scene_mean_error": float(np.mean([e.mean() for e in errors])), "scene_largest_error": float(max(e.max() for e in errors)),
            "video_megabytes": sum(p.stat().st_size for p in exported.rglob("*.mp4")) / 1e6,
        })
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--codec", default="h264")
    parser.add_argument("--lossless", action="store_true", help="export lossless H.264 on RGB")
    args = parser.parse_args()
    rows = round_trip(args.source, args.out, args.codec, args.lossless)
    print(json.dumps(rows, indent=2))
    config = dataclasses.replace(BENCHMARK_PRESETS["default"], tasks=(TASK,), methods=("nfmp",), seeds=args.seeds)
    reports = {}
    for name in ("original", "roundtrip"):
        started = time.perf_counter()
        reports[name] = run_benchmark(args.out / name, config, progress=False, backend=Backend("local", args.jobs))
        print(f"{name}: {time.perf_counter() - started:.0f} s")
        print((args.out / name / "table.md").read_text())
    (args.out / "roundtrip.json").write_text(json.dumps({"sets": rows, "summary": {k: r["summary"] for k, r in reports.items()}}, indent=2, default=str) + "\n")


if __name__ == "__main__":
    main()
