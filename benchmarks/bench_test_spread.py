"""The spread of the numbers that the accuracy tests check, over seeds and torch thread counts.

The same seed gives other floating-point results on another CPU model (AVX2 against AVX-512/AMX) or thread count,
and a CNMP or NFMP fit can land far away from a tiny difference; a test limit must sit outside the whole spread.
This fits every case of ``tests/test_baselines.py`` (synthetic task, 3x3 grid, scored on it and on the 4x4 grid)
and the NFMP model of ``tests/test_end_to_end.py`` with every seed and thread count, and prints min / median / max:

    .venv/bin/python benchmarks/bench_test_spread.py [--seeds 0 1 2 3 4] [--threads 1 2] [--cases tp-cnmp c-cnmp nfmp]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from conftest import SMALL_CONFIG  # noqa: E402
from test_baselines import CASES, STEPS  # noqa: E402

from nfmp.data.synthetic import grid_dataset  # noqa: E402
from nfmp.eval.benchmark import machine  # noqa: E402
from nfmp.eval.demo import nearest_demo_error  # noqa: E402
from nfmp.eval.evaluate import evaluate  # noqa: E402
from nfmp.eval.metrics import joint_error  # noqa: E402
from nfmp.methods import (
    METHODS,  # noqa: E402
    NFMPMethod,  # noqa: E402
)
from nfmp.train import train  # noqa: E402


def baseline_errors(case: str, seed: int, train_set, test_set, folder: Path) -> tuple[float, float]:
    """Mean train and test joint error (deg) of a test_baselines case fitted with ``seed``."""
    name, config, _, _ = CASES[case]
    method = METHODS[name](config)
    method.fit(train_set, folder / f"{case}_{seed}_{torch.get_num_threads()}", seed=seed, show_progress=False)
    errors = []
    for dataset in (train_set, test_set):
        predicted = method.predict(dataset.scenes(), dataset.task_parameter_matrix(), STEPS)
        errors.append(float(np.degrees(joint_error(predicted, dataset.trajectories(STEPS))).mean()))
    return errors[0], errors[1]


def nfmp_ratio(seed: int, train_set, test_set, folder: Path) -> tuple[float, float]:
    """test_end_to_end's NFMP error on the 4x4 grid (deg) and its ratio to the nearest demo's."""
    config = SMALL_CONFIG.replace(train=dataclasses.replace(SMALL_CONFIG.train, seed=seed))
    run_dir = folder / f"nfmp_{seed}_{torch.get_num_threads()}"
    train(train_set, config, run_dir, show_progress=False)
    error = float(evaluate(NFMPMethod.load(run_dir), test_set).joint_error.mean())
    return error, error / float(nearest_demo_error(train_set, test_set, STEPS).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--cases", nargs="+", default=[c for c in CASES if CASES[c][1] is not None] + ["nfmp"])
    args = parser.parse_args()
    train_set, test_set = grid_dataset(3), grid_dataset(4)
    print(f"{machine('cpu').split(' with ')[0]}, {platform.machine()}; seeds {args.seeds}, threads {args.threads}")
    print("| case | limits | first value min / median / max | second value min / median / max |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for case in args.cases:
            values = []
            for threads in args.threads:
                torch.set_num_threads(threads)
                for seed in args.seeds:
                    if case == "nfmp":
                        values.append(nfmp_ratio(seed, train_set, test_set, Path(folder)))
                    else:
                        values.append(baseline_errors(case, seed, train_set, test_set, Path(folder)))
                    print(f"  {case} threads {threads} seed {seed}: {values[-1][0]:.3f} / {values[-1][1]:.3f}", file=sys.stderr, flush=True)
            table = np.array(values)
            limits = "NFMP deg / ratio to nearest < 0.75" if case == "nfmp" else f"train < {CASES[case][2]}, test < {CASES[case][3]}"
            cells = [f"{np.min(col):.2f} / {np.median(col):.2f} / {np.max(col):.2f}" for col in table.T]
            print(f"| {case} | {limits} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
