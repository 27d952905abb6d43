"""Hyperparameter sweeps: train NFMP with every combination of option values on a dataset and score each on a test set.

A sweep takes a training dataset, a test dataset, a preset with fixed ``section.option=value`` overrides (as
``nfmp train --set``) and a grid: for each swept option a list of values. Every combination is trained with seeds
``0 .. seeds-1`` and scored on the test set like ``nfmp evaluate`` (:func:`nfmp.eval.runner.score`: joint error
and joint MAE, in degrees for angles; with ``execute``, the simulated success rate of a simulated task). The
output folder::

    sweep.json                     the settings that decide the runs (another sweep's are refused)
    runs/<combination>/seed_<s>/   run folders (nfmp predict / evaluate read them) with evaluation.json
    results.json                   per combination its values, per seed its scores and train seconds, and the
                                   mean and std over seeds; sorted by mean test joint error, best first
    table.md                       the same as a table, with a caption
    best_config.json               the best combination's full config (``nfmp train DATA --config best_config.json``)
    sweep.png                      test joint error against the values of each swept option, one panel per option

Finished runs are reused, so an interrupted sweep continues where it stopped, and more seeds or more values of the
swept options can be added to a finished one. The units (combination, seed) run on a
:class:`nfmp.eval.backends.Backend`: in this process, in local worker processes, or as Ray tasks.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

from nfmp.config import Config, preset, with_overrides
from nfmp.data import DemonstrationSet, load_dataset
from nfmp.errors import ConfigError
from nfmp.eval.backends import Backend, Unit, run_units
from nfmp.eval.runner import (
    EVALUATION_FILE,
    TASK_NAMES,
    claim_folder,
    fit_or_reuse,
    is_scored,
    score_sets,
    simulator_world,
)
from nfmp.eval.statistics import machine, mean_std, metric_statistics
from nfmp.methods import METHODS
from nfmp.metrics import unit_factor
from nfmp.runs import RUN_FILE

SETTINGS_FILE = "sweep.json"
BEST_CONFIG_FILE = "best_config.json"
TEST_SET = "test"
"""The name of the test set in every run's ``evaluation.json``."""
FIXED_BY_SWEEP = ("preset", "train.seed")
"""Options a sweep cannot sweep or fix: the preset is ``--preset`` and the seeds are ``--seeds``."""


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep trains and scores.

    Attributes:
        data: the training dataset folder.
        test: the test dataset folder.
        grid: ``section.option=v1,v2,...`` per swept option (the values of a tuple-valued option separated by
            ``/``, e.g. ``model.motion.noise_scales=0.003,0.01/0.01,0.04``).
        seeds: every combination is trained with seeds ``0 .. seeds-1``.
        preset: NFMP's preset (``demo``, ``paper``, ``official``).
        overrides: fixed ``section.option=value`` assignments applied before the swept ones.
        execute: replay every test prediction in simulation (a simulated task's data and the sim extra).
    """

    data: Path
    test: Path
    grid: tuple[str, ...]
    seeds: int = 3
    preset: str = "demo"
    overrides: tuple[str, ...] = ()
    execute: bool = False


@dataclass(frozen=True)
class Combination:
    """One point of the grid: ``values`` (option -> value as text, in grid order), its folder name ``id`` and the
    full ``config`` it trains."""

    id: str
    values: dict[str, str]
    config: Config


def run_sweep(out: str | os.PathLike, sweep: SweepConfig, device: str = "cpu", progress: bool = True, backend: Backend = Backend()) -> dict:
    """Run (or continue) ``sweep`` in ``out``; write ``results.json``, ``table.md``, ``best_config.json`` and
    ``sweep.png``. Every option and value is checked before anything is trained. Returns ``results.json``'s content."""
    started = time.perf_counter()
    backend.validate()
    if sweep.seeds < 1:
        raise ConfigError(f"seeds must be >= 1, got {sweep.seeds}")
    grid = parse_grid(sweep)
    combinations = expand(grid, sweep)
    train_set, test_set = load_dataset(sweep.data), load_dataset(sweep.test)
    _check_compatible(train_set, test_set, sweep)
    task = test_set.task if sweep.execute else None
    out = Path(out)
    settings = {
        "train_data": _digest(sweep.data),
        "test_data": _digest(sweep.test),
        "preset": sweep.preset,
        "overrides": list(sweep.overrides),
        "swept": list(grid),
        "execute": sweep.execute,
    }
    claim_folder(out, SETTINGS_FILE, settings, "sweep")
    inputs = {"train": Path(sweep.data).resolve(), "test": Path(sweep.test).resolve()}
    pending = [(c, seed) for c in combinations for seed in range(sweep.seeds) if not is_scored(_run_dir(out, c, seed), {TEST_SET: test_set})]
    bars = progress and backend.in_process
    units = [Unit(_sweep_unit, (c.config, seed, task, device, progress, bars), inputs, _run_dir(out, c, seed), f"{c.id} seed {seed}") for c, seed in pending]
    run_units(units, backend, progress)
    rows = sorted((_row(out, c, sweep.seeds) for c in combinations), key=lambda row: row["summary"]["joint_error_deg"]["mean"])
    report = {
        "sweep": "nfmp",
        "settings": {
            **dataclasses.asdict(sweep),
            "data": str(inputs["train"]),
            "test": str(inputs["test"]),
            "grid": grid,
            "combinations": len(combinations),
            "test_scenes": len(test_set),
        },
        "unit": unit_factor(test_set.units)[1],
        "machine": machine(device),
        "backend": backend.to_dict(),
        "wall_seconds": time.perf_counter() - started,
        "best": rows[0]["id"],
        "combinations": rows,
    }
    (out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "table.md").write_text(format_table(report) + "\n")
    best = next(c for c in combinations if c.id == rows[0]["id"])
    (out / BEST_CONFIG_FILE).write_text(json.dumps(best.config.to_dict(), indent=2) + "\n")
    plot_sweep(report, out / "sweep.png")
    return report


def parse_grid(sweep: SweepConfig) -> dict[str, list[str]]:
    """Swept option -> its values, each as the text of the value it parses to (``1e-3`` -> ``0.001``).

    Raises :class:`ConfigError` for a malformed ``--grid``, an unknown option, a value of the wrong type, an option
    swept twice or also fixed by ``overrides``, a value given twice, and the options of :data:`FIXED_BY_SWEEP`.
    """
    if not sweep.grid:
        raise ConfigError("give at least one --grid section.option=v1,v2,...")
    base = _base(sweep)
    fixed = {assignment.partition("=")[0].strip() for assignment in sweep.overrides}
    grid: dict[str, list[str]] = {}
    for text in sweep.grid:
        key, sep, raw = text.partition("=")
        key = key.strip()
        if not sep or not key or not raw.strip():
            raise ConfigError(f"--grid expects section.option=v1,v2,..., got {text!r}")
        if key in FIXED_BY_SWEEP or key in fixed or key in grid:
            why = "is set by --preset / --seeds" if key in FIXED_BY_SWEEP else "is given twice (--grid or --set)"
            raise ConfigError(f"--grid {key}: this option {why}")
        with_overrides(base, [f"{key}={raw.split(',')[0]}"])  # unknown option: named before anything else
        separator = "/" if isinstance(_option(base, key), tuple) else ","
        values = [_text(_option(with_overrides(base, [f"{key}={value.strip()}"]), key)) for value in raw.split(separator)]
        repeated = sorted({v for v in values if values.count(v) > 1})
        if repeated:
            raise ConfigError(f"--grid {key}: the value(s) {', '.join(repeated)} are given twice")
        grid[key] = values
    for key in FIXED_BY_SWEEP:
        if key in fixed:
            raise ConfigError(f"--set {key}: this option is set by --preset / --seeds")
    return grid


def expand(grid: dict[str, list[str]], sweep: SweepConfig) -> list[Combination]:
    """Every combination of the grid's values, in grid order, each with its full (validated) config."""
    base = _base(sweep)
    combinations = []
    for values in itertools.product(*grid.values()):
        chosen = dict(zip(grid, values))
        config = with_overrides(base, [f"{key}={value}" for key, value in chosen.items()])
        combinations.append(Combination(combination_id(chosen), chosen, config))
    return combinations


def combination_id(values: dict[str, str]) -> str:
    """The folder name of a combination: ``option=value`` joined by ``__``, other characters than letters, digits
    and ``._=+-`` replaced by ``_`` (``model.embedding_dim=16__train.lr_networks=0.001``)."""
    return "__".join(re.sub(r"[^A-Za-z0-9._=+-]", "_", f"{key}={value}") for key, value in values.items())


def _base(sweep: SweepConfig) -> Config:
    """The preset with the fixed overrides."""
    return with_overrides(preset(sweep.preset), list(sweep.overrides))


def _option(config: Config, key: str) -> object:
    """The value of the option ``section.option`` of ``config``."""
    node: object = config
    for name in key.split("."):
        node = getattr(node, name)
    return node


def _text(value: object) -> str:
    """A value as ``--set`` takes it: ``true``/``false``, comma-separated tuples, numbers and text as they print."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return ",".join(_text(v) for v in value)
    return str(value)


def _check_compatible(train_set: DemonstrationSet, test_set: DemonstrationSet, sweep: SweepConfig) -> None:
    """Refuse a test set whose scenes or joints differ from the training set's, and ``execute`` where it cannot
    replay."""
    for what in ("scene_modality", "joint_names", "units"):
        if getattr(train_set, what) != getattr(test_set, what):
            raise ConfigError(f"{sweep.test}: its {what} {getattr(test_set, what)} differ from the training set's {getattr(train_set, what)}")
    if sweep.execute:
        if test_set.task not in TASK_NAMES:
            raise ConfigError(f"--execute replays a simulated task ({', '.join(TASK_NAMES)}); {sweep.test} is task {test_set.task!r}")
        try:
            import nfmp.sim.execute  # noqa: F401
        except ImportError as err:
            raise ConfigError(f"--execute needs the sim extra (pip install 'nfmp[sim]'): {err}") from None


def _digest(folder: Path) -> str:
    """SHA-256 of every file's relative path and content under ``folder``: which dataset the runs were made on."""
    digest = hashlib.sha256()
    for path in sorted(Path(folder).rglob("*")):
        if path.is_file():
            digest.update(path.relative_to(folder).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _run_dir(out: Path, combination: Combination, seed: int) -> Path:
    return out / "runs" / combination.id / f"seed_{seed}"


def _sweep_unit(inputs: dict[str, Path], run_dir: Path, config: Config, seed: int, task: str | None, device: str, progress: bool, bars: bool) -> None:
    """One (combination, seed): train ``config`` with ``seed`` on ``inputs["train"]`` into ``run_dir`` (or reuse the
    run there) and score it on ``inputs["test"]`` (replayed in ``task`` unless ``None``); ``progress`` prints the
    score, ``bars`` shows the training progress bar."""
    test_set = load_dataset(inputs["test"])
    method = fit_or_reuse(METHODS["nfmp"](config), load_dataset(inputs["train"]), run_dir, seed, device, bars)
    world = None if task is None else simulator_world(task)
    try:
        scores = score_sets(method, {TEST_SET: test_set}, task, world, run_dir)[TEST_SET]
    finally:
        if world is not None:
            world.close()
    if progress:
        success = f", success {100 * scores['success_rate']:.0f} %" if "success_rate" in scores else ""
        print(f"{run_dir.parent.name} seed {seed}: test joint error {scores['joint_error_deg']:.3f}{success}", flush=True)


def _row(out: Path, combination: Combination, seeds: int) -> dict:
    """A combination's entry of ``results.json``: its values, each seed's scores and train seconds, and the mean and
    std over seeds of every metric."""
    scores = {}
    for seed in range(seeds):
        run_dir = _run_dir(out, combination, seed)
        training = json.loads((run_dir / RUN_FILE).read_text())["training"]
        scores[f"seed_{seed}"] = {**json.loads((run_dir / EVALUATION_FILE).read_text())[TEST_SET], "train_seconds": training["seconds"]}
    metrics = tuple(scores["seed_0"])
    return {"id": combination.id, "values": combination.values, "seeds": scores, "summary": metric_statistics(scores, metrics)}


def format_table(report: dict) -> str:
    """Markdown: one row per combination, best (lowest mean test joint error) first, mean ± std over seeds."""
    settings, unit = report["settings"], report["unit"]
    keys = list(settings["grid"])
    success = "success_rate" in report["combinations"][0]["summary"]
    header = ["rank", *keys, f"test joint error ({unit})", f"joint MAE ({unit})", *(["success (%)"] if success else []), "train s / run"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for rank, row in enumerate(report["combinations"], 1):
        cells = [str(rank), *[row["values"][k] for k in keys]]
        cells += [mean_std(row["summary"]["joint_error_deg"], 1.0, 3), mean_std(row["summary"]["joint_mae_deg"], 1.0, 3)]
        cells += [mean_std(row["summary"]["success_rate"], 100.0, 0)] if success else []
        cells.append(f"{row['summary']['train_seconds']['mean']:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    seeds = settings["seeds"]
    spread = f"mean ± sample std over seeds 0..{seeds - 1}" if seeds > 1 else "one seed (0)"
    overrides = f" with {', '.join(f'`{o}`' for o in settings['overrides'])}" if settings["overrides"] else ""
    caption = (
        f"NFMP `{settings['preset']}` preset{overrides}, trained on {settings['data']} and scored on the "
        f"{settings['test_scenes']} scenes of {settings['test']}; {settings['combinations']} combination(s), {spread}. "
        "Joint error: per time step the L2 norm over the joints, averaged over the steps and the scenes (against the "
        "nearest demonstrated trajectory of a scene that has several); joint MAE: mean absolute error over joints"
        + ("; success: the prediction replayed in simulation" if success else "")
        + f". Best config: {BEST_CONFIG_FILE}. Machine: {report['machine']}; {report['backend']['words']}. "
        f"Wall time of this invocation: {report['wall_seconds']:.0f} s."
    )
    return "\n".join([f"# Sweep of {', '.join(keys)}", "", *lines, "", caption])


def plot_sweep(report: dict, path: Path) -> Path:
    """One panel per swept option: every combination's mean test joint error (std as error bars) at its value,
    and a line through the best combination at each value. Numbers on a numeric axis (logarithmic when they are
    positive and span a factor of 10 or more), anything else evenly spaced."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid, rows = report["settings"]["grid"], report["combinations"]
    figure, axes = plt.subplots(1, len(grid), figsize=(4.5 * len(grid), 3.6), squeeze=False)
    for axis, (key, values) in zip(axes[0], grid.items()):
        numbers = _numbers(values)
        where = dict(zip(values, numbers if numbers is not None else range(len(values))))
        for k, row in enumerate(rows):
            entry = row["summary"]["joint_error_deg"]
            label = "a combination (mean ± std over seeds)" if k == 0 else None
            axis.errorbar(where[row["values"][key]], entry["mean"], yerr=entry["std"], fmt="o", color="0.6", capsize=2, markersize=4, label=label)
        best = [min(r["summary"]["joint_error_deg"]["mean"] for r in rows if r["values"][key] == v) for v in values]
        order = sorted(range(len(values)), key=lambda i: where[values[i]])
        axis.plot([where[values[i]] for i in order], [best[i] for i in order], "-", color="C0", label="best at this value")
        if numbers is None:
            axis.set_xticks(range(len(values)), values)
        elif min(numbers) > 0 and max(numbers) >= 10 * min(numbers):
            axis.set_xscale("log")
        axis.set_xlabel(key)
        axis.set_ylabel(f"test joint error ({report['unit']})")
    axes[0][0].legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _numbers(values: list[str]) -> list[float] | None:
    """The values as finite numbers, or ``None`` when any is not one (text, ``true``/``false``, tuples)."""
    try:
        numbers = [float(v) for v in values]
    except ValueError:
        return None
    return numbers if all(math.isfinite(n) for n in numbers) else None
