"""The benchmark runner: what the generalisation, multi-valued and surface benchmarks and the sweep share.

Build a method (:func:`build_method`), generate or reuse a dataset (:func:`generated_dataset`, :func:`generated_sets`), fit a method in a
run folder or reuse the run there (:func:`fit_or_reuse`), score it on sets of scenes and keep the scores beside the
run (:func:`score_sets`, :func:`is_scored`), claim an output folder for one set of settings (:func:`claim_folder`)
and open a simulator world (:func:`simulator_world`); a benchmark's :class:`PlannedRun` is fitted on a backend by
:func:`fit_unit`. A run folder of a benchmark holds the run
(:mod:`nfmp.runs`) and :data:`EVALUATION_FILE`: per set, its scores.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from nfmp.data import DemonstrationSet, load_dataset
from nfmp.errors import ConfigError
from nfmp.methods import METHODS, Method, load_method
from nfmp.metrics import joint_error, joint_mae, nearest_trajectories, unit_factor
from nfmp.runs import MODEL_FILE

TASK_NAMES = ("peg-in-hole", "wall-avoidance", "pick-place-wall", "tilted-box")
"""The simulated tasks (:mod:`nfmp.sim.tasks`)."""
EVALUATION_FILE = "evaluation.json"


def build_method(name: str, preset: str, overrides: Sequence[str] = ()) -> Method:
    """A fresh, unfitted method ``name`` of :data:`nfmp.methods.METHODS` configured by its ``preset`` and the
    ``option=value`` ``overrides`` (:meth:`nfmp.methods.Method.with_overrides`)."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}")
    return METHODS[name].from_preset(preset).with_overrides(overrides)


