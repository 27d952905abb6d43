"""Time the observation pipeline of a surface scene, per scene of the tilted-box task: rendering the eight depth
views, TSDF fusion, meshing and signed-distance sampling, and measure the fused mesh against the true scene.

    .venv/bin/python benchmarks/bench_fusion.py [--set test] [--depth-noise MM] [--depth-dropout SHARE]

Prints per-stage medians over the set's scenes (seconds) and the mean accuracy, completeness and Chamfer distance
(mm) of the fused meshes, as a Markdown table for BENCHMARKS.md. Nothing else should run on the machine meanwhile.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--set", default="test", help="the task's named scene set (default test)")
    parser.add_argument("--depth-noise", type=float, default=0.0, metavar="MM", help="Gaussian depth noise (mm)")
    parser.add_argument("--depth-dropout", type=float, default=0.0, metavar="SHARE", help="share of pixels without a measurement")
    args = parser.parse_args()

    from nfmp.eval.statistics import machine
    from nfmp.eval.surface import surface_errors
    from nfmp.codecs.fusion import FusionConfig, extract_mesh, fuse_depth, mesh_signed_distance, signed_distance_samples
    from nfmp.sim.depth_render import render_depth_views
    from nfmp.sim.experts import home_joints
    from nfmp.sim.geometry import body_boxes
    from nfmp.sim.tasks import get_task
    from nfmp.sim.world import World

    task = get_task("tilted-box")
    world = World(task.robot_config())
    home, bounds, config = home_joints(task, world.robot), task.fusion_bounds(), FusionConfig()
    rng = np.random.default_rng(0)
    stages: dict[str, list[float]] = {"render": [], "fuse": [], "mesh": [], "sample": []}
    errors = []
    for parameters in task.named_sets()[args.set]:
        scene = task.build(world, parameters)
        world.robot.reset(task.image_pose(home))
        started = time.perf_counter()
        views = render_depth_views(world.client, task.depth_cameras(), noise_mm=args.depth_noise, dropout=args.depth_dropout, rng=rng)
        stages["render"].append(time.perf_counter() - started)
        started = time.perf_counter()
        volume = fuse_depth(views, bounds, config)
        stages["fuse"].append(time.perf_counter() - started)
        started = time.perf_counter()
        mesh = extract_mesh(volume)
        stages["mesh"].append(time.perf_counter() - started)
        started = time.perf_counter()
        signed_distance_samples(mesh_signed_distance(mesh), mesh, bounds, config)
        stages["sample"].append(time.perf_counter() - started)
        errors.append(surface_errors(mesh, body_boxes(world.client, list(scene.bodies.values())), bounds))
    world.close()
    medians = {name: float(np.median(seconds)) for name, seconds in stages.items()}
    fusion_total = medians["fuse"] + medians["mesh"] + medians["sample"]
    mean = {key: float(np.mean([e[key] for e in errors])) for key in errors[0]}
    print(f"machine: {machine('cpu')}, Python {platform.python_version()}, date {time.strftime('%Y-%m-%d')}")
    print(f"set {args.set} ({len(errors)} scenes), depth noise {args.depth_noise} mm, dropout {args.depth_dropout}, voxel {config.voxel} m, "
          f"{config.near_samples} + {config.uniform_samples} samples")
    print("| render 8 views (s) | TSDF fusion (s) | mesh (s) | signed distances (s) | fusion + sampling (s) | accuracy (mm) | completeness (mm) | Chamfer (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {medians['render']:.2f} | {medians['fuse']:.2f} | {medians['mesh']:.2f} | {medians['sample']:.2f} | {fusion_total:.2f} | "
        f"{mean['accuracy_mm']:.2f} | {mean['completeness_mm']:.2f} | {mean['chamfer_mm']:.2f} |"
    )


if __name__ == "__main__":
    main()
