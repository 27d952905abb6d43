"""Writing predicted trajectories to CSV, JSON or NPY, chosen by the file extension."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from nfmp.errors import ConfigError, UnsafeOutputError
from nfmp.kinematics import TOOL_POSE_NAMES
from nfmp.kinematics.tool_space import JointMotion
from nfmp.motions import MotionSolutions
from nfmp.ood import Verdict

FORMATS = (".csv", ".json", ".npy")


def check_output_path(path: str | os.PathLike, every_mode: bool = False) -> str:
    """The lower-case suffix of an output ``path``, or :class:`ConfigError` if :func:`write_predictions` cannot
    write it (an unknown format, or every mode into ``.npy``); callers check before a long inference."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(f"{path}: unknown output format {suffix!r}; use one of {', '.join(FORMATS)}")
    if every_mode and suffix == ".npy":
        raise ConfigError(f"{path}: an .npy file holds one trajectory per scene; write every mode to a .csv or .json file")
    return suffix


def write_predictions(
    path: str | os.PathLike,
    trajectories: np.ndarray,
    times: np.ndarray,
    scene_names: list[str],
    joint_names: list[str],
    units: str,
    reconstruction_error: np.ndarray | None = None,
    weights: np.ndarray | None = None,
    time_unit: str = "normalised",
    verdict: Verdict | None = None,
    modes: list[MotionSolutions] | None = None,
    tool_motion: JointMotion | None = None,
) -> list[Path]:
    """Write ``trajectories (S, T, n)`` (joint values in ``units``) at ``times (T,)`` (in ``time_unit``:
    ``normalised`` for [0, 1], or ``s``); returns the files written. Non-finite trajectories are refused
    (:class:`UnsafeOutputError`) and nothing is written.

    ``reconstruction_error (S,)`` and ``weights (S, N_train)`` are NFMP's (scene reconstruction MSE after
    test-time optimisation, convex weights on the training embeddings); other methods have neither.
    ``verdict`` is the out-of-distribution flag of a calibrated NFMP run (:class:`nfmp.ood.Verdict`).
    ``modes``: every mode of each scene (:class:`nfmp.motions.MotionSolutions`, best first, ``trajectories`` then
    being each scene's first) to write them all, with their costs. ``tool_motion``: for a method fitted in tool
    space, the predicted tool path of each scene's ``trajectories`` and the inverse kinematics' residual per row.

    - ``.json``: ``{"joint_names", "units", "times", "trajectories" (S, T, n), "scenes": [{"scene",
      "reconstruction_mse", "scene_error_bound", "novelty_limit", "novelty", "in_distribution", "weights"}]}``
      (``novelty`` and its limit where the run has a scene support); with ``modes``, each scene also has
      ``"modes": [{"cost", "trajectory" (T, n)}, ...]``; with ``tool_motion``, ``"tool_pose_names"`` and per scene
      ``"tool_path" (T, 9)``, ``"ik_position_residual_m" (T,)`` and ``"ik_rotation_residual_rad" (T,)``;
    - ``.csv``: long format, one row per scene and time step: ``scene, [mode, cost,] [reconstruction_mse,
      [in_distribution,]] t, <joints...>[, <tool pose...>, ik_position_residual_m, ik_rotation_residual_rad]``
      (``in_distribution`` is ``true`` or ``false``; ``mode`` 0 is the best; the tool columns with ``tool_motion``
      and one trajectory per scene);
    - ``.npy``: the ``(S, T, n)`` array, with the scene names, times and errors in a sidecar ``<name>.json`` (which
      replaces an earlier sidecar, but never another file); one trajectory per scene only (no ``modes``).
    """
    path = Path(path)
    suffix = check_output_path(path, modes is not None)
    every = [s.trajectories for s in modes] if modes is not None else [t[None] for t in trajectories]
    bad = [name for name, trajectory in zip(scene_names, every) if not np.isfinite(trajectory).all()]
    if bad:
        raise UnsafeOutputError(f"{path}: not written; the trajectories of {', '.join(bad)} have NaN or infinite values")
    path.parent.mkdir(parents=True, exist_ok=True)
    scenes = [
        {
            "scene": name,
            **({"reconstruction_mse": float(reconstruction_error[i])} if reconstruction_error is not None else {}),
            **({**verdict.bounds(), **verdict.entry(i)} if verdict is not None else {}),
            **({"weights": weights[i].tolist()} if weights is not None else {}),
            **({"modes": [{"cost": float(c), "trajectory": m.tolist()} for m, c in zip(modes[i].trajectories, modes[i].costs)]} if modes is not None else {}),
            **(_tool_entry(tool_motion, i) if tool_motion is not None else {}),
        }
        for i, name in enumerate(scene_names)
    ]
    summary = {"joint_names": joint_names, "units": units, "time_unit": time_unit, "times": times.tolist(), "scenes": scenes}
    if tool_motion is not None:
        summary["tool_pose_names"] = list(TOOL_POSE_NAMES)
    if suffix == ".json":
        path.write_text(json.dumps({**summary, "trajectories": trajectories.tolist()}) + "\n")
        return [path]
    if suffix == ".npy":
        sidecar = path.with_suffix(".json")
        if sidecar.exists() and not _is_sidecar(sidecar):
            raise ConfigError(f"{sidecar}: exists and is not an nfmp prediction sidecar; the .npy output writes its scene names and times there, so choose another --out")
        np.save(path, trajectories, allow_pickle=False)
        sidecar.write_text(json.dumps(summary, indent=2) + "\n")
        return [path, sidecar]
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        columns = [key for key in ("reconstruction_mse", "in_distribution") if scenes and key in scenes[0]]
        tool = tool_motion is not None and modes is None
        tool_columns = [*TOOL_POSE_NAMES, "ik_position_residual_m", "ik_rotation_residual_rad"] if tool else []
        writer.writerow(["scene", *(["mode", "cost"] if modes is not None else []), *columns, "t", *joint_names, *tool_columns])
        for index, (entry, paths) in enumerate(zip(scenes, every)):
            for mode, trajectory in enumerate(paths):
                numbered = [str(mode), repr(float(modes[index].costs[mode]))] if modes is not None else []
                scene = [entry["scene"], *numbered, *(_csv_cell(entry[key]) for key in columns)]
                extra = (
                    np.column_stack([tool_motion.tool_paths[index], tool_motion.position_residuals[index], tool_motion.rotation_residuals[index]])
                    if tool
                    else np.zeros((len(trajectory), 0))
                )
                for stamp, row, more in zip(times, trajectory, extra):
                    writer.writerow([*scene, repr(float(stamp)), *(repr(float(v)) for v in row), *(repr(float(v)) for v in more)])
    return [path]


def _tool_entry(motion: JointMotion, index: int) -> dict:
    """Scene ``index``'s tool path and inverse-kinematics residuals, for its JSON entry."""
    return {
        "tool_path": motion.tool_paths[index].tolist(),
        "ik_position_residual_m": motion.position_residuals[index].tolist(),
        "ik_rotation_residual_rad": motion.rotation_residuals[index].tolist(),
    }


def _csv_cell(value: float | bool) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else repr(float(value))


def _is_sidecar(path: Path) -> bool:
    """Whether ``path`` holds the JSON sidecar of an earlier ``.npy`` prediction."""
    try:
        content = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(content, dict) and {"joint_names", "units", "times", "scenes"} <= set(content) and "trajectories" not in content


def every_mode(solutions: list[MotionSolutions], scene_names: list[str]) -> tuple[np.ndarray, list[str]]:
    """Every mode of every scene as one array ``(sum K_i, T, n)``, with a label for each (``scene (mode k)``),
    for the motion-limit checks of a ``--modes all`` prediction."""
    trajectories = np.concatenate([s.trajectories for s in solutions])
    labels = [f"{name} (mode {k})" for name, s in zip(scene_names, solutions) for k in range(len(s.costs))]
    return trajectories, labels
