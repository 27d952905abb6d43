"""Peak memory of ``nfmp import lerobot`` against the number of episodes: synthetic datasets of G x G scenes
(128 x 128 images, 100-row trajectories) exported as LeRobot v3.0 (H.264, 500 episodes per file), then imported in
a fresh process each, whose peak resident memory (``ru_maxrss``) is reported beside that of a process that only
imports the modules. Run:

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_import_memory.py --grids 5,15,30 --out DIR

Prints a Markdown table for BENCHMARKS.md: episodes, decoded size of every video frame (what holding the videos in
memory would take), export and import seconds, peak memory.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

MEASURE = """
import resource, sys, time
from nfmp.interop.lerobot_import import import_lerobot
if sys.argv[1] != "-":
    started = time.perf_counter()
    import_lerobot(sys.argv[1], sys.argv[2], progress=False)
    print(time.perf_counter() - started)
else:
    print(0.0)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def measure(source: str, out: str) -> tuple[float, float]:
    """``(seconds, peak MiB)`` of importing ``source`` into ``out`` in a fresh process (``source`` ``-``: imports
    the modules only)."""
    lines = subprocess.run([sys.executable, "-c", MEASURE, source, out], check=True, capture_output=True, text=True).stdout.split()
    return float(lines[0]), float(lines[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grids", default="5,15,30")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    from nfmp.data import write_dataset
    from nfmp.data.synthetic import grid_dataset
    from nfmp.interop.lerobot_export import export_lerobot

    _, baseline = measure("-", "-")
    print(f"modules only: {baseline:.0f} MiB")
    print("| episodes | all frames decoded (MiB) | export (s) | import (s) | peak memory of the import (MiB) |")
    print("|---|---|---|---|---|")
    for grid in (int(g) for g in args.grids.split(",")):
        dataset = grid_dataset(grid, size=128, steps=100)
        folder = args.out / f"grid_{grid}"
        write_dataset(dataset, folder / "nfmp", overwrite=True)
        del dataset
        started = time.perf_counter()
        episodes = export_lerobot(folder / "nfmp", folder / "lerobot", overwrite=True, progress=False)
        exported = time.perf_counter() - started
        seconds, peak = measure(str(folder / "lerobot"), str(folder / "back"))
        frames = episodes * 100 * 128 * 128 * 3 / 2**20
        print(f"| {episodes} | {frames:.0f} | {exported:.1f} | {seconds:.1f} | {peak:.0f} |", flush=True)


if __name__ == "__main__":
    main()
