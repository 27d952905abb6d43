"""Generating nfmp datasets from the simulator: scenes on a grid, drawn at random, a set the task names, or the
consecutive frames of a scene that moves (a sequence, for re-planning).

For every scene: build it (with distractor objects if asked), observe it with the robot in the task's image pose
(an ``rgb`` task: the scene camera's image; an ``sdf`` task: depth images from the task's depth cameras, fused into
a mesh and sampled as signed distances, :mod:`nfmp.codecs.fusion`), plan the expert's 100-step motion in each of
the task's modes (joint angles, or tool centre point positions for a position task), replay each with physics and
refuse to save any unless it succeeds.
"""

from __future__ import annotations

import dataclasses
import os
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from nfmp.codecs.depth import write_cameras
from nfmp.codecs.fusion import FusionConfig, fuse_scene
from nfmp.data import Demonstration, DemonstrationSet, Trajectory, check_dataset_folder, write_dataset
from nfmp.errors import ConfigError
from nfmp.kinematics import RobotDescription
from nfmp.safety import STEP_ROWS
from nfmp.sim import assets
from nfmp.sim.camera import DEFAULT_IMAGE_SIZE, DEFAULT_SUPERSAMPLING, check_supersampling
from nfmp.sim.execute import EXECUTION_TIME, judged_replay, thresholds
from nfmp.sim.experts import TRAJECTORY_STEPS, ExpertError, home_joints, plan_expert
from nfmp.sim.perturb import CLUTTER_STREAM, Perturbations, finish_image, perturbed_camera, perturbed_pose, place_clutter, pose_jitter, recolour
from nfmp.sim.robot import ARM_JOINT_NAMES, TCP_LINK, arm_joint_limits, kinematic_urdf
from nfmp.sim.tasks import Scene, Task, get_task
from nfmp.sim.world import World

MAX_IMAGE_SIZE = 1024


MAX_TCP_SPEED = 1.0
"""Largest tool speed (m/s) a position trajectory may ask for (``max_joint_step`` of position datasets)."""
POSITION_NAMES = ("tcp_x", "tcp_y", "tcp_z")


def scene_parameters(
    task: Task,
    grid: int | None = None,
    random: int | None = None,
    seed: int = 0,
    named: str | None = None,
    sequence: int | None = None,
    step_mm: float | None = None,
    scenes: list[dict[str, float]] | None = None,
) -> list[dict[str, float]]:
    """The scenes to generate: a ``grid`` (``grid**m`` scenes), ``random`` uniform draws, the task's ``named``
    set (:meth:`~nfmp.sim.tasks.Task.named_sets`), a ``sequence`` of frames whose parameters move ``step_mm``
    per frame (:meth:`~nfmp.sim.tasks.Task.sequence`) or the given ``scenes`` (task parameters), exactly one of them."""
    if sum(option is not None for option in (grid, random, named, sequence, scenes)) != 1:
        raise ConfigError("give exactly one of a grid size, a number of random scenes, a named scene set, a sequence length or the scenes' parameters")
    if scenes is not None:
        if not scenes:
            raise ConfigError("the list of scenes to generate is empty")
        return list(scenes)
    if (sequence is None) != (step_mm is None):
        raise ConfigError("a sequence needs both its number of frames and its step in mm, and only a sequence takes a step")
    if sequence is not None:
        return task.sequence(sequence, step_mm / 1000.0, seed)
    if named is not None:
        sets = task.named_sets()
        if named not in sets:
            raise ConfigError(f"task {task.name!r} names the scene sets {sorted(sets) or 'none'}, not {named!r}")
        return sets[named]
    return task.grid(grid) if grid is not None else task.sample(random, seed)


