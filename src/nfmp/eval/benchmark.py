"""The generalisation benchmark: the paper's Table II on the simulated tasks, for NFMP and every baseline.

For every task: generate (or reuse) a training grid and the test sets, fit every method with every seed, predict
the trajectory of every scene of the training grid (**reconstruction**: the demos the method was fitted on) and of
every test set (**generalisation**: unseen scenes), score the joint error and the joint MAE
(:mod:`nfmp.eval.metrics`, degrees), replay every prediction in simulation (:func:`nfmp.sim.execute.execute_trajectories`)
and write the table, the results and the figures. The output folder::

    benchmark.json                   the settings that decide the data and the runs (another benchmark's are refused)
    data/<task>/<set>/               nfmp datasets: train_G (training grid), test_G (test grids), random_N (off-grid)
    runs/<task>/<method>/seed_<s>/   run folders (model.safetensors, run.json) with evaluation.json (scores per set)
    results.json                     per task, method, set and seed: joint_error_deg, joint_mae_deg, success_rate,
                                     train_seconds, train_steps, predict_seconds; mean and std over seeds in "summary"
    table.md                         Table II (joint error), success rates and joint MAE, with a caption
    figures/                         <task>_scenes.png (Figure 6 analogue), <task>_trajectories.png, joint_error.png

Datasets, finished runs and scored sets are reused, so an interrupted benchmark continues where it stopped, and
more seeds, methods or tasks can be added to a finished one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from nfmp.config import Config, with_overrides
from nfmp.data import DemonstrationSet, load_dataset
from nfmp.device import precision_context, resolve_device
from nfmp.errors import ConfigError
from nfmp.eval.backends import Backend, Unit, run_units
from nfmp.eval.figures import bordered, image_grid, plot_trajectories, save_png
from nfmp.eval.metrics import joint_error, joint_mae, nearest_trajectories, unit_factor
from nfmp.methods import METHODS, CNMPConfig, Method, NFMPMethod, load_method
from nfmp.predict import render_scenes
from nfmp.runs import MODEL_FILE
from nfmp.train import resolved_config

TASK_NAMES = ("peg-in-hole", "wall-avoidance", "pick-place-wall", "tilted-box")
MULTI_VALUED_TASK = "pick-place-wall"
"""The task with two right motions per scene: scored by :mod:`nfmp.eval.multi_valued`, in a table of its own."""
SURFACE_TASK = "tilted-box"
"""The task seen by depth cameras (surface scenes): scored by :mod:`nfmp.eval.surface`, in a table of its own."""
METRICS = ("joint_error_deg", "joint_mae_deg", "success_rate", "train_seconds", "train_steps", "predict_seconds")
SETTINGS_FILE = "benchmark.json"
EVALUATION_FILE = "evaluation.json"
FIGURE_SCENES = 6
"""Scenes per set shown in the reconstruction figure."""
TRAJECTORY_SCENES = 3
"""Unseen scenes shown in the trajectory figure."""
_LABELS = {
    "nfmp": "NFMP",
    "tp-cnmp": "TP-CNMP",
    "tp-cnmp-encoder": "TP-CNMP, encoder-only (NFMP paper)",
    "c-cnmp": "C-CNMP",     "nearest": "nearest demo",
    "tp-interp": "TP-interp (oracle)",
}


@dataclass(frozen=True)
class BenchmarkConfig:
    """What the generalisation benchmark runs.

    Attributes:
        preset: the benchmark preset this came from (``quick`` or ``default``).
        tasks: simulated tasks (``peg-in-hole``, ``wall-avoidance``; ``pick-place-wall`` runs NFMP with the implicit
            and the explicit motion field on its own sets, :mod:`nfmp.eval.multi_valued`; ``tilted-box`` the methods
            that take surface scenes on its own sets, :mod:`nfmp.eval.surface`).
        methods: names in :data:`nfmp.methods.METHODS`.
        seeds: every method is fitted with seeds ``0 .. seeds-1``.
        method_preset: the preset of every method (``demo`` or ``paper``).
        nfmp_overrides: ``section.option=value`` assignments applied to NFMP's preset (as ``nfmp train --set``).
        cnmp_steps: training steps of ``tp-cnmp`` and ``c-cnmp`` (``None``: their preset's).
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
        if self.cnmp_steps is not None and self.cnmp_steps < 1:
            raise ConfigError(f"cnmp_steps must be >= 1, got {self.cnmp_steps}")
        for name in self.methods:
            build_method(name, self)

    def settings(self) -> dict:
        """The options that decide the datasets and the runs (everything but which tasks, methods and seeds)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in ("preset", "tasks", "methods", "seeds")}

    def datasets(self) -> dict[str, dict]:
        """Set name -> options of :func:`nfmp.sim.generate.generate`; the first is the training grid."""
        plan: dict[str, dict] = {f"train_{self.train_grid}": {"grid": self.train_grid}}
        plan.update({f"test_{grid}": {"grid": grid} for grid in self.test_grids})
        if self.random_scenes:
            plan[f"random_{self.random_scenes}"] = {"grid": None, "random": self.random_scenes, "seed": self.random_seed}
        return plan


BENCHMARK_PRESETS = {
    "default": BenchmarkConfig(),
    "quick": BenchmarkConfig(
        preset="quick",
        tasks=("peg-in-hole",),
        seeds=1,
        cnmp_steps=1000,
        test_grids=(4,),
        random_scenes=5,
    ),
}
"""``default``: both tasks, 3 seeds, the methods' ``demo`` budgets, training grid 3, test grids 4 and 5 and 20
random scenes. ``quick``: peg-in-hole, 1 seed, NFMP's ``demo`` budget (1500 steps), CNMP 1000 steps, test grid 4
and 5 random scenes (about 5 minutes on 2 shared CPU cores, one thread)."""


def build_method(name: str, config: BenchmarkConfig) -> Method:
    """A fresh, unfitted method ``name`` with the benchmark's preset and budgets."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}")
    method = METHODS[name].from_preset(config.method_preset)
    if isinstance(method, NFMPMethod):
        return NFMPMethod(with_overrides(method.config, list(config.nfmp_overrides)))
    if isinstance(method.config, CNMPConfig) and config.cnmp_steps is not None:
        return type(method)(dataclasses.replace(method.config, steps=config.cnmp_steps))
    return method


def run_benchmark(out: str | os.PathLike, config: BenchmarkConfig, device: str = "cpu", progress: bool = True, backend: Backend = Backend()) -> dict:
    """Run (or continue) the benchmark in ``out``; write ``results.json``, ``table.md`` and ``figures/``.

    The ``backend`` (this process, local worker processes or Ray tasks: :mod:`nfmp.eval.backends`) fits and scores
    the runs of the generalisation tasks (one per task, method and seed) before the results are gathered here; the
    multi-valued and surface tasks run in this process. Returns the content of ``results.json``.
    """
    started = time.perf_counter()
    config.validate()
    backend.validate()
    _check_precision(config, device)
    out = Path(out)
    claim_folder(out, SETTINGS_FILE, config.settings(), "benchmark")
    all_datasets = {task: _datasets(out / "data" / task, task, config, progress) for task in config.tasks if task not in (MULTI_VALUED_TASK, SURFACE_TASK)}
    run_units(_units(out, config, device, progress and backend.in_process, progress, all_datasets), backend, progress)
    results: dict = {}
    sets: dict = {}
    for task, datasets in all_datasets.items():
        sets[task] = {
            name: {"kind": "reconstruction" if i == 0 else "generalisation", "scenes": len(d), "label": _set_label(name, d)}
            for i, (name, d) in enumerate(datasets.items())
        }
        results[task] = {name: {} for name in config.methods}
        world = _world(task)
        try:
            for name in config.methods:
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
        if "nfmp" in config.methods:
            _scene_figures(out / "figures", task, load_method(out / "runs" / task / "nfmp" / "seed_0"), datasets)
    multi_valued = None
    if MULTI_VALUED_TASK in config.tasks:
        from nfmp.eval.multi_valued import run_multi_valued

        multi_valued = run_multi_valued(out, build_method("nfmp", config), config.seeds, config.image_size, machine(device), device, progress)
    surface = None
    if SURFACE_TASK in config.tasks:
        from nfmp.eval.surface import run_surface

        surface = run_surface(out, config, machine(device), device, progress)
    report = {
        "benchmark": "generalisation",
        "config": dataclasses.asdict(config),
        "budgets": {name: dataclasses.asdict(build_method(name, config).config) for name in config.methods},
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


def _dataset(folder: Path, task: str, options: dict, image_size: int, progress: bool) -> DemonstrationSet:
    """The dataset in ``folder`` when one is there (it must match ``options``), otherwise generate it."""
    if (folder / "manifest.json").exists():
        dataset = load_dataset(folder)
        wanted = {**options, "image_size": image_size}
        found = {key: dataset.metadata.get(key) for key in wanted}
        if dataset.task != task or found != wanted:
            raise ConfigError(f"{folder} holds {dataset.task} {found}, not {task} {wanted}; remove it or choose another --out")
        return dataset
    from nfmp.sim.generate import generate

    return generate(task, folder, image_size=image_size, progress=progress, **options)


def _check_precision(config: BenchmarkConfig, device: str) -> None:
    """Refuse NFMP overrides asking for a precision this machine's ``device`` lacks before anything is generated
    or trained (:func:`nfmp.device.precision_context`)."""
    if "nfmp" in config.methods:
        nfmp = build_method("nfmp", config).config
        for section in ("train", "tto"):
            precision_context(resolve_device(device), getattr(nfmp, section).precision, f"{section}.precision")


def _world(task: str):
    """One simulator world for all replays of ``task``."""
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    return World(get_task(task).robot_config())


def _datasets(folder: Path, task: str, config: BenchmarkConfig, progress: bool) -> dict[str, DemonstrationSet]:
    """Every set of ``task`` (the training grid first), loaded from or generated into ``folder`` (``out/data/<task>``)."""
    return {name: _dataset(folder / name, task, options, config.image_size, progress) for name, options in config.datasets().items()}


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
    method = _fitted(build_method(name, config), next(iter(datasets.values())), run_dir, seed, device, bars)
    scores = _scored(method, datasets, task, world, run_dir)
    if progress and not already_scored:
        print(f"{task} {name} seed {seed}: " + ", ".join(f"{s} {v['joint_error_deg']:.2f} deg {100 * v['success_rate']:.0f} %" for s, v in scores.items()), flush=True)
    return method, scores


def _seeds(name: str, config: BenchmarkConfig) -> range:
    """The seeds ``name`` is fitted with: all of them, or only 0 for a method whose fit ignores the seed."""
    return range(1 if METHODS[name].deterministic else config.seeds)


def _units(out: Path, config: BenchmarkConfig, device: str, bars: bool, progress: bool, all_datasets: dict[str, dict[str, DemonstrationSet]]) -> list[Unit]:
    """Every (task, method, seed) whose run is not fitted and scored yet, as a :class:`Unit` of :func:`_worker_run`
    (``bars``: training progress bars; ``progress``: print the scores).

    The costliest runs (NFMP, then C-CNMP, on the task with the most training demos) come first so the workers
    finish close together.
    """
    cost = {"nfmp": 0, "c-cnmp": 1, "tp-cnmp": 2, "tp-cnmp-encoder": 2}
    keys = [(task, name, seed) for task in all_datasets for name in config.methods for seed in _seeds(name, config)]
    keys.sort(key=lambda key: (cost.get(key[1], 3), -len(next(iter(all_datasets[key[0]].values())))))
    return [
        Unit(_worker_run, (config, task, name, seed, device, bars, progress), {"data": out / "data" / task}, _run_dir(out, task, name, seed), f"{task} {name} seed {seed}")
        for task, name, seed in keys
        if not is_scored(_run_dir(out, task, name, seed), all_datasets[task])
    ]


def _worker_run(inputs: dict[str, Path], run_dir: Path, config: BenchmarkConfig, task: str, name: str, seed: int, device: str, bars: bool, progress: bool) -> None:
    """One unit of :func:`_units` (with its own simulator world): fit and score in ``run_dir`` on the datasets of
    ``task`` in ``inputs["data"]``; ``bars`` shows the training progress bar, ``progress`` prints the scores."""
    datasets = _datasets(inputs["data"], task, config, progress=False)
    world = _world(task)
    try:
        _run(run_dir, config, task, name, seed, datasets, world, device, progress=progress, bars=bars)
    finally:
        world.close()


def _fitted(fresh: Method, train_set: DemonstrationSet, run_dir: Path, seed: int, device: str, progress: bool) -> Method:
    """The finished run in ``run_dir``, or a fit of the unfitted ``fresh`` there (a run interrupted before it
    finished is started over).

    A finished run made with another config than ``fresh``'s (a preset changed since) is refused rather than reused.
    """
    if (run_dir / MODEL_FILE).exists():
        method = load_method(run_dir)
        if _config_key(method, train_set) != _config_key(fresh, train_set):
            raise ConfigError(f"{run_dir} was fitted with another {fresh.name} config than this benchmark's; remove it or choose another --out")
        return method
    if run_dir.exists():
        print(f"{run_dir}: unfinished run, starting it again")
        shutil.rmtree(run_dir)
    method = fresh
    method.fit(train_set, run_dir, seed=seed, device=device, show_progress=progress)
    return method


def _config_key(method: Method, train_set: DemonstrationSet) -> dict:
    """The method's config as plain data, NFMP's resolved for the training set, without its training seed (the
    benchmark sets it per run) and with the demos a step actually trains (0 and anything above the training set's
    size both mean all of them)."""
    config = resolved_config(method.config, train_set) if isinstance(method.config, Config) else method.config
    key = json.loads(json.dumps(dataclasses.asdict(config)))
    key.get("train", {}).pop("seed", None)
    if isinstance(config, Config):
        key["train"]["demos_per_step"] = min(config.train.demos_per_step or len(train_set), len(train_set))
    return key


def is_scored(run_dir: Path, datasets: dict[str, DemonstrationSet]) -> bool:
    """Whether ``run_dir`` holds a finished run scored on every set of ``datasets``."""
    path = run_dir / EVALUATION_FILE
    return (run_dir / MODEL_FILE).exists() and path.exists() and set(datasets) <= set(json.loads(path.read_text()))


def _scored(method: Method, datasets: dict[str, DemonstrationSet], task: str | None, world, run_dir: Path) -> dict[str, dict]:
    """:func:`score` on every set, reusing (and extending) ``run_dir/evaluation.json``."""
    path = run_dir / EVALUATION_FILE
    done = json.loads(path.read_text()) if path.exists() else {}
    for name, dataset in datasets.items():
        if name not in done:
            done[name] = score(method, dataset, task, world)
            path.write_text(json.dumps(done, indent=2) + "\n")
    return {name: done[name] for name in datasets}


def score(method: Method, dataset: DemonstrationSet, task: str | None, world=None) -> dict:
    """Predict every scene of ``dataset`` at the training resolution, score it against the expert and replay it in
    the simulated ``task`` (``None``: no replay).

    Returns ``joint_error_deg`` and ``joint_mae_deg`` (means over scenes, and joints for the MAE; against the nearest
    demonstrated trajectory of a scene that has several; degrees for angles, the dataset's units otherwise),
    ``success_rate`` (fraction of scenes the replayed prediction solves; only with a ``task``) and
    ``predict_seconds`` (the whole set, TTO included).
    """
    steps = method.dataset["trajectory_steps"]
    started = time.perf_counter()
    predicted = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), steps)  # (S, T, n)
    seconds = time.perf_counter() - started
    expected = nearest_trajectories(predicted, dataset.trajectory_groups(steps))
    factor, _ = unit_factor(dataset.units)
    scores = {"joint_error_deg": float(joint_error(predicted, expected).mean() * factor), "joint_mae_deg": float(joint_mae(predicted, expected).mean() * factor)}
    if task is not None:
        from nfmp.sim.execute import execute_trajectories

        scores["success_rate"] = execute_trajectories(task, dataset, predicted, world=world).success_rate
    return {**scores, "predict_seconds": seconds}


