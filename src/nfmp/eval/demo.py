"""The end-to-end demo behind ``make demo`` / ``nfmp demo``.

Generate the peg-in-hole training grid (3x3) and an unseen test grid (4x4) in simulation, train NFMP, run
test-time optimisation on every unseen scene, replay the predicted trajectories on the simulated robot, and print
the joint error and success per scene beside the nearest-training-demo reference. Figures land in the output
folder: scene reconstructions and predicted against expert joint trajectories.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from nfmp.config import Config, preset
from nfmp.data import DemonstrationSet, load_dataset
from nfmp.eval.evaluate import Evaluation, evaluate
from nfmp.eval.figures import bordered, image_grid, plot_trajectories, save_png
from nfmp.methods import Method, load_method
from nfmp.methods.reference import nearest_scene_indices
from nfmp.metrics import joint_error, unit_factor
from nfmp.train import train

DEMO_TASK = "peg-in-hole"


def _dataset(task: str, grid: int, folder: Path, image_size: int) -> DemonstrationSet:
    """Reuse a generated dataset folder when it matches, otherwise generate it."""
    if (folder / "manifest.json").exists():
        dataset = load_dataset(folder)
        if dataset.metadata.get("grid") == grid and dataset.scenes().shape[1] == image_size:
            return dataset
    from nfmp.sim.generate import generate

    return generate(task, folder, overwrite=True, grid=grid, image_size=image_size, progress=True)


def nearest_demo_error(train_set: DemonstrationSet, test_set: DemonstrationSet, steps: int) -> np.ndarray:
    """Per test demo, the joint error of the training trajectory whose scene image is closest in pixels: ``(S,)``."""
    nearest = nearest_scene_indices(train_set.scenes(), test_set.scenes())
    factor, _ = unit_factor(test_set.units)
    return joint_error(train_set.trajectories(steps)[nearest], test_set.trajectories(steps)) * factor


def run_demo(out: Path, config: Config | None = None, image_size: int = 128, execute: bool = True) -> dict:
    """Run the whole demo into ``out``; returns (and writes to ``out/summary.json``) the headline numbers."""
    out = Path(out)
    config = config or preset("demo")
    started = time.perf_counter()
    train_set = _dataset(DEMO_TASK, 3, out / "data" / "train_3x3", image_size)
    test_set = _dataset(DEMO_TASK, 4, out / "data" / "test_4x4", image_size)
    run_dir = out / "run"
    if (run_dir / "model.safetensors").exists():
        print(f"reusing the trained model in {run_dir}")
    else:
        resume = (run_dir / "checkpoint.safetensors").exists()
        train(train_set, config, run_dir, resume=resume)
    method = load_method(run_dir)
    evaluation = evaluate(method, test_set, show_progress=True)
    steps = method.dataset.trajectory_steps
    reference = nearest_demo_error(train_set, test_set, steps)
    success = None
    if execute:
        from nfmp.sim.execute import execute_trajectories

        report = execute_trajectories(DEMO_TASK, test_set, evaluation.trajectories, progress=True)
        success = [s.success for s in report.scenes]
    _figures(out, method, train_set, test_set, evaluation)
    summary = {
        "task": DEMO_TASK,
        "preset": config.preset,
        "train_demos": len(train_set),
        "test_demos": len(test_set),
        "nfmp_joint_error_deg": float(evaluation.joint_error.mean()),
        "nfmp_joint_mae_deg": float(evaluation.joint_mae.mean()),
        "nearest_demo_joint_error_deg": float(reference.mean()),
        "nfmp_success_rate": None if success is None else float(np.mean(success)),
        "seconds": time.perf_counter() - started,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(_table(test_set, evaluation.joint_error, reference, success))
    print(
        f"\nNFMP on {len(test_set)} unseen {DEMO_TASK} scenes: joint error {summary['nfmp_joint_error_deg']:.2f} deg "
        f"(nearest training demo: {summary['nearest_demo_joint_error_deg']:.2f} deg)"
        + ("" if success is None else f", simulated success {100 * summary['nfmp_success_rate']:.0f} %")
        + f"; {summary['seconds']:.0f} s in all. Figures in {out}/figures"
    )
    return summary


def _table(test_set: DemonstrationSet, errors: np.ndarray, reference: np.ndarray, success: list[bool] | None) -> str:
    names = test_set.task_parameter_names
    header = "| scene | " + " | ".join(names) + " | NFMP joint error (deg) | nearest demo (deg) |" + (" success |" if success else "")
    rule = "|" + "---|" * (3 + len(names) + (1 if success else 0))
    rows = []
    for i, demo in enumerate(test_set.demos):
        cells = [demo.name, *(f"{demo.task_parameters[n]:.3f}" for n in names), f"{errors[i]:.2f}", f"{reference[i]:.2f}"]
        if success:
            cells.append("yes" if success[i] else "no")
        rows.append("| " + " | ".join(cells) + " |")
    overall = ["**mean**", *("" for _ in names), f"**{errors.mean():.2f}**", f"**{reference.mean():.2f}**"]
    if success:
        overall.append(f"**{100 * np.mean(success):.0f} %**")
    return "\n".join([header, rule, *rows, "| " + " | ".join(overall) + " |"])


def _figures(out: Path, method: Method, train_set: DemonstrationSet, test_set: DemonstrationSet, evaluation: Evaluation) -> None:
    figures = out / "figures"
    train_renders = method.training_reconstructions(np.arange(len(train_set)))
    save_png(image_grid([list(train_set.scenes()), list(train_renders)]), figures / "train_reconstructions.png")
    test_renders = method.reconstructions(evaluation.prediction)
    truth = [bordered(image, "unseen") for image in test_set.scenes()]
    save_png(image_grid([truth[:8], list(test_renders[:8]), truth[8:16], list(test_renders[8:16])]), figures / "test_reconstructions.png")
    shown = list(range(0, len(test_set), max(1, len(test_set) // 3)))[:3]
    factor, unit = unit_factor(test_set.units)
    plot_trajectories(
        figures / "test_trajectories.png",
        evaluation.times,
        evaluation.trajectories[shown] * factor,
        test_set.trajectories(len(evaluation.times))[shown] * factor,
        test_set.joint_names,
        [test_set.demos[i].name for i in shown],
        unit,
    )