def generate_dataset(
    task_name: str,
    grid: int | None = 3,
    random: int | None = None,
    seed: int = 0,
    image_size: int = DEFAULT_IMAGE_SIZE,
    *,
    supersampling: int = DEFAULT_SUPERSAMPLING,
    named: str | None = None,
    sequence: int | None = None,
    step_mm: float | None = None,
    scenes: list[dict[str, float]] | None = None,
    outside_range: bool = False,
    distractors: int = 0,
    depth_noise_mm: float = 0.0,
    depth_dropout: float = 0.0,
    perturbations: Perturbations | None = None,
    depth_views: dict[str, list] | None = None,
    world: World | None = None,
    progress: bool = False,
) -> DemonstrationSet:
    """Generate a dataset of expert demonstrations.

    Args:
        task_name: ``peg-in-hole`` or ``wall-avoidance``.
        grid: G evenly spaced values per parameter between its bounds (3: training grid; 4, 5: test grids).
        random: instead of a grid, this many scenes drawn uniformly inside the bounds (pass ``grid=None``).
        seed: seed of the random draws and of the distractors (recorded in the metadata).
        image_size: side of the square RGB scene images in pixels (``rgb`` tasks).
        supersampling: rays per pixel side of the scene camera, averaged (:data:`nfmp.sim.camera.DEFAULT_SUPERSAMPLING`;
            1: one per pixel, as datasets generated before 2026-12-24); recorded in ``metadata["camera"]``.
        named: instead of a grid, a scene set the task names (``test`` of ``pick-place-wall``; pass ``grid=None``).
        sequence: instead of a grid, this many consecutive frames (demos in frame order) of a scene whose task
            parameters walk ``step_mm`` per frame inside the bounds, drawn from ``seed`` (pass ``grid=None``).
        step_mm: the step of a ``sequence``, mm per frame over all task parameters (peg-in-hole: the box moves).
        scenes: instead of a grid, these scenes' task parameters (pass ``grid=None``).
        outside_range: accept parameters past the task's bounds (probe scenes for the out-of-distribution flag,
            up to what the simulator can build, :attr:`~nfmp.sim.tasks.base.TaskParameter.buildable`): the
            dataset is written even where the expert's motion fails there, each failure recorded in
            ``metadata["expert_failures"]`` (a scene the expert cannot even plan is refused); the dataset's bounds
            stay the task's.
        distractors: objects the task does not involve added to every scene (placed by the task where no expert
            path touches them; recorded in ``metadata["distractor_objects"]`` so that a replay rebuilds them).
        depth_noise_mm: Gaussian noise (standard deviation, mm) on every depth pixel of an ``sdf`` task, and
        depth_dropout: the share of its depth pixels left without a measurement; both drawn from ``seed`` and the
            scene's index, closer to a real sensor than the exact render.
        perturbations: what a real camera adds (:mod:`nfmp.sim.perturb`: light, camera pose, image noise and
            JPEG, colours, clutter; depth noise, edge dropout and pose error), drawn per scene from ``seed`` and
            its index; recorded in ``metadata["perturbations"]`` (levels and units) and
            ``metadata["perturbed_scenes"]`` (what each scene drew). One the task cannot apply is refused first.
        depth_views: a dict to fill with each demo's depth views (``{name: [DepthView, ...]}``, ``sdf`` tasks), what
            was fused into its scene (:func:`generate` writes them for ``nfmp fuse``).
        world: a world built for this task to reuse (its camera's image size is overridden).
        progress: show a tqdm progress bar.

    Returns:
        A validated :class:`~nfmp.data.DemonstrationSet`: scenes ``(H, W, 3)`` uint8 images (or
        :class:`~nfmp.scenes.SurfaceSamples` with their fused mesh for an ``sdf`` task), per scene one trajectory
        per task mode, ``(100, 6)`` rad (or ``(100, 3)`` m for a position task) on ``linspace(0, 1, 100)``, each
        demo's task parameters and the bounds.

    Raises:
        ConfigError: unknown task, bad grid size, bad image size or supersampling, a perturbation the task cannot apply.
        ExpertError: the expert failed in some scene (IK out of reach, or its replay did not succeed).
    """
    task = get_task(task_name)
    if isinstance(image_size, bool) or not isinstance(image_size, (int, np.integer)) or not 16 <= image_size <= MAX_IMAGE_SIZE:
        raise ConfigError(f"image size must be an integer from 16 to {MAX_IMAGE_SIZE} pixels, got {image_size!r}")
    supersampling = check_supersampling(supersampling, image_size)
    if isinstance(distractors, bool) or not isinstance(distractors, (int, np.integer)) or distractors < 0:
        raise ConfigError(f"the number of distractors must be a whole number >= 0, got {distractors!r}")
    if not (np.isfinite(depth_noise_mm) and depth_noise_mm >= 0 and 0 <= depth_dropout < 1):
        raise ConfigError(f"depth noise must be >= 0 mm and depth dropout in [0, 1), got {depth_noise_mm} and {depth_dropout}")
    perturbations = perturbations or Perturbations()
    perturbations.check_task(task)
    if depth_noise_mm > 0 and perturbations.depth_noise > 0:
        raise ConfigError("--perturb depth-noise= and --depth-noise both set the depth noise; give one of them")
    depth_noise_mm = depth_noise_mm or perturbations.depth_noise
    scenes = [task.validate(p, outside_range) for p in scene_parameters(task, grid, random, seed, named, sequence, step_mm, scenes)]
    rng = np.random.default_rng(seed)
    extras = [task.distractors(p, distractors, rng) if distractors else [] for p in scenes]
    camera = dataclasses.replace(task.camera(int(image_size)), supersampling=supersampling)
    own_world = world is None
    world = world or World(task.robot_config(), camera)
    world.camera = camera
    drawn: dict[str, dict] = {}
    try:
        items = enumerate(zip(scenes, extras))
        if progress:
            from tqdm import tqdm

            items = tqdm(items, total=len(scenes), desc=f"generate {task.name}", unit="demo")
        home = home_joints(task, world.robot)
        observe = _observer(task, world, depth_noise_mm, depth_dropout, seed, perturbations, drawn, depth_views)
        failures: dict[str, list[str]] = {}
        demos = []
        for index, (parameters, extra) in items:
            name = f"demo_{index:03d}"
            if perturbations.clutter:
                built = task.build_with(world, parameters, extra)
                rng = perturbations.rng(seed, index, CLUTTER_STREAM)
                extra = extras[index] = extra + place_clutter(task, world, parameters, list(built.bodies.values()), perturbations.clutter, rng, camera)
            demos.append(_demo(task, world, home, name, parameters, extra, observe, failures if outside_range else None))
    finally:
        if perturbations.colour:
            recolour(world, [], None)
        world.camera = camera
        if own_world:
            world.close()
    metadata = {
        "generator": "nfmp.sim",
        "grid": grid,
        "random": random,
        "named": named,
        "sequence": sequence,
        "step_mm": step_mm,
        "seed": seed,
        "outside_range": bool(outside_range),
        "distractors": int(distractors),
        "modes": list(task.modes),
        "image_size": int(image_size),
        "trajectory_steps": TRAJECTORY_STEPS,
        "camera": camera.to_dict(),
        "task_config": {k: v for k, v in vars(task.config).items()},
        "success_thresholds": thresholds(task),
        "versions": {
            name: assets.package_version(name)
            for name in ("nfmp", "pybullet", "example-robot-data", "airo-models", "numpy")
        }
        | {"python": platform.python_version()},
    }
    if task.scene_modality == "sdf":
        metadata["depth_cameras"] = [camera.to_dict(f"view_{k}") for k, camera in enumerate(task.depth_cameras())]
        metadata["fusion"] = dataclasses.asdict(FusionConfig())
        metadata["depth_noise_mm"], metadata["depth_dropout"] = float(depth_noise_mm), float(depth_dropout)
    if outside_range:
        metadata["expert_failures"] = failures
    if perturbations.active:
        metadata["perturbations"] = perturbations.to_dict()
        metadata["perturbed_scenes"] = drawn
    if any(extras):
        metadata["distractor_objects"] = {demo.name: [item.to_dict() for item in extra] for demo, extra in zip(demos, extras)}
    robot = None
    if task.motion_space == "position":
        names, units, limits = list(POSITION_NAMES), "m", task.workspace()
        step = MAX_TCP_SPEED * EXECUTION_TIME / (STEP_ROWS - 1)
    else:
        names, units = list(ARM_JOINT_NAMES), "rad"
        robot = RobotDescription(kinematic_urdf(task.robot_config()), TCP_LINK, f"{task.name} robot")
        limits, velocities = arm_joint_limits()
        # the slowest joint's speed limit over one step of a 100-row trajectory replayed in EXECUTION_TIME seconds
        step = min(velocities.values()) * EXECUTION_TIME / (STEP_ROWS - 1)
    return DemonstrationSet(
        task=task.name,
        scene_modality=task.scene_modality,
        joint_names=names,
        units=units,
        demos=demos,
        task_parameter_bounds=task.bounds(),
        metadata=metadata,
        joint_limits=limits,
        max_joint_step=step,
        robot=robot,
    )


