"""The surface benchmark: placement into a tilted box seen by depth cameras (the paper's task D).

Every scene is observed by the task's eight depth cameras, fused into a mesh and sampled as signed distances
(:mod:`nfmp.codecs.fusion`); NFMP learns it with the ``sdf`` scene modality and an explicit joint-angle motion.
Methods are fitted on the 9 training poses and scored on the 12 unseen ones, as observed and with depth noise,
exactly as in the generalisation benchmark (:func:`nfmp.eval.runner.score`: joint error against the expert,
every prediction replayed in simulation). Besides the motion, the surfaces are measured against the true scene
(the boxes PyBullet holds, :mod:`nfmp.sim.geometry`), in mm:

- **fused vs true**: accuracy (mean distance from the fused mesh to the true surface), completeness (mean distance
  from the true surface inside the fusion box to the fused mesh: faces no camera saw count against it) and their
  mean, the Chamfer distance;
- **decoded vs fused**: the Chamfer distance between the mesh marching cubes takes from NFMP's field at an unseen
  scene's test-time embedding and that scene's fused mesh (what TTO had to explain), and **decoded vs true**;
- **opening kept**: whether the decoded field is free space (positive) at the centre of the lid's opening and
  inside the box where the cube ends, as the true scene is.

The output folder (inside the generalisation benchmark's)::

    data/tilted-box/<set>/                    train, test, test_noise (2 mm depth noise, 2 % of pixels missing)
    runs/tilted-box/<method>/seed_<s>/        evaluation.json per run; surface.json for NFMP runs
    figures/tilted-box_depth.png              the eight depth views of one unseen scene
    figures/tilted-box_meshes.png             unseen scenes: camera picture, fused mesh, NFMP's decoded mesh
    figures/tilted-box_trajectories.png       predicted against expert joint trajectories
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from nfmp.codecs import scene_codec
from nfmp.codecs.mesh import SurfaceMesh, chamfer_distance, distance_to_mesh
from nfmp.data import DemonstrationSet
from nfmp.eval.figures import image_grid, plot_trajectories, save_png
from nfmp.eval.runner import PlannedRun, fit_or_reuse, generated_sets, score_sets, simulator_world
from nfmp.eval.statistics import mean_std, seed_statistics
from nfmp.methods import METHODS, Method, load_method
from nfmp.metrics import unit_factor
from nfmp.runs import MODEL_FILE
from nfmp.scenes.sdf import BoxFrame

TASK = "tilted-box"
SETS = {
    "train": {"grid": None, "named": "train"},
    "test": {"grid": None, "named": "test"},
    "test_noise": {"grid": None, "named": "test", "depth_noise_mm": 2.0, "depth_dropout": 0.02, "seed": 1},
}
"""Set name -> options of :func:`nfmp.sim.generate.generate`; the first is the training set."""
METRICS = ("joint_error_deg", "joint_mae_deg", "success_rate", "predict_seconds", "train_seconds")
SURFACE_METRICS = ("decoded_vs_fused_mm", "decoded_vs_true_mm", "opening_kept")
SET_LABELS = {"train": "train (9 poses, reconstruction)", "test": "test (12 unseen poses)", "test_noise": "test, 2 mm depth noise"}
FIGURE_SCENES = 4


def surface_errors(mesh: SurfaceMesh, boxes, bounds: np.ndarray, count: int = 30000, seed: int = 0) -> dict:
    """Accuracy, completeness and their mean (mm) of ``mesh`` against the union of ``boxes``
    (:class:`nfmp.sim.geometry.OrientedBox`) inside ``bounds (2, 3)``."""
    from nfmp.sim.geometry import outer_surface, union_distance

    if mesh.empty:
        return {"accuracy_mm": float("inf"), "completeness_mm": float("inf"), "chamfer_mm": float("inf")}
    rng = np.random.default_rng(seed)
    on_mesh, _ = mesh.sample(count, rng)
    truth = outer_surface(boxes, bounds)
    truth = truth[rng.choice(len(truth), min(count, len(truth)), replace=False)]
    accuracy = 1000 * float(np.abs(union_distance(boxes, on_mesh)).mean())
    completeness = 1000 * float(distance_to_mesh(truth, mesh).mean())
    return {"accuracy_mm": accuracy, "completeness_mm": completeness, "chamfer_mm": 0.5 * (accuracy + completeness)}


def opening_probes(task, parameters: dict[str, float]) -> np.ndarray:
    """``(2, 3)`` world points that are free space in every true scene: the centre of the lid's opening and the
    cube's final centre inside the box."""
    c = task.config
    lid, inside = c.box_size[2] - c.wall / 2, c.box_size[2] - c.wall - c.insert_depth
    return task.to_world(parameters, [(0.0, 0.0, lid), (0.0, 0.0, inside)])