def claim_folder(out: Path, file: str, settings: dict, what: str) -> None:
    """Write ``settings`` to ``out/file``, or refuse a folder whose data and runs were made with other settings
    (naming them; ``what``: ``benchmark``, ``sweep``)."""
    path = out / file
    settings = json.loads(json.dumps(settings))
    if path.exists():
        stored = json.loads(path.read_text())
        if stored != settings:
            changed = sorted(k for k in settings.keys() | stored.keys() if settings.get(k) != stored.get(k))
            raise ConfigError(f"{out} holds a {what} made with other settings ({', '.join(changed)}); choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(settings, indent=2) + "\n")


def generated_dataset(folder: Path, task: str, options: dict, image_size: int, progress: bool) -> DemonstrationSet:
    """The dataset in ``folder`` when one is there (it must match ``options``; an option with a ``to_dict``, such as
    ``perturbations``, matches its metadata in that form), otherwise generate it (:func:`nfmp.sim.generate.generate`
    with ``options``)."""
    if (folder / "manifest.json").exists():
        dataset = load_dataset(folder)
        wanted = {key: value.to_dict() if hasattr(value, "to_dict") else value for key, value in {**options, "image_size": image_size}.items()}
        found = {key: dataset.metadata.get(key) for key in wanted}
        if dataset.task != task or found != wanted:
            raise ConfigError(f"{folder} holds {dataset.task} {found}, not {task} {wanted}; remove it or choose another --out")
        return dataset
    from nfmp.sim.generate import generate

    return generate(task, folder, image_size=image_size, progress=progress, **options)


def generated_sets(out: Path, task: str, sets: dict[str, dict], image_size: int, progress: bool) -> dict[str, DemonstrationSet]:
    """:func:`generated_dataset` of every set of ``sets`` (name -> options) in ``out/data/TASK/NAME``."""
    return {name: generated_dataset(out / "data" / task / name, task, options, image_size, progress) for name, options in sets.items()}


def simulator_world(task: str):
    """One simulator world (:class:`nfmp.sim.world.World`) for all replays of ``task``."""
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    return World(get_task(task).robot_config())


def fit_or_reuse(fresh: Method, train_set: DemonstrationSet, run_dir: Path, seed: int, device: str, progress: bool) -> Method:
    """The finished run in ``run_dir``, or a fit of the unfitted ``fresh`` there (a run interrupted before it
    finished is started over).

    A finished run made with another config than ``fresh``'s (a preset changed since) is refused rather than reused
    (:meth:`nfmp.methods.Method.fit_key`).
    """
    if (run_dir / MODEL_FILE).exists():
        method = load_method(run_dir)
        if method.fit_key(train_set) != fresh.fit_key(train_set):
            raise ConfigError(f"{run_dir} was fitted with another {fresh.name} config than this benchmark's; remove it or choose another --out")
        return method
    if run_dir.exists():
        print(f"{run_dir}: unfinished run, starting it again")
        shutil.rmtree(run_dir)
    method = fresh
    method.fit(train_set, run_dir, seed=seed, device=device, show_progress=progress)
    return method


@dataclass(frozen=True)
class PlannedRun:
    """One fit a benchmark needs: ``fresh`` (unfitted) fitted with ``seed`` on the dataset of ``demos`` demos in
    ``train_dir`` into ``run_dir``; ``label`` names it in progress lines."""

    label: str
    fresh: Method
    train_dir: Path
    demos: int
    run_dir: Path
    seed: int

    def cost(self) -> tuple[int, int]:
        """Sort key, costliest first: :attr:`nfmp.methods.Method.cost_rank`, then more training demos."""
        return (self.fresh.cost_rank, -self.demos)


def fit_unit(inputs: dict[str, Path], run_dir: Path, fresh: Method, seed: int, device: str, bars: bool) -> None:
    """A :class:`nfmp.eval.backends.Unit` of a :class:`PlannedRun`: :func:`fit_or_reuse` on the dataset in
    ``inputs["train"]`` (``bars``: the training progress bar)."""
    fit_or_reuse(fresh, load_dataset(inputs["train"]), run_dir, seed, device, bars)


def is_scored(run_dir: Path, datasets: dict[str, DemonstrationSet]) -> bool:
    """Whether ``run_dir`` holds a finished run scored on every set of ``datasets``."""
    path = run_dir / EVALUATION_FILE
    return (run_dir / MODEL_FILE).exists() and path.exists() and set(datasets) <= set(json.loads(path.read_text()))


def score_sets(method: Method, datasets: dict[str, DemonstrationSet], task: str | None, world, run_dir: Path) -> dict[str, dict]:
    """:func:`score` on every set, reusing (and extending) ``run_dir/evaluation.json``."""
    path = run_dir / EVALUATION_FILE
    done = json.loads(path.read_text()) if path.exists() else {}
    for name, dataset in datasets.items():
        if name not in done:
            done[name] = score(method, dataset, task, world)
            path.write_text(json.dumps(done, indent=2) + "\n")
    return {name: done[name] for name in datasets}


def score(method: Method, dataset: DemonstrationSet, task: str | None, world=None, per_scene: bool = False) -> dict:
    """Predict every scene of ``dataset`` at the training resolution, score it against the expert and replay it in
    the simulated ``task`` (``None``: no replay).

    Returns ``joint_error_deg`` and ``joint_mae_deg`` (means over scenes, and joints for the MAE; against the nearest
    demonstrated trajectory of a scene that has several; degrees for angles, the dataset's units otherwise),
    ``success_rate`` (fraction of scenes the replayed prediction solves; only with a ``task``) and
    ``predict_seconds`` (the whole set, TTO included); with ``per_scene`` also ``scenes``, one dict per scene of
    ``dataset`` in its order: ``joint_error_deg`` and (with a ``task``) ``success``.
    """
    steps = method.dataset.trajectory_steps
    started = time.perf_counter()
    predicted = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), steps).trajectories  # (S, T, n)
    seconds = time.perf_counter() - started
    expected = nearest_trajectories(predicted, dataset.trajectory_groups(steps))
    factor, _ = unit_factor(dataset.units)
    errors = joint_error(predicted, expected)  # (S,)
    scores = {"joint_error_deg": float(errors.mean() * factor), "joint_mae_deg": float(joint_mae(predicted, expected).mean() * factor)}
    scenes = [{"joint_error_deg": float(error * factor)} for error in errors]
    if task is not None:
        from nfmp.sim.execute import execute_trajectories

        report = execute_trajectories(task, dataset, predicted, world=world)
        scores["success_rate"] = report.success_rate
        for scene, result in zip(scenes, report.scenes):
            scene["success"] = result.success
    return {**scores, "predict_seconds": seconds} | ({"scenes": scenes} if per_scene else {})