def summarise(results: dict) -> dict:
    """Mean, std (sample, ddof 1; 0 for one seed) and seed count of every metric: task -> method -> set -> metric."""
    return {task: seed_statistics(methods, METRICS) for task, methods in results.items()}


def seed_statistics(results: dict, metrics: tuple[str, ...]) -> dict:
    """``method -> set -> seed -> scores`` to ``method -> set -> metric -> {mean, std, n}`` over the seeds (sample
    std, ddof 1; 0 for one seed)."""
    return {name: {set_name: metric_statistics(seeds, metrics) for set_name, seeds in sets.items()} for name, sets in results.items()}


def metric_statistics(seeds: dict, metrics: tuple[str, ...]) -> dict:
    """``seed -> scores`` to ``metric -> {mean, std, n}`` over the seeds (sample std, ddof 1; 0 for one seed)."""
    summary = {}
    for metric in metrics:
        values = np.array([seed[metric] for seed in seeds.values()])
        std = float(values.std(ddof=1)) if len(values) > 1 else 0.0
        summary[metric] = {"mean": float(values.mean()), "std": std, "n": len(values)}
    return summary


def mean_std(entry: dict, scale: float, digits: int) -> str:
    """``mean ± std`` of a :func:`seed_statistics` entry times ``scale``, just the mean for one seed."""
    text = f"{scale * entry['mean']:.{digits}f}"
    return text + (f" ± {scale * entry['std']:.{digits}f}" if entry["n"] > 1 else "")


