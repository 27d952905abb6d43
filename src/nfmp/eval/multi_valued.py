"""The multi-valued benchmark: pick and place around a wall (the paper's task C), where every scene has two right
motions, around the near and around the far end of the wall.

For every seed, NFMP is trained on the 3x3 training grid (9 scenes, both demonstrations of each scene) with the
implicit motion field and, as the ablation, with the explicit one (which pulls both demonstrations of a scene to
one trajectory), and so is every sampling method of the benchmark (:attr:`nfmp.methods.Method.samples_modes`:
the diffusion policy), which draws :data:`MODE_SAMPLES` motions per scene and groups them into modes. Each run
predicts the 12 unseen scenes (:meth:`~nfmp.sim.tasks.PickPlaceWall.named_sets`), once
as they are and once with 3 distractor objects per scene; every mode it returns is replayed in simulation. Scored
per set (:func:`score_modes`): success of the best mode, both modes found (two results, each nearer its own
expert than the other), both found and both succeeding, and the tool position error (per step L2 in mm, mean over
steps, experts and scenes) of each expert's matched mode. The nearest training scene by task parameters, with its
two demonstrations, is the reference. The output folder (inside the generalisation benchmark's)::

    data/pick-place-wall/<set>/                 train_3, test, test_distractors
    runs/pick-place-wall/<variant>/seed_<s>/    nfmp-implicit, nfmp-explicit, sampling methods by name;
                                                evaluation.json per run
    figures/pick-place-wall_modes.png           top view of both extracted modes, several unseen scenes
    figures/pick-place-wall_scenes.png          distractor scenes and their reconstructions from the TTO embedding
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nfmp.data import DemonstrationSet
from nfmp.eval.figures import bordered, image_grid, save_png
from nfmp.eval.runner import PlannedRun, fit_or_reuse, generated_sets, simulator_world
from nfmp.eval.statistics import mean_std, seed_statistics
from nfmp.methods import METHODS, Method, MethodPrediction, load_method
from nfmp.metrics import match_modes
from nfmp.predict import decode_motion
from nfmp.runs import MODEL_FILE

TASK = "pick-place-wall"
SETS = {
    "train_3": {"grid": 3},
    "test": {"grid": None, "named": "test"},
    "test_distractors": {"grid": None, "named": "test", "distractors": 3, "seed": 1},
}
"""Set name -> options of :func:`nfmp.sim.generate.generate`; the first is the training grid."""


@dataclass(frozen=True)
class Variant:
    """A variant of the benchmark's NFMP: what it is, in words after the method's label, and the overrides that
    make it (on top of the benchmark's own NFMP overrides)."""

    words: str
    overrides: tuple[str, ...]


VARIANTS = {
    "nfmp-implicit": Variant("implicit motion", ("model.motion.name=implicit",)),
    "nfmp-explicit": Variant("explicit motion (ablation)", ("model.motion.name=explicit",)),
}
REFERENCE_LABEL = "nearest demo (by task parameters)"
"""The table's name of the reference, ``nearest`` in the report: the demonstrations of the training scene nearest in
task parameters (:func:`nearest_modes`)."""
MODE_SAMPLES = 16
"""Motions a sampling method draws per scene (:attr:`nfmp.methods.Method.samples_modes`) before they are grouped
into modes."""
METRICS = ("success_best", "both_found", "both_succeed", "position_error_mm", "modes", "extraction_seconds", "starts")
FIGURE_SCENES = 4


def variant_method(variant: str, base: Method) -> Method:
    """A fresh method of ``variant`` (:data:`VARIANTS`) on top of the benchmark's NFMP ``base``."""
    return base.with_overrides(VARIANTS[variant].overrides)


def score_modes(
    modes: list[np.ndarray], dataset: DemonstrationSet, world, steps: int, extraction_seconds: float = 0.0, starts: int = 0
) -> dict:
    """Score per scene ``modes[i] (K_i, steps, 3)`` (best first) against the two experts of scene ``i`` of ``dataset``,
    replaying every mode in simulation.

    Returns the set's means: ``success_best``, ``both_found``, ``both_succeed`` (fractions of scenes),
    ``position_error_mm``, ``modes`` (mean count), the given ``extraction_seconds`` (per scene) and ``starts``,
    and ``scenes``: per scene the matched modes, their errors and the replay's reasons.
    """
    from nfmp.sim.execute import execute_trajectories

    flat = [(index, k) for index, group in enumerate(modes) for k in range(len(group))]
    replayed = dataclasses.replace(dataset, demos=[dataset.demos[index] for index, _ in flat])
    report = execute_trajectories(TASK, replayed, np.stack([modes[i][k] for i, k in flat]), world=world)
    success = {pair: result for pair, result in zip(flat, report.scenes)}
    scenes, errors = [], []
    for index, (group, experts) in enumerate(zip(modes, dataset.trajectory_groups(steps))):
        distances, assigned = match_modes(group, experts)
        found = bool((assigned >= 0).all()) and all(
            distances[e, assigned[e]] < distances[1 - e, assigned[e]] for e in range(len(experts))
        )
        matched = [float(distances[e, assigned[e]] if assigned[e] >= 0 else distances[e].min()) for e in range(len(experts))]
        errors.extend(matched)
        scenes.append(
            {
                "name": dataset.demos[index].name,
                "parameters": dataset.demos[index].task_parameters,
                "modes": len(group),
                "assigned": assigned.tolist(),
                "error_mm": [1000 * e for e in matched],
                "both_found": found,
                "both_succeed": found and all(success[(index, int(k))].success for k in assigned),
                "success": [success[(index, k)].success for k in range(len(group))],
                "reasons": [success[(index, k)].reasons for k in range(len(group))],
            }
        )
    return {
        "success_best": float(np.mean([s["success"][0] for s in scenes])),
        "both_found": float(np.mean([s["both_found"] for s in scenes])),
        "both_succeed": float(np.mean([s["both_succeed"] for s in scenes])),
        "position_error_mm": float(1000 * np.mean(errors)),
        "modes": float(np.mean([s["modes"] for s in scenes])),
        "extraction_seconds": float(extraction_seconds),
        "starts": float(starts),
        "scenes": scenes,
    }


def sampled_modes(method: Method, dataset: DemonstrationSet, steps: int) -> tuple[list[np.ndarray], float]:
    """A sampling method's modes of every scene ``[(K_i, steps, 3)]`` (most populated first) from
    :data:`MODE_SAMPLES` draws each, and the prediction time per scene (s)."""
    method.configure_inference([f"samples={MODE_SAMPLES}"])
    started = time.perf_counter()
    prediction = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), steps)
    return [solution.trajectories for solution in prediction.solutions], (time.perf_counter() - started) / len(dataset)


