"""How well peg-in-hole's box is read through a camera that moved, by rays per pixel: the centroid of its changed
pixels after ``tto.align=reference``'s alignment, and the box position the centroid reading implies.

    OMP_NUM_THREADS=1 python benchmarks/bench_camera_reading.py [--supersampling 1,4] [--hull-slacks 0,0.1]

Per supersampling, from the same scenes generated at it: the training grid (3 x 3), 20 scenes drawn with seed 5
clean, with ``--perturb camera=5`` and ``--perturb realistic``; the centroid (``nfmp.scenes.centroid``) of each
perturbed scene after alignment against the same scene's clean one, px, median and max. Then, per hull slack
(``nfmp.scenes.centroid.HULL_SLACK``), the box position implied by the reading's weights (applied to the training
scenes' positions) against the truth on the unseen grids 4 x 4, 5 x 5 and 20 scenes of seed 1, largest error per
axis and the count of scenes beyond the peg's 7.5 mm clearance. No model is trained: both depend on the images
alone.
"""

from __future__ import annotations

import argparse

import numpy as np

from nfmp.eval.statistics import machine
from nfmp.scenes import centroid as centroid_module
from nfmp.scenes.alignment import self_aligned
from nfmp.scenes.centroid import CentroidReading
from nfmp.scenes.image_support import ImageSupport
from nfmp.sim.generate import generate_dataset
from nfmp.sim.perturb import Perturbations

CLEARANCE_MM = 7.5


def scenes(supersampling: int, **options) -> tuple[np.ndarray, np.ndarray]:
    """Images ``(N, H, W, 3)`` and task parameters ``(N, 2)`` (x, y; m) of a peg-in-hole set."""
    dataset = generate_dataset("peg-in-hole", supersampling=supersampling, **options)
    images = np.stack([np.asarray(demo.scene) for demo in dataset.demos])
    return images, np.array([[demo.task_parameters["x"], demo.task_parameters["y"]] for demo in dataset.demos])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--supersampling", default="1,4")
    parser.add_argument("--hull-slacks", default="0,0.1")
    args = parser.parse_args()
    print(machine("cpu"))
    print("| rays per pixel | set | box centroid off the clean scene's after alignment, px, median (max) |")
    print("|---|---|---|")
    implied = []
    default = centroid_module.HULL_SLACK
    try:
        for supersampling in (int(value) for value in args.supersampling.split(",")):
            training, positions = scenes(supersampling, grid=3)
            aligned_training = self_aligned(training)
            support, reading = ImageSupport.fit(training), CentroidReading.fit(aligned_training)
            clean = reading.scene_centroids(scenes(supersampling, grid=None, random=20, seed=5)[0])
            for name in ("camera=5", "realistic"):
                perturbed = scenes(supersampling, grid=None, random=20, seed=5, perturbations=Perturbations.parse(name, "rgb"))[0]
                found = reading.scene_centroids(np.stack(support.align(list(perturbed))[1]))
                off = np.linalg.norm((found - clean) * training.shape[1], axis=1)
                print(f"| {supersampling ** 2} | {name} (20) | {np.nanmedian(off):.2f} ({np.nanmax(off):.2f}) |", flush=True)
            sets = {"test 4x4": scenes(supersampling, grid=4), "test 5x5": scenes(supersampling, grid=5), "random 20": scenes(supersampling, grid=None, random=20, seed=1)}
            for slack in (float(value) for value in args.hull_slacks.split(",")):
                centroid_module.HULL_SLACK = slack
                cells = []
                for images, truth in sets.values():
                    errors = np.array([np.abs(reading.weights(c)[0] @ positions - t) * 1000 for c, t in zip(reading.scene_centroids(images), truth)])
                    cells.append(f"{errors[:, 0].max():.1f} / {errors[:, 1].max():.1f}, {(errors.max(axis=1) > CLEARANCE_MM).sum()}")
                implied.append(f"| {supersampling ** 2} | {slack:g} | " + " | ".join(cells) + " |")
    finally:
        centroid_module.HULL_SLACK = default
    print()
    print("| rays per pixel | hull slack (px) | " + " | ".join(f"{name}: largest error x / y (mm), scenes beyond {CLEARANCE_MM} mm" for name in sets) + " |")
    print("|---|---|" + "---|" * len(sets))
    print("\n".join(implied))


if __name__ == "__main__":
    main()
