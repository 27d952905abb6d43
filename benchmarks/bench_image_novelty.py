"""The image novelty alone (no model): in-range scenes clean and under ``--perturb realistic`` (and twice it), and
scenes a share of a parameter's range past its bounds, rendered with one ray or 4 x 4 rays per pixel, judged with
light slacks of the colour ranges (``nfmp.scenes.image_support.LIGHT_SLACK``) to choose from.

    OMP_NUM_THREADS=1 python benchmarks/bench_image_novelty.py [--tasks peg-in-hole,wall-avoidance] [--supersampling 1,4]
        [--slacks 0,0.1,0.15,0.2] [--beyond 0.25] [--probes 5]

For every task and supersampling: the support of the training grid (3 values per parameter), then every set aligned
to its reference where it is perturbed (as ``tto.align=reference`` judges it); per set and slack, the share of
scenes whose novelty exceeds the limit and the novelty's min / median / max (% of the image), as a Markdown table.
The novelty is model-independent, so this is what the flag's novelty part does on any run of these data; the
verdict of a run adds the reconstruction error (``benchmarks/bench_ood_perturbed.py``).
"""

from __future__ import annotations

import argparse

import numpy as np

from nfmp.eval.statistics import machine
from nfmp.scenes import image_support
from nfmp.scenes.image_support import ImageSupport
from nfmp.sim.generate import generate_dataset
from nfmp.sim.perturb import Perturbations
from nfmp.sim.probes import beyond_range
from nfmp.sim.tasks import get_task


def scene_sets(task_name: str, supersampling: int, beyond: float, probes: int) -> tuple[np.ndarray, dict]:
    """The training images ``(N, H, W, 3)`` and ``{name: (images, should_be_flagged, perturbed)}``."""

    def images(**options) -> np.ndarray:
        dataset = generate_dataset(task_name, supersampling=supersampling, **options)
        return np.stack([np.asarray(demo.scene) for demo in dataset.demos])

    realistic = Perturbations.parse("realistic", "rgb")
    sets = {
        "unseen (random 20)": (images(grid=None, random=20, seed=1), False, False),
        "unseen, realistic": (images(grid=None, random=20, seed=1, perturbations=realistic), False, True),
        "unseen, 2 x realistic": (images(grid=None, random=20, seed=1, perturbations=realistic.scaled(2.0)), False, True),
    }
    for parameter in get_task(task_name).parameters:
        for side in "+-":
            try:
                scenes = beyond_range(task_name, f"{side}{parameter.name}", beyond, probes, seed=3)
            except Exception:  # beyond what the simulator builds
                continue
            name = f"{parameter.name} {side}{beyond:g} of its range"
            sets[name] = (images(grid=None, scenes=scenes, outside_range=True), True, False)
            sets[f"{name}, realistic"] = (images(grid=None, scenes=scenes, outside_range=True, perturbations=realistic), True, True)
    return images(grid=3), sets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="peg-in-hole,wall-avoidance")
    parser.add_argument("--supersampling", default="1,4")
    parser.add_argument("--slacks", default="0,0.1,0.15,0.2")
    parser.add_argument("--beyond", type=float, default=0.25)
    parser.add_argument("--probes", type=int, default=5)
    args = parser.parse_args()
    slacks = [float(value) for value in args.slacks.split(",")]
    print(machine("cpu"))
    print("| task | rays per pixel | set | should flag | " + " | ".join(f"slack {slack:g}: flagged, novelty % min / median / max" for slack in slacks) + " |")
    print("|---|---|---|---|" + "---|" * len(slacks))
    default = image_support.LIGHT_SLACK
    try:
        for task_name in args.tasks.split(","):
            for supersampling in (int(value) for value in args.supersampling.split(",")):
                training, sets = scene_sets(task_name, supersampling, args.beyond, args.probes)
                support = ImageSupport.fit(training)
                for name, (images, should, perturbed) in sets.items():
                    judged = np.stack(support.align(list(images))[0]) if perturbed else images
                    cells = []
                    for slack in slacks:
                        image_support.LIGHT_SLACK = slack
                        novelty = 100 * support.novelty(judged)
                        flagged = 100 * np.mean(novelty > 100 * support.limit)
                        cells.append(f"{flagged:.0f} %, {novelty.min():.2f} / {np.median(novelty):.2f} / {novelty.max():.2f}")
                    print(f"| {task_name} | {supersampling ** 2} | {name} ({len(images)}) | {'yes' if should else 'no'} | " + " | ".join(cells) + " |", flush=True)
    finally:
        image_support.LIGHT_SLACK = default


if __name__ == "__main__":
    main()