def predicted_modes(method: Method, dataset: DemonstrationSet, steps: int) -> tuple[list[np.ndarray], float, int, MethodPrediction]:
    """An NFMP method's modes of every scene ``[(K_i, steps, 3)]`` (one for an explicit field), the motion decoding
    time per scene (s; the extraction, for an implicit field, timed on the method's run), the number of starting
    trajectories and the prediction."""
    prediction = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), steps)
    started = time.perf_counter()
    decode_motion(method.run.model, prediction.tto.embeddings, steps)
    seconds = (time.perf_counter() - started) / len(dataset)
    motion = method.run.model.motion_field
    starts = len(motion.default_starts(prediction.tto.embeddings[:1], *_candidates(motion, steps))) if motion.name == "implicit" else 0
    return [solution.trajectories for solution in prediction.solutions], seconds, starts, prediction


def _candidates(motion, steps: int):
    import torch

    times = torch.linspace(0.0, 1.0, steps)
    return times, motion.start_candidates(times)


def nearest_modes(train: DemonstrationSet, dataset: DemonstrationSet, steps: int) -> list[np.ndarray]:
    """Per scene of ``dataset``, the demonstrations ``(2, steps, 3)`` of the training scene nearest in task
    parameters (each scaled by its bounds' width)."""
    width = np.array([high - low for low, high in train.task_parameter_bounds.values()])
    seen = train.task_parameter_matrix() / width
    groups = train.trajectory_groups(steps)
    return [groups[int(np.argmin(np.linalg.norm(seen - row / width, axis=1)))] for row in dataset.task_parameter_matrix()]


