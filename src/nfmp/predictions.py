"""Writing predicted trajectories to CSV, JSON or NPY, chosen by the file extension."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from nfmp.errors import ConfigError

FORMATS = (".csv", ".json", ".npy")


def write_predictions(
    path: str | os.PathLike,
    trajectories: np.ndarray,
    times: np.ndarray,
    scene_names: list[str],
    joint_names: list[str],
    units: str,
    reconstruction_error: np.ndarray,
    weights: np.ndarray | None = None,
) -> list[Path]:
    """Write ``trajectories (S, T, n)`` at ``times (T,)``; returns the files written.

    - ``.json``: ``{"joint_names", "units", "times", "trajectories" (S, T, n), "scenes": [{"scene",
      "reconstruction_mse", "weights"}]}``;
    - ``.csv``: long format, one row per scene and time step: ``scene, reconstruction_mse, t, <joints...>``;
    - ``.npy``: the ``(S, T, n)`` array, with the scene names and errors in a sidecar ``<name>.json``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(f"{path}: unknown output format {suffix!r}; use one of {', '.join(FORMATS)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    scenes = [
        {"scene": name, "reconstruction_mse": float(err), **({"weights": weights[i].tolist()} if weights is not None else {})}
        for i, (name, err) in enumerate(zip(scene_names, reconstruction_error))
    ]
    summary = {"joint_names": joint_names, "units": units, "times": times.tolist(), "scenes": scenes}
    if suffix == ".json":
        path.write_text(json.dumps({**summary, "trajectories": trajectories.tolist()}) + "\n")
        return [path]
    if suffix == ".npy":
        np.save(path, trajectories, allow_pickle=False)
        sidecar = path.with_suffix(".json")
        sidecar.write_text(json.dumps(summary, indent=2) + "\n")
        return [path, sidecar]
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["scene", "reconstruction_mse", "t", *joint_names])
        for name, err, trajectory in zip(scene_names, reconstruction_error, trajectories):
            for stamp, row in zip(times, trajectory):
                writer.writerow([name, repr(float(err)), repr(float(stamp)), *(repr(float(v)) for v in row)])
    return [path]
