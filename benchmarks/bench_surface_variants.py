"""Compare NFMP training variants on the tilted-box task (surface scenes): the scene loss (the paper's squared
error against DeepSDF's clamped L1) and the truncation distance, each with several seeds.

    .venv/bin/python benchmarks/bench_surface_variants.py --data DIR [--seeds 3] [--variants squared,clamped-l1]

``DIR`` holds the ``train`` and ``test`` sets (``nfmp generate tilted-box --set train --out DIR/train``, the same
with ``--set test``; the surface benchmark's ``data/tilted-box`` folder works). Every variant is trained with the
``demo`` preset, predicts the unseen scenes and replays them; printed: joint error (deg), success (%) and the
Chamfer distance (mm) between decoded and fused meshes, mean ± std over seeds, and the training time. Runs one
after another: nothing else should run on the machine meanwhile.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

VARIANTS = {
    "squared": (),
    "clamped-l1": ("model.scene.name=sdf", "model.scene.loss=clamped-l1"),
    "truncation-2cm": ("model.scene.name=sdf", "model.scene.truncation=0.02"),
    "truncation-10cm": ("model.scene.name=sdf", "model.scene.truncation=0.1"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="folder with the train and test sets")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, from {', '.join(VARIANTS)}")
    args = parser.parse_args()

    from nfmp.config import preset, with_overrides
    from nfmp.data import load_dataset
    from nfmp.eval.runner import score
    from nfmp.eval.statistics import machine
    from nfmp.methods import NFMPMethod
    from nfmp.codecs.mesh import chamfer_distance
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    train, test = load_dataset(args.data / "train"), load_dataset(args.data / "test")
    world = World(get_task("tilted-box").robot_config())
    print(f"machine: {machine('cpu')}")
    print("| variant | joint error (deg) | success (%) | decoded vs fused (mm) | training (s) |")
    print("|---|---|---|---|---|")
    for name in args.variants.split(","):
        rows = []
        for seed in range(args.seeds):
            method = NFMPMethod(with_overrides(preset("demo"), list(VARIANTS[name])))
            with tempfile.TemporaryDirectory() as folder:
                method.fit(train, Path(folder) / "run", seed=seed)
                scores = score(method, test, "tilted-box", world)
                prediction = method.predict(test.scene_list(), None, method.dataset.trajectory_steps)
                meshes = method.reconstructions(prediction)
                chamfer = np.mean([chamfer_distance(mesh, demo.scene.mesh) for mesh, demo in zip(meshes, test.demos)])
            rows.append((scores["joint_error_deg"], 100 * scores["success_rate"], 1000 * chamfer, method.training["seconds"]))
        values = np.array(rows)
        mean, std = values.mean(axis=0), values.std(axis=0, ddof=1) if len(values) > 1 else np.zeros(4)
        print(f"| {name} | {mean[0]:.2f} ± {std[0]:.2f} | {mean[1]:.0f} ± {std[1]:.0f} | {mean[2]:.1f} ± {std[2]:.1f} | {mean[3]:.0f} |", flush=True)
    world.close()


if __name__ == "__main__":
    main()
