"""Wall time of ``nfmp benchmark generalisation --quick`` with ``--backend ray`` next to ``--jobs 2`` (local worker
processes), on the same datasets, one after the other, and a check that both give identical scores.

    python benchmarks/bench_backends.py [--out /tmp/bench_backends] [--order ray,local]

The datasets are generated once first (a benchmark of the nearest demo alone, which trains nothing) and copied
into both output folders, so that the two timed runs differ only in where their runs are fitted and scored. Prints
the wall times, the load average before and after each (other jobs on the machine slow both down), and whether
every run's joint error, joint MAE and success rate are identical.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from nfmp.eval.statistics import machine

SCORES = ("joint_error_deg", "joint_mae_deg", "success_rate")


def _benchmark(out: Path, *options: str) -> float:
    """Run ``nfmp benchmark generalisation --quick --out OUT OPTIONS`` and return its wall seconds."""
    command = [sys.executable, "-m", "nfmp", "benchmark", "generalisation", "--quick", "--quiet", "--out", str(out), *options]
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def _scores(out: Path) -> dict:
    """``run -> set -> scores`` (only :data:`SCORES`) of every run under ``out/runs``."""
    return {
        str(path.parent.relative_to(out / "runs")): {s: {k: v[k] for k in SCORES} for s, v in json.loads(path.read_text()).items()}
        for path in sorted((out / "runs").rglob("evaluation.json"))
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_backends"))
    parser.add_argument("--order", default="local,ray", help="which backend runs first (default local,ray)")
    args = parser.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    _benchmark(args.out / "data_only", "--methods", "nearest")
    backends = {"local": ("local --jobs 2", ["--jobs", "2"]), "ray": ("ray", ["--backend", "ray"])}
    timed = {backends[name][0]: (name, backends[name][1]) for name in args.order.split(",")}
    walls, loads = {}, {}
    for label, (folder, options) in timed.items():
        shutil.copytree(args.out / "data_only" / "data", args.out / folder / "data")
        before = os.getloadavg()[0]
        walls[label] = _benchmark(args.out / folder, *options)
        loads[label] = (before, os.getloadavg()[0])
    local, ray = _scores(args.out / "local"), _scores(args.out / "ray")
    identical = local == ray and len(local) > 0
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"{machine('cpu')}; {date}")
    print("| backend | wall time (s) | 1-min load average before, after |")
    print("|---|---|---|")
    for label, wall in walls.items():
        print(f"| `{label}` | {wall:.0f} | {loads[label][0]:.1f}, {loads[label][1]:.1f} |")
    print(f"{len(local)} runs; joint error, joint MAE and success rate identical on every set: {identical}")
    if not identical:
        raise SystemExit("the backends disagree")


if __name__ == "__main__":
    main()