def _surface_scores(method: Method, set_name: str, dataset: DemonstrationSet, task, world, run_dir: Path) -> dict:
    """Per unseen scene of ``dataset`` (the set ``set_name``): the mesh a method that reconstructs scenes decodes
    for it (:meth:`nfmp.methods.Method.reconstructions`: NFMP's at its TTO embedding) against the fused and the
    true surface, and whether the opening is kept (NFMP's scene field probed at :func:`opening_probes`); cached in
    ``run_dir/surface.json``."""
    from nfmp.sim.geometry import body_boxes

    path = run_dir / "surface.json"
    done = json.loads(path.read_text()) if path.exists() else {}
    if set_name in done:
        return done[set_name]
    run = method.run
    prediction = method.predict(dataset.scene_list(), dataset.task_parameter_matrix(), method.dataset.trajectory_steps)
    meshes = method.reconstructions(prediction)
    frame, truncation = BoxFrame.of(task.fusion_bounds()), run.modality.truncation
    scenes = []
    for demo, mesh, code in zip(dataset.demos, meshes, prediction.tto.embeddings):
        built = task.build(world, demo.task_parameters)
        boxes = body_boxes(world.client, list(built.bodies.values()))
        probes = opening_probes(task, demo.task_parameters)
        with torch.no_grad():
            free = run.model.scene(frame.to_field(probes).unsqueeze(0).to(run.device), code.unsqueeze(0))[0][0, :, 0].cpu().numpy()
        scenes.append({
            "decoded_vs_fused_mm": 1000 * chamfer_distance(mesh, demo.scene.mesh),
            "decoded_vs_true_mm": surface_errors(mesh, boxes, task.fusion_bounds())["chamfer_mm"],
            "opening_kept": bool((free > 0).all()),
            "probe_distances_mm": (1000 * truncation * free).tolist(),
        })
    done[set_name] = {metric: float(np.mean([s[metric] for s in scenes])) for metric in SURFACE_METRICS} | {"scenes": scenes}
    path.write_text(json.dumps(done, indent=2) + "\n")
    return done[set_name]


def _fusion_scores(task, world, dataset: DemonstrationSet, folder: Path) -> dict:
    """Fused vs true surface of every scene of ``dataset`` (mean over scenes), cached in ``folder/fusion.json``."""
    from nfmp.sim.geometry import body_boxes

    path = folder / "fusion.json"
    if path.exists():
        return json.loads(path.read_text())
    scenes = []
    for demo in dataset.demos:
        built = task.build(world, demo.task_parameters)
        scenes.append(surface_errors(demo.scene.mesh, body_boxes(world.client, list(built.bodies.values())), task.fusion_bounds()))
    scores = {key: float(np.mean([s[key] for s in scenes])) for key in scenes[0]} | {"scenes": scenes}
    path.write_text(json.dumps(scores, indent=2) + "\n")
    return scores


