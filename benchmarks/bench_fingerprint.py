"""A fingerprint of what training and prediction compute, to show that a refactor changed no number.

Fits NFMP (60 steps of the ``demo`` preset), TP-CNMP and C-CNMP (50 steps of theirs) and the nearest demo on the
synthetic 3x3 grid, predicts the 4x4 grid, and prints a SHA-256 prefix and the sum of each method's predicted
trajectories. Run it with the code before and after a change (e.g. ``PYTHONPATH=<worktree of the old commit>/src``), one thread,
on the same machine: equal hashes mean bit-identical results.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_fingerprint.py OUT_DIR
"""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
import sys

import numpy as np
import torch

from nfmp.config import PRESETS
from nfmp.data.synthetic import grid_dataset

try:
    from nfmp.methods import METHODS
except ImportError:  # checkouts from before baselines/ became methods/ (commit 04f6574 and earlier)
    from nfmp.baselines import METHODS


def main() -> None:
    torch.set_num_threads(1)
    out = sys.argv[1]
    shutil.rmtree(out, ignore_errors=True)
    train, test = grid_dataset(3, 32, 50), grid_dataset(4, 32, 50)
    nfmp = PRESETS["demo"].replace(train=dataclasses.replace(PRESETS["demo"].train, steps=60, trajectory_steps=50))
    results = {}
    method = METHODS["nfmp"](nfmp)
    method.fit(train, f"{out}/nfmp", show_progress=False)
    results["nfmp"] = _trajectories(method.predict(test.scenes(), None, 50))
    for name in ("tp-cnmp", "c-cnmp", "nearest"):
        method = METHODS[name].from_preset("demo")
        budget = {"steps": 50} if hasattr(method.config, "steps") else {}
        method = type(method)(dataclasses.replace(method.config, trajectory_steps=50, **budget))
        method.fit(train, f"{out}/{name}", show_progress=False)
        results[name] = _trajectories(method.predict(test.scenes(), test.task_parameter_matrix(), 50))
    for name, predicted in results.items():
        print(name, hashlib.sha256(np.ascontiguousarray(predicted).tobytes()).hexdigest()[:16], float(predicted.sum()))


def _trajectories(predicted) -> np.ndarray:
    """The predicted trajectories ``(M, T, n)``: a ``MethodPrediction``'s, or the array ``predict`` returned in
    checkouts from before it (commit 2d4e670 and earlier)."""
    return getattr(predicted, "trajectories", predicted)


if __name__ == "__main__":
    main()
