"""The robustness benchmark: success on unseen scenes as a real camera sees them (``nfmp benchmark robustness``).

For every task: generate (or reuse) the training grid clean and under the realistic perturbations
(:data:`nfmp.sim.perturb.REALISTIC`), and the unseen test scenes clean, under each perturbation alone at a few
multiples of its realistic level, under all realistic ones together and under twice them; fit every method with
every seed on each training set, predict every test set and replay the predictions in simulation (pick-place-wall,
whose scenes have two right motions: NFMP with the implicit motion field, as the multi-valued benchmark trains it,
scored by its best mode against the nearer demonstration, in the dataset's units). The test sets
are the same scenes throughout (one seed draws the scenes, the perturbations draw from a stream of their own), so
each one differs from the clean set only in what the camera sees. The output folder::

    robustness.json                             the settings that decide the data and the runs
    data/<task>/<set>/                          nfmp datasets: train_clean, train_realistic, test_clean,
                                                test_<perturbation>_x<factor>, test_realistic, test_realistic_x2
    runs/<task>/<training>/<method>/seed_<s>/   run folders with evaluation.json (scores per test set)
    results.json                                per task, training, method, set and seed: success_rate,
                                                joint_error_deg, ...; mean and std over seeds in "summary"
    table.md                                    success per perturbation and level, per method and training
    robustness.png                              success against level per perturbation, per method

Datasets, runs and scored sets are reused, so an interrupted benchmark continues where it stopped. Building,
fitting and scoring are :mod:`nfmp.eval.runner`'s; the table and figure :mod:`nfmp.eval.robustness_report`'s.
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
from nfmp.eval.multi_valued import TASK as MULTI_VALUED_TASK
from nfmp.eval.multi_valued import variant_method
from nfmp.eval.robustness_report import format_table, success_figure
from nfmp.eval.runner import build_method, claim_folder, fit_or_reuse, generated_dataset, score_sets, simulator_world
from nfmp.eval.statistics import machine, seed_statistics
from nfmp.methods import METHODS

TASK_MODALITIES = {"peg-in-hole": "rgb", "wall-avoidance": "rgb", "pick-place-wall": "rgb", "tilted-box": "sdf"}
"""The simulated tasks and the scene modality their cameras see (without importing the simulator)."""
METRICS = ("success_rate", "joint_error_deg", "joint_mae_deg", "predict_seconds")
SETTINGS_FILE = "robustness.json"
TRAININGS = ("clean", "realistic")


@dataclass(frozen=True)
class RobustnessConfig:
    """What the robustness benchmark runs.

    Attributes:
        preset: the preset this came from (``quick`` or ``default``).
        tasks: simulated tasks (:data:`TASK_MODALITIES`).
        methods: names in :data:`nfmp.methods.METHODS` that read the task's scenes (a parameter: a new baseline
            joins by name).
        seeds: every method is fitted with seeds ``0 .. seeds-1`` on every training set.
        method_preset: the preset of every method (``demo`` or ``paper``).
        nfmp_overrides: ``section.option=value`` assignments applied to NFMP's preset (a coping variant).
        cnmp_steps: training steps of the CNMP baselines (``None``: their preset's).
        perturbations: the perturbations scored alone (names of :data:`nfmp.sim.perturb.PERTURBATIONS` that the
            realistic set of a task's modality holds; others are skipped for that task).
        factors: the levels each is scored at, as multiples of its realistic level (``jpeg``: of its loss).
        trainings: ``clean`` (training demos as today) and/or ``realistic`` (the same grid under the realistic
            perturbations).
        train_grid: G of the training grid.
        test_scenes: unseen scenes drawn uniformly inside the bounds with ``test_seed``.
        image_size: side of the square scene images in pixels.
    """

    preset: str = "default"
    tasks: tuple[str, ...] = ("peg-in-hole", "wall-avoidance")
    methods: tuple[str, ...] = ("nfmp", "c-cnmp")
    seeds: int = 3
    method_preset: str = "demo"
    nfmp_overrides: tuple[str, ...] = ()
    cnmp_steps: int | None = None
    perturbations: tuple[str, ...] = ("light", "camera", "noise", "jpeg", "clutter", "depth-noise", "depth-edge")
    factors: tuple[float, ...] = (0.5, 1.0, 2.0)
    trainings: tuple[str, ...] = TRAININGS
    train_grid: int = 3
    test_scenes: int = 20
    test_seed: int = 1
    image_size: int = 128

    def validate(self) -> None:
        """Raise :class:`ConfigError` for unknown tasks, methods, perturbations or trainings and impossible sizes."""
        from nfmp.sim.perturb import PERTURBATIONS

        for kind, names, known in (
            ("task", self.tasks, tuple(TASK_MODALITIES)),
            ("method", self.methods, tuple(METHODS)),
            ("perturbation", self.perturbations, tuple(PERTURBATIONS)),
            ("training", self.trainings, TRAININGS),
        ):
            unknown = [name for name in names if name not in known]
            if unknown or not names:
                raise ConfigError(f"unknown or no {kind}(s) {unknown}; choose from {', '.join(known)}")
        for task in self.tasks:
            refused = [name for name in self.methods if not METHODS[name].accepts(TASK_MODALITIES[task])]
            if refused:
                raise ConfigError(f"{', '.join(refused)} cannot read the {TASK_MODALITIES[task]} scenes of {task}; leave it out of --methods or --tasks")
        if self.seeds < 1 or self.test_scenes < 1:
            raise ConfigError(f"seeds and test scenes must be >= 1, got {self.seeds} and {self.test_scenes}")
        if not self.factors or any(not 0 < f <= 10 for f in self.factors):
            raise ConfigError(f"the factors of the realistic levels must be in (0, 10], got {list(self.factors)}")
        for name in (("nfmp",) if self.nfmp_overrides else ()) + tuple(self.methods):
            self.method(name)

    def settings(self) -> dict:
        """The options that decide the datasets and the runs (not which tasks, methods, seeds or trainings)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in ("preset", "tasks", "methods", "seeds", "trainings")}

    def method(self, name: str):
        """A fresh, unfitted method ``name`` with the benchmark's preset and budgets."""
        family = METHODS[name].family
        overrides = list(self.nfmp_overrides) if family == "nfmp" else ([f"steps={self.cnmp_steps}"] if family == "cnmp" and self.cnmp_steps else [])
        return build_method(name, self.method_preset, overrides)

    def task_method(self, task: str, name: str):
        """:meth:`method` ``name`` as ``task`` trains it: NFMP with the implicit motion field on pick-place-wall, whose
        scenes have two right motions (the explicit field averages them into one that hits the wall)."""
        fresh = self.method(name)
        return variant_method("nfmp-implicit", fresh) if task == MULTI_VALUED_TASK and METHODS[name].family == "nfmp" else fresh

    def test_sets(self, task: str) -> dict:
        """Set name -> :class:`nfmp.sim.perturb.Perturbations` (None: clean) of ``task``'s test sets."""
        from nfmp.sim.perturb import Perturbations

        realistic = Perturbations.parse("realistic", TASK_MODALITIES[task])
        plan: dict = {"test_clean": None}
        for name in self.perturbations:
            if name in realistic.levels():
                alone = Perturbations.of({name: realistic.levels()[name]})
                plan.update({f"test_{name}_x{factor:g}": alone.scaled(factor) for factor in self.factors})
        plan["test_realistic"] = realistic
        plan["test_realistic_x2"] = realistic.scaled(2.0)
        return plan

    def train_sets(self, task: str) -> dict:
        """Training name -> perturbations (None: clean) of ``task``'s training grids."""
        from nfmp.sim.perturb import Perturbations

        return {t: None if t == "clean" else Perturbations.parse("realistic", TASK_MODALITIES[task]) for t in self.trainings}


ROBUSTNESS_PRESETS = {
    "default": RobustnessConfig(),
    "quick": RobustnessConfig(preset="quick", tasks=("peg-in-hole",), seeds=1, cnmp_steps=1000, factors=(1.0,), trainings=("clean",), test_scenes=5),
}
"""``default``: tasks A and B, NFMP and C-CNMP, 3 seeds, each perturbation at 0.5, 1 and 2 times its realistic
level, clean and realistic training demos, 20 unseen scenes. ``quick``: peg-in-hole, 1 seed, CNMP 1000 steps,
the realistic levels only, clean training, 5 unseen scenes."""


def run_robustness(out: str | os.PathLike, config: RobustnessConfig, device: str = "cpu", progress: bool = True) -> dict:
    """Run (or continue) the robustness benchmark in ``out``; write ``results.json``, ``table.md`` and
    ``robustness.png``. Returns the content of ``results.json``."""
    started = time.perf_counter()
    config.validate()
    for name in config.methods:
        config.method(name).check_device(device)
    out = Path(out)
    claim_folder(out, SETTINGS_FILE, config.settings(), "robustness benchmark")
    results: dict = {}
    sets: dict = {}
    units: dict = {}
    for task in config.tasks:
        data = out / "data" / task
        grid = {"grid": config.train_grid}
        tests = {name: _dataset(data / name, task, {"grid": None, "random": config.test_scenes, "seed": config.test_seed}, p, config, progress) for name, p in config.test_sets(task).items()}
        sets[task] = {name: {"scenes": len(d), "perturbations": d.metadata.get("perturbations", {})} for name, d in tests.items()}
        results[task] = {}
        world = simulator_world(task)
        try:
            for training, perturbations in config.train_sets(task).items():
                train_set = _dataset(data / f"train_{training}", task, grid, perturbations, config, progress)
                units[task] = train_set.units
                results[task][training] = {}
                for name in config.methods:
                    fresh = config.task_method(task, name)
                    for seed in range(1 if METHODS[name].deterministic else config.seeds):
                        run_dir = out / "runs" / task / training / name / f"seed_{seed}"
                        method = fit_or_reuse(fresh, train_set, run_dir, seed, device, progress)
                        scores = score_sets(method, tests, task, world, run_dir)
                        for set_name, score in scores.items():
                            results[task][training].setdefault(name, {}).setdefault(set_name, {})[f"seed_{seed}"] = score
                        if progress:
                            print(f"{task} {training} {name} seed {seed}: " + ", ".join(f"{s} {100 * v['success_rate']:.0f} %" for s, v in scores.items()), flush=True)
        finally:
            world.close()
    report = {
        "benchmark": "robustness",
        "config": dataclasses.asdict(config),
        "machine": machine(device),
        "wall_seconds": time.perf_counter() - started,
        "sets": sets,
        "units": units,
        "results": results,
        "summary": {task: {training: seed_statistics(methods, METRICS) for training, methods in by_training.items()} for task, by_training in results.items()},
    }
    (out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "table.md").write_text(format_table(report) + "\n")
    success_figure(report, out / "robustness.png")
    return report


def _dataset(folder: Path, task: str, options: dict, perturbations, config: RobustnessConfig, progress: bool) -> DemonstrationSet:
    """A set of ``task`` in ``folder`` (generated, or reused when it matches ``options`` and ``perturbations``)."""
    if perturbations is not None:
        options = {**options, "perturbations": perturbations}
    return generated_dataset(folder, task, options, config.image_size, progress)