def format_surface_table(report: dict) -> str:
    """Markdown: per method joint error and success on every set, then the surface measurements."""
    summary, sets = report["summary"], list(SETS)
    header = "| method | " + " | ".join(f"{SET_LABELS[s]}: joint error (deg) | success (%)" for s in sets) + " |"
    rows = [
        f"| {METHODS[name].label} | "
        + " | ".join(f"{mean_std(summary[name][s]['joint_error_deg'], 1.0, 2)} | {mean_std(summary[name][s]['success_rate'], 100.0, 0)}" for s in sets)
        + " |"
        for name in summary
    ]
    surface = report["surface_summary"]
    fusion = report["fusion"]
    surface_rows = [
        "| fused vs true (accuracy / completeness / Chamfer) | "
        + " | ".join(f"{fusion[s]['accuracy_mm']:.1f} / {fusion[s]['completeness_mm']:.1f} / {fusion[s]['chamfer_mm']:.1f}" for s in sets)
        + " |"
    ]
    if surface:
        surface_rows += [
            f"| {title} | - | " + " | ".join(mean_std(surface[s][metric], scale, digits) for s in sets[1:]) + " |"
            for title, metric, scale, digits in (
                ("NFMP decoded vs fused (Chamfer)", "decoded_vs_fused_mm", 1.0, 1),
                ("NFMP decoded vs true (Chamfer)", "decoded_vs_true_mm", 1.0, 1),
                ("NFMP: opening and inside free in the decoded field (% of scenes)", "opening_kept", 100.0, 0),
            )
        ]
    seeds = report["seeds"]
    spread = f"mean ± sample std over seeds 0..{seeds - 1} (methods whose fit ignores the seed: one value)" if seeds > 1 else "one seed (0)"
    nfmp = summary.get("nfmp", {}).get("test", {})
    cost = f" NFMP: training {nfmp['train_seconds']['mean']:.0f} s, TTO and decoding {nfmp['predict_seconds']['mean'] / report['datasets']['test']:.2f} s per scene." if nfmp else ""
    caption = (
        f"Placement into a tilted box (task D): {report['datasets']['train']} training poses (yaw -30, 0, 30 deg x stand gaps 1, 3, 5), "
        f"{report['datasets']['test']} unseen ones (yaw ±15 x gaps 1-5, yaw 0 x gaps 2 and 4), each scene observed by 8 depth "
        "cameras (320 x 240) fused into a mesh and 50,000 signed-distance samples; the noisy set adds 2 mm Gaussian depth noise "
        "and 2 % missing pixels to the unseen scenes. Success: the predicted joint trajectory replayed in PyBullet puts the cube "
        "at least 3 cm below the rim inside the opening without touching box, stand or table. TP-CNMP and TP-interp see the true "
        "yaw and gap; NFMP sees only the fused surface; the nearest demo is the training scene whose signed distances are "
        f"closest. Surfaces in mm. {spread}.{cost} Machine: {report['machine']}."
    )
    return "\n".join([
        "## Surface scenes: placement into a tilted box (task D)", "",
        header, "|---|" + "---|---|" * len(sets), *rows, "",
        "| surface (mm) | " + " | ".join(SET_LABELS[s] for s in sets) + " |", "|---|" + "---|" * len(sets), *surface_rows, "",
        caption,
    ])


def _figures(out: Path, task, world, datasets: dict[str, DemonstrationSet], method: Method) -> None:
    """The depth views of one unseen scene, camera pictures with fused and decoded meshes, and trajectories."""
    import matplotlib

    from nfmp.sim.depth_render import render_depth_views
    from nfmp.sim.experts import home_joints

    test = datasets["test"]
    shown = np.unique(np.linspace(0, len(test) - 1, FIGURE_SCENES).round().astype(int))
    folder = out / "figures"
    home = home_joints(task, world.robot)
    colours = matplotlib.colormaps["viridis"]
    task.build(world, test.demos[shown[0]].task_parameters)
    world.robot.reset(task.image_pose(home))
    views = render_depth_views(world.client, task.depth_cameras())
    bounds = task.fusion_bounds()
    # colour the depth range of what lies in the fusion box (box and stand), not of the far floor
    seen = [view.points() for view in views]
    near = np.concatenate([view.depth[view.depth > 0][((p >= bounds[0]) & (p <= bounds[1])).all(axis=1)] for view, p in zip(views, seen)])
    low, high = float(near.min()), float(near.max())
    pictures = [
        np.where(view.depth[..., None] > 0, colours(np.clip((view.depth - low) / (high - low), 0, 1))[..., :3] * 255, 255).astype(np.uint8)
        for view in views
    ]
    save_png(image_grid([pictures[:4], pictures[4:]]), folder / f"{TASK}_depth.png")
    modality = scene_codec(method.dataset.scene_modality)
    steps = method.dataset.trajectory_steps
    prediction = method.predict([test.demos[i].scene for i in shown], test.task_parameter_matrix()[shown], steps)
    decoded = method.reconstructions(prediction)
    camera_row = []
    world.camera = task.camera(192)
    for i in shown:
        task.build(world, test.demos[i].task_parameters)
        world.robot.reset(task.image_pose(home))
        camera_row.append(world.render())
    rows = [camera_row, [modality.preview(test.demos[i].scene) for i in shown], [modality.preview(mesh) for mesh in decoded]]
    save_png(image_grid(rows), folder / f"{TASK}_meshes.png")
    factor, unit = unit_factor(test.units)
    count = min(3, len(shown))
    plot_trajectories(
        folder / f"{TASK}_trajectories.png", prediction.times, prediction.trajectories[:count] * factor,
        test.trajectories(steps)[shown[:count]] * factor, test.joint_names, [test.demos[i].name for i in shown[:count]], unit,
    )