def machine(device: str) -> str:
    """The CPU (and GPU when used), core count and torch version, in words."""
    cpu = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        models = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")]
        cpu = models[0] if models else cpu
    words = f"{cpu}, {os.cpu_count()} logical CPUs, torch {torch.__version__} with {torch.get_num_threads()} thread(s)"
    if device == "cuda":
        words += f", GPU {torch.cuda.get_device_name()}"
    return words


def _set_label(name: str, dataset: DemonstrationSet) -> str:
    """``train 3×3 (reconstruction)``, ``test 4×4×4``, ``random 20``."""
    kind, _, size = name.partition("_")
    if kind == "random":
        return f"random {size}"
    grid = "×".join([size] * len(dataset.task_parameter_bounds))
    return f"train {grid} (reconstruction)" if kind == "train" else f"test {grid}"


def format_table(report: dict) -> str:
    """Markdown: Table II (joint error), the success rates and the joint MAE, mean ± std over seeds, and a caption."""
    columns = [(task, name) for task, sets in report["sets"].items() for name in sets]
    methods = report["config"]["methods"]
    seeds = report["config"]["seeds"]

    def cell(task: str, method: str, set_name: str, metric: str, scale: float, digits: int) -> str:
        return mean_std(report["summary"][task][method][set_name][metric], scale, digits)

    header = "| method | " + " | ".join(f"{task} {report['sets'][task][name]['label']}" for task, name in columns) + " |"
    rule = "|---|" + "---|" * len(columns)
    blocks = []
    for title, metric, scale, digits in (
        ("Joint error (deg), lower is better", "joint_error_deg", 1.0, 2),
        ("Simulated success rate (%)", "success_rate", 100.0, 0),
        ("Joint MAE (deg, mean over joints)", "joint_mae_deg", 1.0, 2),
    ):
        rows = [f"| {_LABELS.get(m, m)} | " + " | ".join(cell(t, m, s, metric, scale, digits) for t, s in columns) + " |" for m in methods]
        blocks.append("\n".join([f"**{title}**", "", header, rule, *rows]))
    return "\n\n".join([f"# Generalisation benchmark ({report['config']['preset']} preset): the paper's Table II", *blocks, _caption(report, seeds)])


