"""The generalisation benchmark's report: Table II with its caption (:func:`format_table`), the error bar chart
(:func:`error_bars`) and the scene and trajectory figures of a method that reconstructs scenes
(:func:`scene_figures`). Everything here reads the report that :func:`nfmp.eval.benchmark.run_benchmark` writes
to ``results.json``, or fitted methods and their datasets."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nfmp.auto import AUTO_BLUR
from nfmp.config import AUTO
from nfmp.data import DemonstrationSet
from nfmp.eval.figures import bordered, image_grid, plot_trajectories, save_png
from nfmp.eval.statistics import mean_std
from nfmp.methods import METHODS, Method
from nfmp.metrics import unit_factor

FIGURE_SCENES = 6
"""Scenes per set shown in the reconstruction figure."""
TRAJECTORY_SCENES = 3
"""Unseen scenes shown in the trajectory figure."""


def set_label(name: str, dataset: DemonstrationSet) -> str:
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
        rows = [f"| {METHODS[m].label} | " + " | ".join(cell(t, m, s, metric, scale, digits) for t, s in columns) + " |" for m in methods]
        blocks.append("\n".join([f"**{title}**", "", header, rule, *rows]))
    return "\n\n".join([f"# Generalisation benchmark ({report['config']['preset']} preset): the paper's Table II", *blocks, _caption(report, seeds)])


def _tto_words(tto: dict) -> str:
    """How NFMP's test-time optimisation ran, from its config section as the report stores it."""
    steps = f"{tto['steps']} TTO steps per scene on the field's loss"
    objective = tto.get("objective", "field")  # reports from before the objective existed: field
    if objective == "field":
        return steps
    vertices = tto.get("motion", "embedding") in (AUTO, "vertices")  # auto: vertices with the blend and an explicit field
    blur = tto["blur"] if tto["blur"] != AUTO else AUTO_BLUR["vertices" if vertices else "embedding"]
    blend = f"the blend of the training embeddings' renders (blurred by {blur} of the image side)"
    centroid = "the centroid of the pixels that changed against the training images' median"
    motion = ", the motion the same blend of their decoded motions" if vertices else ""
    if objective == "auto":
        return f"TTO by {centroid} where one object moved in every training image, else by {blend}{motion}, on images; else {steps}"
    return f"TTO by {centroid if objective == 'centroid' else blend}{motion}"


def _caption(report: dict, seeds: int) -> str:
    config = report["config"]
    budgets = []
    for name, budget in report["budgets"].items():
        label, family = METHODS[name].label, METHODS[name].family
        if family == "nfmp":
            overrides = f", overrides {', '.join(config['nfmp_overrides'])}" if config["nfmp_overrides"] else ""
            budgets.append(
                f"{label} `{budget['preset']}` preset{overrides}: {budget['train']['steps']} training steps, final weights, "
                + _tto_words(budget["tto"])
            )
        elif family == "cnmp":
            overrides = f", overrides {', '.join(config['cnmp_overrides'])}" if config.get("cnmp_overrides") else ""
            budgets.append(f"{label} `{budget['preset']}` preset{overrides}: " + _cnmp_budget_words(report, name, budget))
        elif family == "diffusion":
            overrides = f", overrides {', '.join(config['diffusion_overrides'])}" if config.get("diffusion_overrides") else ""
            budgets.append(
                f"{label} `{budget['preset']}` preset{overrides}: {budget['steps']} steps of {budget['batch_size']} at lr {budget['lr']:g} "
                f"(warm-up {budget['warmup_steps']}, cosine decay), EMA weights, DDIM {budget['sampling_steps']} steps, "
                f"U-Net width {budget['unet_width']}, ResNet-18 width {budget['resnet_width']}, {budget['image_size']} px cropped to {budget['crop_size']}"
            )
        else:
            budgets.append(f"{label}: nothing trained")
    per_run = [seed for methods in report["results"].values() for sets in methods.values() for seed in next(iter(sets.values())).values()]
    train_s = sum(seed["train_seconds"] for seed in per_run)
    spread = f"mean ± sample std over seeds 0..{seeds - 1}" if seeds > 1 else "one seed (0)"
    once = [METHODS[name].label for name in config["methods"] if seeds > 1 and METHODS[name].deterministic]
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
                     yerr=[e["std"] for e in entries], capsize=2, label=METHODS[name].label)
        axis.set_xticks(np.arange(len(sets)), [report["sets"][task][s]["label"].replace(" (", "\n(") for s in sets], fontsize=8)
        axis.set_title(task)
        axis.set_ylabel("joint error (deg)")
    axes[0][0].legend(fontsize=7)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def scene_figures(folder: Path, task: str, method: Method, datasets: dict[str, DemonstrationSet]) -> None:
    """The paper's Figure 6 analogue and predicted against expert trajectories, from one fitted run of a method
    that reconstructs scenes (:attr:`nfmp.methods.Method.renders_scenes`: NFMP).

    ``<task>_scenes.png``: per set a row of ground-truth scenes and below it the method's reconstructions
    (training-grid scenes as it learned them, framed green; unseen scenes as it explained them when it predicted
    their motion, for NFMP from their TTO embeddings, framed red). ``<task>_trajectories.png``: the first unseen
    set's first scenes, predicted (dashed) against expert.
    """
    train_set = next(iter(datasets.values()))
    shown = {name: _spread(len(d), FIGURE_SCENES) for name, d in datasets.items()}
    train_index = shown[next(iter(datasets))]
    rows = [
        [bordered(image, "seen") for image in train_set.scenes()[train_index]],
        [bordered(image, "seen") for image in method.training_reconstructions(train_index)],
    ]
    picked = [(d, shown[name]) for name, d in list(datasets.items())[1:]]
    steps = method.dataset.trajectory_steps
    scenes = [d.demos[i].scene for d, index in picked for i in index]
    parameters = np.concatenate([d.task_parameter_matrix()[index] for d, index in picked])
    prediction = method.predict(scenes, parameters, steps)
    renders = iter(method.reconstructions(prediction))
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
