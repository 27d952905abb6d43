"""The generalisation benchmark: the paper's Table II on the simulated tasks, for NFMP and every baseline.

For every task: generate (or reuse) a training grid and the test sets, fit every method with every seed, predict
the trajectory of every scene of the training grid (**reconstruction**: the demos the method was fitted on) and of
every test set (**generalisation**: unseen scenes), score the joint error and the joint MAE
(:mod:`nfmp.metrics`, degrees), replay every prediction in simulation (:func:`nfmp.sim.execute.execute_trajectories`)
and write the table, the results and the figures. The output folder::

    benchmark.json                   the settings that decide the data and the runs (another benchmark's are refused)
    data/<task>/<set>/               nfmp datasets: train_G (training grid), test_G (test grids), random_N (off-grid)
    runs/<task>/<method>/seed_<s>/   run folders (model.safetensors, run.json) with evaluation.json (scores per set)
    results.json                     per task, method, set and seed: joint_error_deg, joint_mae_deg, success_rate,
                                     train_seconds, train_steps, predict_seconds; mean and std over seeds in "summary"
    table.md                         Table II (joint error), success rates and joint MAE, with a caption
    figures/                         <task>_scenes.png (Figure 6 analogue), <task>_trajectories.png, joint_error.png

Datasets, finished runs and scored sets are reused, so an interrupted benchmark continues where it stopped, and
more seeds, methods or tasks can be added to a finished one. This module holds the settings
(:class:`BenchmarkConfig`, :data:`BENCHMARK_PRESETS`) and the orchestration (:func:`run_benchmark`); building,
fitting and scoring are :mod:`nfmp.eval.runner`'s, the statistics :mod:`nfmp.eval.statistics`', the table and
figures :mod:`nfmp.eval.report`'s.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from nfmp.data import DemonstrationSet
from nfmp.errors import ConfigError
from nfmp.eval.backends import Backend, Unit, run_units
from nfmp.eval.multi_valued import planned_runs as multi_valued_runs
from nfmp.eval.multi_valued import run_multi_valued
from nfmp.eval.report import error_bars, format_table, scene_figures, set_label
from nfmp.eval.runner import (
    EVALUATION_FILE,
    TASK_NAMES,
    build_method,
    claim_folder,
    fit_or_reuse,
    fit_unit,
    generated_dataset,
    is_scored,
    score_sets,
    simulator_world,
)
from nfmp.eval.statistics import machine, seed_statistics
from nfmp.eval.surface import planned_runs as surface_runs
from nfmp.eval.surface import run_surface
from nfmp.methods import METHODS, Method, load_method

MULTI_VALUED_TASK = "pick-place-wall"
"""The task with two right motions per scene: scored by :mod:`nfmp.eval.multi_valued`, in a table of its own."""
SURFACE_TASK = "tilted-box"
"""The task seen by depth cameras (surface scenes): scored by :mod:`nfmp.eval.surface`, in a table of its own."""
METRICS = ("joint_error_deg", "joint_mae_deg", "success_rate", "train_seconds", "train_steps", "predict_seconds")
SETTINGS_FILE = "benchmark.json"


@dataclass(frozen=True)
class BenchmarkConfig:
    """What the generalisation benchmark runs.

    Attributes:
        preset: the benchmark preset this came from (``quick`` or ``default``).
        tasks: simulated tasks (``peg-in-hole``, ``wall-avoidance``; ``pick-place-wall`` runs NFMP (when in
            ``methods``) with the implicit and the explicit motion field and the sampling methods of ``methods`` on
            its own sets, :mod:`nfmp.eval.multi_valued`; ``tilted-box`` the methods
            that take surface scenes on its own sets, :mod:`nfmp.eval.surface`).
        methods: names in :data:`nfmp.methods.METHODS`.
        seeds: every method is fitted with seeds ``0 .. seeds-1``.
        method_preset: the preset of every method (``demo`` or ``paper``).
        nfmp_overrides: ``section.option=value`` assignments applied to NFMP's preset (as ``nfmp train --set``).
        cnmp_steps: training steps of the CNMP baselines (``tp-cnmp``, ``c-cnmp`` and their variants; ``None``: their
            preset's).
        cnmp_overrides: ``option=value`` assignments applied to every CNMP baseline's preset (e.g.
            ``motion_space=recorded``: the joint angles instead of tool poses).
        diffusion_steps: training steps of the diffusion baselines (``diffusion-policy``,
            ``diffusion-policy-3d``; ``None``: their preset's).
        diffusion_overrides: ``option=value`` assignments applied to every diffusion baseline's preset (e.g.
            ``steps=20000``; after :attr:`diffusion_steps`).
        train_grid: G of the training grid (G values per task parameter, ``G**m`` demos).
        test_grids: the test grids.
        random_scenes: off-grid test scenes drawn uniformly inside the bounds with ``random_seed`` (0: none).
        image_size: side of the square scene images in pixels.
    """

    preset: str = "default"
    tasks: tuple[str, ...] = ("peg-in-hole", "wall-avoidance")
    methods: tuple[str, ...] = ("nfmp", "tp-cnmp", "tp-cnmp-encoder", "c-cnmp", "nearest", "tp-interp")
    seeds: int = 3
    method_preset: str = "demo"
    nfmp_overrides: tuple[str, ...] = ()
    cnmp_steps: int | None = None
    cnmp_overrides: tuple[str, ...] = ()
    diffusion_steps: int | None = None
    diffusion_overrides: tuple[str, ...] = ()
    train_grid: int = 3
    test_grids: tuple[int, ...] = (4, 5)
    random_scenes: int = 20
    random_seed: int = 1
    image_size: int = 128

    def validate(self) -> None:
        """Raise :class:`ConfigError` for unknown tasks, methods or presets and for impossible sizes."""
        for kind, names, known in (("task", self.tasks, TASK_NAMES), ("method", self.methods, tuple(METHODS))):
            unknown = [name for name in names if name not in known]
            if unknown or not names:
                raise ConfigError(f"unknown or no {kind}(s) {unknown}; choose from {', '.join(known)}")
        if self.seeds < 1:
            raise ConfigError(f"seeds must be >= 1, got {self.seeds}")
        if not self.test_grids and self.random_scenes < 1:
            raise ConfigError("give at least one test grid or some random scenes")
        for option in ("cnmp_steps", "diffusion_steps"):
            if getattr(self, option) is not None and getattr(self, option) < 1:
                raise ConfigError(f"{option} must be >= 1, got {getattr(self, option)}")
        # a family's options are checked even when none of its methods runs now: a folder keeps them for later runs
        for family, overrides in (("nfmp", self.nfmp_overrides), ("tp-cnmp", self.cnmp_overrides), ("diffusion-policy", self.diffusion_overrides)):
            if overrides:
                self.method(family)
        for name in self.methods:
            self.method(name)

    def settings(self) -> dict:
        """The options that decide the datasets and the runs (everything but which tasks, methods and seeds)."""
        settings = {k: v for k, v in dataclasses.asdict(self).items() if k not in ("preset", "tasks", "methods", "seeds")}
        if not settings["diffusion_overrides"]:
            del settings["diffusion_overrides"]  # benchmark folders made before the option stay reusable
        return settings

    def datasets(self) -> dict[str, dict]:
        """Set name -> options of :func:`nfmp.sim.generate.generate`; the first is the training grid."""
        plan: dict[str, dict] = {f"train_{self.train_grid}": {"grid": self.train_grid}}
        plan.update({f"test_{grid}": {"grid": grid} for grid in self.test_grids})
        if self.random_scenes:
            plan[f"random_{self.random_scenes}"] = {"grid": None, "random": self.random_scenes, "seed": self.random_seed}
        return plan

    def overrides(self, family: str) -> list[str]:
        """The ``option=value`` assignments this benchmark makes to the preset of a method of ``family``
        (:attr:`nfmp.methods.Method.family`): :attr:`nfmp_overrides` to NFMP's, ``steps`` = :attr:`cnmp_steps`
        and :attr:`cnmp_overrides` to a CNMP baseline's, ``steps`` = :attr:`diffusion_steps` and
        :attr:`diffusion_overrides` to a diffusion baseline's, none to a reference method's."""
        if family == "nfmp":
            return list(self.nfmp_overrides)
        if family == "cnmp":
            return ([f"steps={self.cnmp_steps}"] if self.cnmp_steps is not None else []) + list(self.cnmp_overrides)
        if family == "diffusion":
            return ([f"steps={self.diffusion_steps}"] if self.diffusion_steps is not None else []) + list(self.diffusion_overrides)
        return []

    def method(self, name: str) -> Method:
        """A fresh, unfitted method ``name`` (one of :data:`nfmp.methods.METHODS`) with the benchmark's preset and
        budgets."""
        return build_method(name, self.method_preset, self.overrides(METHODS[name].family if name in METHODS else ""))


BENCHMARK_PRESETS = {
    "default": BenchmarkConfig(),
    "quick": BenchmarkConfig(
        preset="quick",
        tasks=("peg-in-hole",),
        seeds=1,
        cnmp_steps=1000,
        diffusion_steps=2000,
        test_grids=(4,),
        random_scenes=5,
    ),
}
"""``default``: both tasks, 3 seeds, the methods' ``demo`` budgets, training grid 3, test grids 4 and 5 and 20
random scenes. ``quick``: peg-in-hole, 1 seed, NFMP's ``demo`` budget (1500 steps), CNMP 1000 steps, diffusion
2000 steps (when asked for with ``methods``), test grid 4 and 5 random scenes (about 5 minutes on 2 shared CPU
cores, one thread, without the diffusion baseline)."""


def run_benchmark(out: str | os.PathLike, config: BenchmarkConfig, device: str = "cpu", progress: bool = True, backend: Backend = Backend()) -> dict:
    """Run (or continue) the benchmark in ``out``; write ``results.json``, ``table.md`` and ``figures/``.

    The ``backend`` (this process, local worker processes or Ray tasks: :mod:`nfmp.eval.backends`) fits and scores
    the runs of the generalisation tasks (one per task, method and seed) and fits those of the multi-valued and
    surface tasks, costliest first, before the results are gathered here (the multi-valued and surface runs are
    scored in this process). Returns the content of ``results.json``.
    """
    started = time.perf_counter()
    config.validate()
    backend.validate()
    for name in config.methods:
        config.method(name).check_device(device)
    out = Path(out)
    claim_folder(out, SETTINGS_FILE, config.settings(), "benchmark")
    all_datasets = {task: _datasets(out / "data" / task, task, config, progress) for task in config.tasks if task not in (MULTI_VALUED_TASK, SURFACE_TASK)}
    bars = progress and backend.in_process
    samplers = {name: config.method(name) for name in config.methods if METHODS[name].samples_modes}
    base = config.method("nfmp") if "nfmp" in config.methods else None
    planned = (multi_valued_runs(out, base, config.seeds, config.image_size, progress, samplers) if MULTI_VALUED_TASK in config.tasks else []) + (
        surface_runs(out, config, progress) if SURFACE_TASK in config.tasks else []
    )
    ranked = _units(out, config, device, bars, progress, all_datasets) + [
        (run.cost(), Unit(fit_unit, (run.fresh, run.seed, device, bars), {"train": run.train_dir}, run.run_dir, run.label)) for run in planned
    ]
    run_units([unit for _, unit in sorted(ranked, key=lambda item: item[0])], backend, progress)
    results: dict = {}
    sets: dict = {}
    for task, datasets in all_datasets.items():
        sets[task] = {
            name: {"kind": "reconstruction" if i == 0 else "generalisation", "scenes": len(d), "label": set_label(name, d)}
            for i, (name, d) in enumerate(datasets.items())
        }
        methods = methods_for(config, datasets)
        results[task] = {name: {} for name in methods}
        world = simulator_world(task)
        try:
            for name in methods:
                for seed in _seeds(name, config):
                    method, scores = _run(_run_dir(out, task, name, seed), config, task, name, seed, datasets, world, device, progress, bars=progress)
                    for set_name, score in scores.items():
                        results[task][name].setdefault(set_name, {})[f"seed_{seed}"] = {
                            **score,
                            "train_seconds": method.training["seconds"],
                            "train_steps": method.training["steps"],
                        }
        finally:
            world.close()
        renderer = next((name for name in methods if METHODS[name].renders_scenes), None)
        if renderer is not None:
            scene_figures(out / "figures", task, load_method(_run_dir(out, task, renderer, 0)), datasets)
    multi_valued = None
    if MULTI_VALUED_TASK in config.tasks:
        multi_valued = run_multi_valued(out, base, config.seeds, config.image_size, machine(device), device, progress, samplers)
    surface = None
    if SURFACE_TASK in config.tasks:
        surface = run_surface(out, config, machine(device), device, progress)
    report = {
        "benchmark": "generalisation",
        "config": dataclasses.asdict(config),
        "budgets": {name: dataclasses.asdict(config.method(name).config) for name in config.methods},
        "machine": machine(device),
        "backend": backend.to_dict(),
        "wall_seconds": time.perf_counter() - started,
        "sets": sets,
        "results": results,
        "summary": summarise(results),
        "multi_valued": multi_valued,
        "surface": surface,
    }
    (out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
    tables = ([format_table(report)] if results else []) + [extra["table"] for extra in (multi_valued, surface) if extra]
    (out / "table.md").write_text("\n\n".join(tables) + "\n")
    if results:
        error_bars(report, out / "figures" / "joint_error.png")
    return report


def _datasets(folder: Path, task: str, config: BenchmarkConfig, progress: bool) -> dict[str, DemonstrationSet]:
    """Every set of ``task`` (the training grid first), loaded from or generated into ``folder`` (``out/data/<task>``)."""
    return {name: generated_dataset(folder / name, task, options, config.image_size, progress) for name, options in config.datasets().items()}


def methods_for(config: BenchmarkConfig, datasets: dict[str, DemonstrationSet]) -> list[str]:
    """The benchmark's methods that read the scenes of a task's ``datasets`` (:meth:`nfmp.methods.Method.accepts`)."""
    modality = next(iter(datasets.values())).scene_modality
    return [name for name in config.methods if METHODS[name].accepts(modality)]


def _run_dir(out: Path, task: str, name: str, seed: int) -> Path:
    """The run folder of ``name`` fitted on ``task`` with ``seed``."""
    return out / "runs" / task / name / f"seed_{seed}"


def _run(
    run_dir: Path,
    config: BenchmarkConfig,
    task: str,
    name: str,
    seed: int,
    datasets: dict[str, DemonstrationSet],
    world,
    device: str,
    progress: bool,
    bars: bool,
) -> tuple[Method, dict[str, dict]]:
    """Fit (or reuse) method ``name`` with ``seed`` on the training grid in ``run_dir`` and score it on every set;
    ``progress`` prints the scores of a newly scored run, ``bars`` shows the training progress bar."""
    already_scored = (run_dir / EVALUATION_FILE).exists()
    method = fit_or_reuse(config.method(name), next(iter(datasets.values())), run_dir, seed, device, bars)
    scores = score_sets(method, datasets, task, world, run_dir)
    if progress and not already_scored:
        print(f"{task} {name} seed {seed}: " + ", ".join(f"{s} {v['joint_error_deg']:.2f} deg {100 * v['success_rate']:.0f} %" for s, v in scores.items()), flush=True)
    return method, scores


def _seeds(name: str, config: BenchmarkConfig) -> range:
    """The seeds ``name`` is fitted with: all of them, or only 0 for a method whose fit ignores the seed."""
    return range(1 if METHODS[name].deterministic else config.seeds)


def _units(
    out: Path, config: BenchmarkConfig, device: str, bars: bool, progress: bool, all_datasets: dict[str, dict[str, DemonstrationSet]]
) -> list[tuple[tuple[int, int], Unit]]:
    """Every (task, method, seed) whose run is not fitted and scored yet, as a :class:`Unit` of :func:`_worker_run`
    (``bars``: training progress bars; ``progress``: print the scores), with its cost (as
    :meth:`nfmp.eval.runner.PlannedRun.cost`: :attr:`nfmp.methods.Method.cost_rank`, then more training demos),
    by which the costliest runs are started first so that parallel workers finish close together.
    """
    return [
        (
            (METHODS[name].cost_rank, -len(next(iter(datasets.values())))),
            Unit(_worker_run, (config, task, name, seed, device, bars, progress), {"data": out / "data" / task}, _run_dir(out, task, name, seed), f"{task} {name} seed {seed}"),
        )
        for task, datasets in all_datasets.items()
        for name in methods_for(config, datasets)
        for seed in _seeds(name, config)
        if not is_scored(_run_dir(out, task, name, seed), datasets)
    ]


def _worker_run(inputs: dict[str, Path], run_dir: Path, config: BenchmarkConfig, task: str, name: str, seed: int, device: str, bars: bool, progress: bool) -> None:
    """One unit of :func:`_units` (with its own simulator world): fit and score in ``run_dir`` on the datasets of
    ``task`` in ``inputs["data"]``; ``bars`` shows the training progress bar, ``progress`` prints the scores."""
    datasets = _datasets(inputs["data"], task, config, progress=False)
    world = simulator_world(task)
    try:
        _run(run_dir, config, task, name, seed, datasets, world, device, progress=progress, bars=bars)
    finally:
        world.close()


def summarise(results: dict) -> dict:
    """Mean, std (sample, ddof 1; 0 for one seed) and seed count of every metric: task -> method -> set -> metric."""
    return {task: seed_statistics(methods, METRICS) for task, methods in results.items()}