def _runs(out: Path, config, train: DemonstrationSet) -> list[tuple[str, PlannedRun]]:
    """Every run of the benchmark ``config``'s methods that take ``train``'s scenes: (method name, run)."""
    return [
        (name, PlannedRun(f"{TASK} {name} seed {seed}", config.method(name), out / "data" / TASK / "train", len(train), out / "runs" / TASK / name / f"seed_{seed}", seed))
        for name in config.methods
        if METHODS[name].accepts(train.scene_modality)
        for seed in range(1 if METHODS[name].deterministic else config.seeds)
    ]


def planned_runs(out: Path, config, progress: bool = True) -> list[PlannedRun]:
    """The fits :func:`run_surface` (same ``out`` and ``config``) needs and has not made, generating the task's
    sets first, so that a backend can run them in parallel beforehand."""
    train = generated_sets(out, TASK, SETS, config.image_size, progress)["train"]
    return [run for _, run in _runs(out, config, train) if not (run.run_dir / MODEL_FILE).exists()]


def run_surface(out: Path, config, machine: str, device: str = "cpu", progress: bool = True) -> dict:
    """Run (or continue) the surface benchmark in ``out`` (the generalisation benchmark's folder) for the methods
    of the benchmark ``config`` (a :class:`nfmp.eval.benchmark.BenchmarkConfig`, which builds them) that take
    surface scenes (:meth:`nfmp.methods.Method.accepts`), with the surface scores of the first that reconstructs
    scenes; returns its report (``datasets``, ``results``: method -> set -> seed -> scores, ``summary``, surface
    scores, ``table``) and writes the figures. Finished runs and scored sets are reused."""
    from nfmp.sim.tasks import get_task

    task = get_task(TASK)
    datasets = generated_sets(out, TASK, SETS, config.image_size, progress)
    runs = _runs(out, config, datasets["train"])
    methods = list(dict(runs))
    renderer = next((name for name in methods if METHODS[name].renders_scenes), None)
    results: dict = {name: {} for name in methods}
    surface: dict = {}
    world = simulator_world(TASK)
    try:
        fusion = {name: _fusion_scores(task, world, d, out / "data" / TASK / name) for name, d in datasets.items()}
        for name, run in runs:
            method = fit_or_reuse(run.fresh, datasets["train"], run.run_dir, run.seed, device, progress)
            scores = score_sets(method, datasets, TASK, world, run.run_dir)
            for set_name, score in scores.items():
                results[name].setdefault(set_name, {})[f"seed_{run.seed}"] = {**score, "train_seconds": method.training["seconds"]}
            if name == renderer:
                for set_name in list(SETS)[1:]:
                    surface.setdefault(set_name, {})[f"seed_{run.seed}"] = _surface_scores(method, set_name, datasets[set_name], task, world, run.run_dir)
            if progress:
                print(f"{run.label}: " + ", ".join(f"{s} {v['joint_error_deg']:.2f} deg {100 * v['success_rate']:.0f} %" for s, v in scores.items()), flush=True)
        if renderer is not None:
            _figures(out, task, world, datasets, load_method(out / "runs" / TASK / renderer / "seed_0"))
    finally:
        world.close()
    report = {
        "datasets": {name: len(d) for name, d in datasets.items()},
        "seeds": config.seeds,
        "machine": machine,
        "results": results,
        "summary": seed_statistics(results, METRICS),
        "fusion": {name: {k: v for k, v in scores.items() if k != "scenes"} for name, scores in fusion.items()},
        "surface": surface,
        "surface_summary": seed_statistics({"surface": surface}, SURFACE_METRICS)["surface"] if surface else {},
    }
    report["table"] = format_surface_table(report)
    return report