def format_modes_table(report: dict, label: str) -> str:
    """Markdown: per method and unseen set, best-mode success, both modes found, both succeeding, position error
    (``label``: the display name of the benchmark's NFMP, :attr:`nfmp.methods.Method.label`)."""
    summary, sets = report["summary"], [name for name in SETS if name != "train_3"]
    labels = {variant: f"{label}, {VARIANTS[variant].words}" for variant in VARIANTS} | {"nearest": REFERENCE_LABEL}
    labels |= {name: f"{METHODS[name].label}, {MODE_SAMPLES} samples" for name in summary if name not in labels}
    columns = [
        ("best mode succeeds (%)", "success_best", 100.0, 0),
        ("both modes found (%)", "both_found", 100.0, 0),
        ("both found and succeed (%)", "both_succeed", 100.0, 0),
        ("position error (mm)", "position_error_mm", 1.0, 1),
    ]

    header = "| method | set | " + " | ".join(title for title, *_ in columns) + " |"
    rows = [
        f"| {labels[name]} | {set_name.replace('_', ' ')} | " + " | ".join(mean_std(summary[name][set_name][metric], scale, digits) for _, metric, scale, digits in columns) + " |"
        for name in summary
        for set_name in sets
    ]
    implicit = summary.get("nfmp-implicit", {}).get("test", {})
    timing = (
        f" Extraction of all modes: {implicit['extraction_seconds']['mean']:.2f} s per scene from "
        f"{implicit['starts']['mean']:.0f} starting trajectories." if implicit else ""
    )
    caption = (
        f"{report['datasets']['test']} unseen scenes (2 and 4 wall blocks x 6 container offsets), as they are "
        "and with 3 distractor objects each; NFMP trained on 9 scenes with both demonstrations each. Best mode: the "
        "lowest-cost result (the one trajectory of an explicit field). Both found: two results, each nearer its own "
        "expert (near or far end of the wall) than the other. Position error: per step L2 distance of the tool "
        "position to the matched expert, mean over 100 steps, both experts and the scenes. "
        f"{_sampler_words(report)}{_seed_words(report)}.{timing} Machine: {report['machine']}."
    )
    return "\n".join(["## Multi-valued motion: pick and place around a wall (task C)", "", header, "|---|---|" + "---|" * len(columns), *rows, "", caption])


def _sampler_words(report: dict) -> str:
    samplers = [name for name in report["summary"] if name in METHODS and METHODS[name].samples_modes]
    if not samplers:
        return ""
    return (
        f"{', '.join(METHODS[name].label for name in samplers)}: trained on the same 18 demonstrations, {MODE_SAMPLES} "
        "motions drawn per scene and grouped into modes, best mode the most populated. "
    )


def _seed_words(report: dict) -> str:
    seeds = report["seeds"]
    return f"Mean ± sample std over seeds 0..{seeds - 1} (the nearest demo: one value)" if seeds > 1 else "One seed (0)"