def _observer(
    task: Task,
    world: World,
    noise_mm: float,
    dropout: float,
    seed: int,
    perturbations: Perturbations,
    drawn: dict[str, dict],
    keep: dict[str, list] | None = None,
) -> Callable[[str, Scene], Any]:
    """``(demo name, its built scene) -> observation`` of the scene built in ``world`` now, in the task's scene
    modality, with ``perturbations`` drawn for it (what it drew goes into ``drawn[name]``; ``keep``: a dict that
    receives each demo's depth views)."""
    def draw(name: str) -> tuple[Any, np.random.Generator]:
        rng = perturbations.rng(seed, int(name.rsplit("_", 1)[-1]))
        scene = perturbations.draw(rng)
        if perturbations.active:
            drawn[name] = scene.to_dict()
        return scene, rng

    if task.scene_modality == "rgb":
        camera = world.camera

        def observe_image(name: str, built: Scene) -> np.ndarray:
            if not perturbations.active:
                return world.render()
            scene, _ = draw(name)
            if perturbations.colour:
                recolour(world, list(built.bodies.values()), scene)
            world.camera = perturbed_camera(camera, scene)
            try:
                return finish_image(world.render(), perturbations, scene)
            finally:
                world.camera = camera

        return observe_image
    from nfmp.sim.depth_render import render_depth_views

    cameras, bounds = task.depth_cameras(), task.fusion_bounds()

    def observe(name: str, built: Scene) -> Any:
        rng = np.random.default_rng([seed, int(name.rsplit("_", 1)[-1])])
        recorded = cameras
        if perturbations.depth_pose:
            _, pose_rng = draw(name)
            jitters = [pose_jitter(pose_rng, perturbations.depth_pose) for _ in cameras]
            recorded = [dataclasses.replace(c, camera_to_world=perturbed_pose(c.camera_to_world, *jitter)) for c, jitter in zip(cameras, jitters)]
            drawn[name] = {"depth_pose_shift_mm": [float(1000 * np.linalg.norm(shift)) for shift, _ in jitters], "depth_pose_turn_deg": [float(np.degrees(np.linalg.norm(turn))) for _, turn in jitters]}
        views = render_depth_views(world.client, cameras, noise_mm=noise_mm, dropout=dropout, rng=rng, edge_dropout=perturbations.depth_edge, recorded=recorded)
        if keep is not None:
            keep[name] = views
        return fuse_scene(views, bounds, FusionConfig())

    return observe