def _tto_words(tto: dict) -> str:
    """How NFMP's test-time optimisation ran, from its config section as the report stores it."""
    steps = f"{tto['steps']} TTO steps per scene on the field's loss"
    objective = tto.get("objective", "field")  # reports from before the objective existed: field
    if objective == "field":
        return steps
    blend = f"TTO by the blend of the training embeddings' renders (blurred by {tto['blur']} of the image side)"
    return f"{blend} on images, else {steps}" if objective == "auto" else blend


def _caption(report: dict, seeds: int) -> str:
    config = report["config"]
    budgets = []
    for name, budget in report["budgets"].items():
        if name == "nfmp":
            overrides = f", overrides {', '.join(config['nfmp_overrides'])}" if config["nfmp_overrides"] else ""
            budgets.append(
                f"NFMP `{budget['preset']}` preset{overrides}: {budget['train']['steps']} training steps, final weights, "
                + _tto_words(budget["tto"])
            )
        elif "selection" in budget:
            budgets.append(f"{_LABELS.get(name, name)} `{budget['preset']}` preset: " + _cnmp_budget_words(report, name, budget))
        else:
            budgets.append(f"{_LABELS.get(name, name)}: nothing trained")
    per_run = [seed for methods in report["results"].values() for sets in methods.values() for seed in next(iter(sets.values())).values()]
    train_s = sum(seed["train_seconds"] for seed in per_run)
    spread = f"mean ± sample std over seeds 0..{seeds - 1}" if seeds > 1 else "one seed (0)"
    once = [_LABELS.get(name, name) for name in config["methods"] if seeds > 1 and METHODS[name].deterministic]
    if once:
        spread += f"; fitted and scored once, as their fit ignores the seed: {', '.join(once)}"
    return (
        f"Rows: methods; columns: task and test set; {spread}. The training-grid column is the **reconstruction** "
        "error on the demos each method was fitted on, not generalisation; the other columns are unseen scenes "
        f"(test grids, and {config['random_scenes']} random off-grid scenes drawn with seed {config['random_seed']}). "
        "Joint error: per time step the L2 norm over the joints, averaged over 100 steps and the scenes. Success: the "
        "predicted trajectory replayed in PyBullet (docs/benchmark.md). Both TP-CNMP variants and TP-interp see the true task "
        f"parameters, which NFMP never does. Scenes {config['image_size']}×{config['image_size']} px. Budgets: "
        + "; ".join(budgets)
        + f". Machine: {report['machine']}; {report['backend']['words']}. Wall time of this invocation: {report['wall_seconds']:.0f} s "
        f"(training time summed over all runs, earlier invocations included: {train_s:.0f} s)."
    )