def modes_figure(path: Path, task, dataset: DemonstrationSet, implicit: list[np.ndarray], explicit: list[np.ndarray] | None, steps: int) -> Path:
    """Top view (x along the table away from the robot, y sideways) of the wall, the container, the experts and the
    extracted modes for up to :data:`FIGURE_SCENES` scenes of ``dataset``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    shown = np.unique(np.linspace(0, len(dataset) - 1, min(FIGURE_SCENES, len(dataset))).round().astype(int))
    figure, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.6), squeeze=False)
    groups = dataset.trajectory_groups(steps)
    c = task.config
    for axis, index in zip(axes[0], shown):
        parameters = dataset.demos[index].task_parameters
        length = task.wall_length(parameters)
        axis.add_patch(Rectangle((-c.block_size[1] / 2, c.centre_x - length / 2), c.block_size[1], length, color="0.5"))
        centre = task.container_centre(parameters)
        size = c.container_size
        axis.add_patch(Rectangle((centre[1] - size[1] / 2, centre[0] - size[0] / 2), size[1], size[0], fill=False, color="green", lw=2))
        for expert in groups[index]:
            axis.plot(expert[:, 1], expert[:, 0], color="0.3", lw=4, alpha=0.35)
        for k, mode in enumerate(implicit[index]):
            axis.plot(mode[:, 1], mode[:, 0], lw=1.5, label="implicit" if k == 0 else None, color=("tab:blue", "tab:orange", "tab:purple")[k % 3])
        if explicit is not None:
            axis.plot(explicit[index][0][:, 1], explicit[index][0][:, 0], "r--", lw=1.2, label="explicit")
        axis.set_title(f"{int(parameters['boxes'])} blocks, offset {parameters['offset']:+.3f} m", fontsize=9)
        axis.set_xlabel("y (m)")
        axis.set_aspect("equal")
        axis.set_xlim(-0.5, 0.5)
        axis.set_ylim(0.3, 1.1)
    axes[0][0].set_ylabel("x (m, away from the robot)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def scenes_figure(path: Path, method: Method, dataset: DemonstrationSet, prediction: MethodPrediction) -> Path:
    """Rows: distractor scenes as observed, and as the method reconstructs them (:meth:`nfmp.methods.Method.reconstructions`:
    NFMP's scene field at their TTO embeddings)."""
    shown = np.unique(np.linspace(0, len(dataset) - 1, min(6, len(dataset))).round().astype(int))
    renders = method.reconstructions(prediction)
    rows = [[bordered(dataset.scenes()[i], "unseen") for i in shown], [bordered(renders[i], "unseen") for i in shown]]
    return save_png(image_grid(rows), path, scale=2)


def _figures(out: Path, task, unseen: dict[str, DemonstrationSet], steps: int) -> None:
    """The modes and scenes figures from seed 0's runs (predicted again: the scores keep no trajectories)."""
    runs = {variant: load_method(out / "runs" / TASK / variant / "seed_0") for variant in VARIANTS}
    implicit = predicted_modes(runs["nfmp-implicit"], unseen["test"], steps)[0]
    explicit = predicted_modes(runs["nfmp-explicit"], unseen["test"], steps)[0]
    modes_figure(out / "figures" / f"{TASK}_modes.png", task, unseen["test"], implicit, explicit, steps)
    distractors = unseen["test_distractors"]
    prediction = predicted_modes(runs["nfmp-implicit"], distractors, steps)[3]
    scenes_figure(out / "figures" / f"{TASK}_scenes.png", runs["nfmp-implicit"], distractors, prediction)


def _fresh_methods(base: Method | None, samplers: dict[str, Method] | None, train: DemonstrationSet) -> dict[str, Method]:
    """Name -> fresh method of every run: the two NFMP variants of ``base`` and the ``samplers`` that read
    ``train``'s scenes."""
    sampling = {name: fresh for name, fresh in (samplers or {}).items() if fresh.accepts(train.scene_modality)}
    return ({variant: variant_method(variant, base) for variant in VARIANTS} if base is not None else {}) | sampling


def _runs(out: Path, base: Method | None, seeds: int, samplers: dict[str, Method] | None, train: DemonstrationSet) -> list[tuple[str, PlannedRun]]:
    """Every run of the benchmark on the training set ``train``: (method name, run)."""
    return [
        (name, PlannedRun(f"{TASK} {name} seed {seed}", fresh, out / "data" / TASK / "train_3", len(train), out / "runs" / TASK / name / f"seed_{seed}", seed))
        for name, fresh in _fresh_methods(base, samplers, train).items()
        for seed in range(1 if fresh.deterministic else seeds)
    ]


def planned_runs(out: Path, base: Method | None, seeds: int, image_size: int, progress: bool, samplers: dict[str, Method] | None = None) -> list[PlannedRun]:
    """The fits :func:`run_multi_valued` (same arguments) needs and has not made, generating the task's sets
    first, so that a backend can run them in parallel beforehand."""
    train = generated_sets(out, TASK, SETS, image_size, progress)["train_3"]
    return [run for _, run in _runs(out, base, seeds, samplers, train) if not (run.run_dir / MODEL_FILE).exists()]


def run_multi_valued(
    out: Path, base: Method | None, seeds: int, image_size: int, machine: str, device: str = "cpu", progress: bool = True, samplers: dict[str, Method] | None = None
) -> dict:
    """Run (or continue) the multi-valued benchmark in ``out`` (the generalisation benchmark's folder); returns its
    report (``datasets``, ``results``: method -> set -> seed -> scores, ``summary``, ``seeds``, ``machine``) and
    writes the figures. ``base``: the benchmark's NFMP, whose two variants run (``None``: no NFMP, no figures);
    ``samplers``: fresh sampling methods by name (:attr:`nfmp.methods.Method.samples_modes`), those that read the
    task's scenes run too. Finished runs and scored sets are reused."""
    from nfmp.sim.tasks import get_task

    task = get_task(TASK)
    datasets = generated_sets(out, TASK, SETS, image_size, progress)
    train, unseen = datasets["train_3"], {name: d for name, d in datasets.items() if name != "train_3"}
    steps = train.metadata["trajectory_steps"]
    runs = _runs(out, base, seeds, samplers, train)
    results: dict = {name: {} for name in (*dict(runs), "nearest")}
    world = simulator_world(TASK)
    try:
        for name, run in runs:
            method = fit_or_reuse(run.fresh, train, run.run_dir, run.seed, device, progress)
            path = run.run_dir / "evaluation.json"
            done = json.loads(path.read_text()) if path.exists() else {}
            for set_name, dataset in unseen.items():
                if set_name not in done:
                    if run.fresh.samples_modes:
                        modes, seconds = sampled_modes(method, dataset, steps)
                        done[set_name] = score_modes(modes, dataset, world, steps, seconds, MODE_SAMPLES)
                    else:
                        modes, seconds, starts, _ = predicted_modes(method, dataset, steps)
                        done[set_name] = score_modes(modes, dataset, world, steps, seconds, starts)
                    path.write_text(json.dumps(done, indent=2) + "\n")
                results[name].setdefault(set_name, {})[f"seed_{run.seed}"] = done[set_name]
            if progress:
                print(f"{run.label}: " + ", ".join(
                    f"{s} best {100 * v['success_best']:.0f} %, both {100 * v['both_succeed']:.0f} %, {v['position_error_mm']:.1f} mm"
                    for s, v in ((s, done[s]) for s in unseen)), flush=True)
        for set_name, dataset in unseen.items():
            results["nearest"][set_name] = {"seed_0": score_modes(nearest_modes(train, dataset, steps), dataset, world, steps)}
    finally:
        world.close()
    if base is not None:
        _figures(out, task, unseen, steps)
    report = {
        "datasets": {name: len(d) for name, d in datasets.items()},
        "seeds": seeds,
        "machine": machine,
        "results": results,
        "summary": seed_statistics(results, METRICS),
    }
    report["table"] = format_modes_table(report, base.label if base is not None else "NFMP")
    return report