def _demo(
    task: Task,
    world: World,
    home: np.ndarray,
    name: str,
    parameters: dict[str, float],
    distractors: list,
    observe: Callable[[str, Scene], Any],
    failures: dict[str, list[str]] | None = None,
) -> Demonstration:
    """The demo ``name`` of the scene ``parameters``; an expert motion that fails raises :class:`ExpertError`, or
    with ``failures`` (probe scenes past the range) is kept and its reasons recorded there under ``name``."""
    built = task.build_with(world, parameters, distractors)
    world.robot.reset(task.image_pose(home))
    image = observe(name, built)
    trajectories = []
    for mode in task.modes:
        around = f" ({mode})" if mode else ""
        try:
            motion = plan_expert(task, world.robot, parameters, mode=mode)
        except ExpertError as err:
            raise ExpertError(f"{task.name} {parameters}: the expert cannot plan a motion{around} in this scene: {err}") from None
        # replay the planned joints: for a position task execute_scene would solve the same IK again
        result = judged_replay(task, world, name, task.build_with(world, parameters, distractors), motion.trajectory)
        if not result.success and failures is not None:
            failures.setdefault(name, []).extend(f"{mode or 'expert'}: {reason}" for reason in result.reasons)
        elif not result.success:
            raise ExpertError(f"{task.name} {parameters}: the expert's own trajectory{around} fails: {'; '.join(result.reasons)}")
        trajectories.append(Trajectory(motion.tcp_path if task.motion_space == "position" else motion.trajectory))
    return Demonstration(name=name, scene=image, trajectories=trajectories, task_parameters=parameters)


def generate(
    task_name: str, out_dir: str | os.PathLike, overwrite: bool = False, depth_views_dir: str | os.PathLike | None = None, **options
) -> DemonstrationSet:
    """:func:`generate_dataset` with ``options``, then write the dataset to ``out_dir`` atomically (a non-empty
    ``out_dir`` is refused unless ``overwrite``, see :func:`nfmp.data.write_dataset`); returns the dataset.
    ``depth_views_dir`` (an ``sdf`` task): also write each demo's depth images and their ``cameras.json`` (with
    the fusion box) into ``depth_views_dir/<demo>``, a folder ``nfmp fuse`` reads."""
    check_dataset_folder(out_dir, overwrite)  # before the generation, not after it
    views: dict[str, list] | None = None
    if depth_views_dir is not None:
        if get_task(task_name).scene_modality != "sdf":
            raise ConfigError(f"task {task_name!r} observes its scenes with an RGB camera; only a surface task (tilted-box) has depth views")
        check_dataset_folder(depth_views_dir, overwrite)
        views = {}
    dataset = generate_dataset(task_name, depth_views=views, **options)
    write_dataset(dataset, out_dir, overwrite=overwrite)
    if views is not None:
        bounds = get_task(task_name).fusion_bounds()
        for name, demo_views in views.items():
            write_cameras(demo_views, bounds, Path(depth_views_dir) / name)
    return dataset
