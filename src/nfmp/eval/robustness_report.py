"""The robustness benchmark's table and figure (:mod:`nfmp.eval.robustness`), from its ``results.json`` report."""

from __future__ import annotations

from pathlib import Path

from nfmp.eval.statistics import mean_std
from nfmp.methods import METHODS


def set_label(name: str, perturbations: dict) -> str:
    """A test set's row label: ``clean``, or its levels with units (``light 0.3 relative``), and the set's factor."""
    if not perturbations:
        return "clean"
    levels = ", ".join(f"{key} {entry['level']:g}" + ("" if entry["unit"] in ("relative", "quality", "share", "objects") else f" {entry['unit']}") for key, entry in perturbations.items())
    if name.startswith("test_realistic"):
        return ("2 × realistic" if name.endswith("_x2") else "realistic") + f" ({levels})"
    return f"{levels} (×{name.rsplit('_x', 1)[-1]})"


def error_words(units: str) -> str:
    """What the bracketed error of a task whose trajectories are in ``units`` is: joint error in degrees for joint
    angles, else the error in the trajectories' own units (pick-place-wall: tool positions in m)."""
    return "joint error (deg)" if units in ("rad", "deg") else f"error ({units}) to the nearer demonstration"


def format_table(report: dict) -> str:
    """Per task, success rate (%, mean ± std over seeds) and error (joint angles: deg) of every method and training
    on every test set; and the change of the realistic set from the clean one."""
    blocks = []
    for task, by_training in report["summary"].items():
        columns = [(training, name) for training, methods in by_training.items() for name in methods]
        header = "| test set | " + " | ".join(f"{METHODS[name].label}, {training} demos" for training, name in columns) + " |"
        words = error_words(report.get("units", {}).get(task, "rad"))  # reports from before units were recorded held joint angles
        lines = [f"**{task}: simulated success (%) and {words} on {next(iter(report['sets'][task].values()))['scenes']} unseen scenes**", "", header, "|---" * (len(columns) + 1) + "|"]
        for set_name, info in report["sets"][task].items():
            cells = []
            for training, name in columns:
                entry = by_training[training][name][set_name]
                cells.append(f"{mean_std(entry['success_rate'], 100, 0)} ({entry['joint_error_deg']['mean']:.2f})")
            lines.append(f"| {set_label(set_name, info['perturbations'])} | " + " | ".join(cells) + " |")
        drops = []
        for training, name in columns:
            entries = by_training[training][name]
            drop = 100 * (entries["test_realistic"]["success_rate"]["mean"] - entries["test_clean"]["success_rate"]["mean"])
            drops.append(f"{drop:+.0f}")
        lines.append("| **realistic − clean (points)** | " + " | ".join(drops) + " |")
        blocks.append("\n".join(lines))
    config = report["config"]
    seeds = config["seeds"]
    caption = (
        f"Mean{' ± std over ' + str(seeds) + ' seeds' if seeds > 1 else ' of 1 seed'}; error in brackets. Every test set holds the same "
        f"scenes (drawn with seed {config['test_seed']}), perturbed as its row says (×: multiple of the realistic level; jpeg: of its loss). "
        f"Trained on the {config['train_grid']}-grid, clean or under the realistic levels. Machine: {report['machine']}."
    )
    return "\n\n".join(blocks + [caption])


def success_figure(report: dict, path: Path) -> Path:
    """Success (%) against the multiple of the realistic level, one panel per task and perturbation (and one for
    all realistic ones together), a line per method and training."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(report["summary"])
    panels = {task: sorted({name.split("_x")[0][5:] for name in report["sets"][task] if "_x" in name and not name.startswith("test_realistic")}) + ["realistic"] for task in tasks}
    width = max(len(p) for p in panels.values())
    figure, axes = plt.subplots(len(tasks), width, figsize=(2.6 * width, 2.6 * len(tasks)), squeeze=False, sharey=True)
    for row, task in zip(axes, tasks):
        sets = report["sets"][task]
        for axis, perturbation in zip(row, panels[task]):
            prefix = f"test_{perturbation}"
            points = [(0.0, "test_clean")] + sorted((float(name.rsplit("_x", 1)[1]) if "_x" in name else 1.0, name) for name in sets if name.startswith(prefix) and (name == prefix or name.startswith(prefix + "_x")))
            for training, methods in report["summary"][task].items():
                for name, entries in methods.items():
                    means = [100 * entries[s]["success_rate"]["mean"] for _, s in points]
                    axis.plot([f for f, _ in points], means, marker="o", linestyle="-" if training == "clean" else "--", label=f"{METHODS[name].label}, {training}")
            axis.set_title(f"{task}: {perturbation}", fontsize=8)
            axis.set_xlabel("× realistic level", fontsize=8)
            axis.set_ylim(-5, 105)
            axis.tick_params(labelsize=7)
        for axis in row[len(panels[task]):]:
            axis.axis("off")
        row[0].set_ylabel("success (%)", fontsize=8)
    axes[0][0].legend(fontsize=6)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return Path(path)