def _cnmp_budget_words(report: dict, name: str, budget: dict) -> str:
    """How a CNMP run was trained and selected, in words."""
    conditioning = "conditioning in the encoder and every decoder query" if budget["condition_decoder"] else "conditioning in the encoder only"
    if budget["selection"] == "final":
        decay = f" with cosine decay to {budget['lr'] * budget['final_lr_fraction']:g}" if budget["lr_decay"] == "cosine" else ""
        return f"{budget['steps']} steps at lr {budget['lr']:g}{decay}, final weights, {conditioning}"
    chosen = ", ".join(
        f"{task} {report['summary'][task][name][next(iter(sets))]['train_steps']['mean']:.0f}"
        for task, sets in report["sets"].items()
        if name in report["summary"].get(task, {})
    )
    stop = f", stopped after {budget['patience'] * budget['validate_every']} steps without improvement" if budget["patience"] else ""
    refit = "then trained again on all demos for the best step count" if budget["refit"] else "the best weights kept"
    return (
        f"at most {budget['steps']} steps at lr {budget['lr']:g}, validated every {min(budget['validate_every'], budget['steps'])} "
        f"steps on held-out demo(s){stop}, {refit} (mean steps chosen: {chosen}), {conditioning}"
    )


def error_bars(report: dict, path: Path) -> Path:
    """A bar chart of the mean joint error (std as error bars) per method and set, one panel per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks, methods = list(report["sets"]), report["config"]["methods"]
    figure, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 3.8), squeeze=False)
    width = 0.8 / len(methods)
    for axis, task in zip(axes[0], tasks):
        sets = list(report["sets"][task])
        for k, name in enumerate(methods):
            entries = [report["summary"][task][name][s]["joint_error_deg"] for s in sets]
            axis.bar(np.arange(len(sets)) + (k - (len(methods) - 1) / 2) * width, [e["mean"] for e in entries], width,
                     yerr=[e["std"] for e in entries], capsize=2, label=_LABELS.get(name, name))
        axis.set_xticks(np.arange(len(sets)), [report["sets"][task][s]["label"].replace(" (", "\n(") for s in sets], fontsize=8)
        axis.set_title(task)
        axis.set_ylabel("joint error (deg)")
    axes[0][0].legend(fontsize=7)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _scene_figures(folder: Path, task: str, method: NFMPMethod, datasets: dict[str, DemonstrationSet]) -> None:
    """The paper's Figure 6 analogue and predicted against expert trajectories, from one NFMP run.

    ``<task>_scenes.png``: per set a row of ground-truth scenes and below it NFMP's reconstructions (training-grid
    scenes rendered from their learned embeddings, framed green; unseen scenes from their TTO embeddings, framed
    red). ``<task>_trajectories.png``: the first unseen set's first scenes, predicted (dashed) against expert.
    """
    run = method.run
    train_set = next(iter(datasets.values()))
    shown = {name: _spread(len(d), FIGURE_SCENES) for name, d in datasets.items()}
    train_index = shown[next(iter(datasets))]
    rows = [
        [bordered(image, "seen") for image in train_set.scenes()[train_index]],
        [bordered(image, "seen") for image in render_scenes(run, run.model.embeddings.detach()[train_index])],
    ]
    picked = [(d, shown[name]) for name, d in list(datasets.items())[1:]]
    steps = run.dataset["trajectory_steps"]
    prediction = method.infer([d.demos[i].scene for d, index in picked for i in index], steps)
    renders = iter(render_scenes(run, prediction.tto.embeddings))
    for dataset, index in picked:
        rows.append([bordered(image, "unseen") for image in dataset.scenes()[index]])
        rows.append([bordered(next(renders), "unseen") for _ in index])
    save_png(image_grid(rows), folder / f"{task}_scenes.png")
    first, index = picked[0]
    count = min(TRAJECTORY_SCENES, len(index))
    factor, unit = unit_factor(first.units)
    plot_trajectories(
        folder / f"{task}_trajectories.png",
        prediction.times,
        prediction.trajectories[:count] * factor,
        first.trajectories(steps)[index[:count]] * factor,
        first.joint_names,
        [first.demos[i].name for i in index[:count]],
        unit,
    )


def _spread(count: int, shown: int) -> np.ndarray:
    """Up to ``shown`` indices spread evenly over ``range(count)``."""
    return np.unique(np.linspace(0, count - 1, min(count, shown)).round().astype(int))
