"""Generating nfmp datasets from the simulator: scenes on a grid or drawn at random, one expert demo each.

For every scene: build it, render the scene camera's RGB image with the robot at home, plan the expert's
100 x 6 joint trajectory, replay it with physics and refuse to save it unless it succeeds.
"""

from __future__ import annotations

import os
import platform

import numpy as np

from nfmp.data import Demonstration, DemonstrationSet, Trajectory, check_dataset_folder, write_dataset
from nfmp.errors import ConfigError
from nfmp.safety import STEP_ROWS
from nfmp.sim import assets
from nfmp.sim.camera import DEFAULT_IMAGE_SIZE, CameraConfig
from nfmp.sim.execute import EXECUTION_TIME, execute_scene, thresholds
from nfmp.sim.experts import TRAJECTORY_STEPS, ExpertError, home_joints, plan_expert
from nfmp.sim.robot import ARM_JOINT_NAMES, arm_joint_limits
from nfmp.sim.tasks import Task, get_task
from nfmp.sim.world import World

MAX_IMAGE_SIZE = 1024


def scene_parameters(task: Task, grid: int | None = None, random: int | None = None, seed: int = 0) -> list[dict[str, float]]:
    """The scenes to generate: a ``grid`` (``grid**m`` scenes) or ``random`` uniform draws, exactly one of them."""
    if (grid is None) == (random is None):
        raise ConfigError("give exactly one of a grid size or a number of random scenes")
    return task.grid(grid) if grid is not None else task.sample(random, seed)


def generate_dataset(
    task_name: str,
    grid: int | None = 3,
    random: int | None = None,
    seed: int = 0,
    image_size: int = DEFAULT_IMAGE_SIZE,
    *,
    world: World | None = None,
    progress: bool = False,
) -> DemonstrationSet:
    """Generate a dataset of expert demonstrations.

    Args:
        task_name: ``peg-in-hole`` or ``wall-avoidance``.
        grid: G evenly spaced values per parameter between its bounds (3: training grid; 4, 5: test grids).
        random: instead of a grid, this many scenes drawn uniformly inside the bounds (pass ``grid=None``).
        seed: seed of the random draws (recorded in the metadata).
        image_size: side of the square RGB scene images in pixels.
        world: a world built for this task to reuse (its camera's image size is overridden).
        progress: show a tqdm progress bar.

    Returns:
        A validated :class:`~nfmp.data.DemonstrationSet`: scenes ``(N, H, W, 3)`` uint8, trajectories
        ``(100, 6)`` rad on ``linspace(0, 1, 100)``, each demo's task parameters and the bounds.

    Raises:
        ConfigError: unknown task, bad grid size, bad image size.
        ExpertError: the expert failed in some scene (IK out of reach, or its replay did not succeed).
    """
    task = get_task(task_name)
    if isinstance(image_size, bool) or not isinstance(image_size, (int, np.integer)) or not 16 <= image_size <= MAX_IMAGE_SIZE:
        raise ConfigError(f"image size must be an integer from 16 to {MAX_IMAGE_SIZE} pixels, got {image_size!r}")
    scenes = scene_parameters(task, grid, random, seed)
    camera = CameraConfig(image_size=int(image_size))
    own_world = world is None
    world = world or World(task.robot_config(), camera)
    world.camera = camera
    try:
        items = enumerate(scenes)
        if progress:
            from tqdm import tqdm

            items = tqdm(items, total=len(scenes), desc=f"generate {task.name}", unit="demo")
        home = home_joints(task, world.robot)
        demos = [_demo(task, world, home, f"demo_{index:03d}", parameters) for index, parameters in items]
    finally:
        if own_world:
            world.close()
    metadata = {
        "generator": "nfmp.sim",
        "grid": grid,
        "random": random,
        "seed": seed,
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
    positions, velocities = arm_joint_limits()
    return DemonstrationSet(
        task=task.name,
        scene_modality="rgb",
        joint_names=list(ARM_JOINT_NAMES),
        units="rad",
        demos=demos,
        task_parameter_bounds=task.bounds(),
        metadata=metadata,
        joint_limits=positions,
        # the slowest joint's speed limit over one step of a 100-row trajectory replayed in EXECUTION_TIME seconds
        max_joint_step=min(velocities.values()) * EXECUTION_TIME / (STEP_ROWS - 1),
    )


def _demo(task: Task, world: World, home: np.ndarray, name: str, parameters: dict[str, float]) -> Demonstration:
    parameters = task.validate(parameters)
    task.build(world, parameters)
    world.robot.reset(home)
    image = world.render()
    motion = plan_expert(task, world.robot, parameters)
    result = execute_scene(task, world, name, parameters, motion.trajectory)
    if not result.success:
        raise ExpertError(f"{task.name} {parameters}: the expert's own trajectory fails: {'; '.join(result.reasons)}")
    return Demonstration(name=name, scene=image, trajectories=[Trajectory(motion.trajectory)], task_parameters=parameters)


def generate(task_name: str, out_dir: str | os.PathLike, overwrite: bool = False, **options) -> DemonstrationSet:
    """:func:`generate_dataset` with ``options``, then write the dataset to ``out_dir`` atomically (a non-empty
    ``out_dir`` is refused unless ``overwrite``, see :func:`nfmp.data.write_dataset`); returns the dataset."""
    check_dataset_folder(out_dir, overwrite)  # before the generation, not after it
    dataset = generate_dataset(task_name, **options)
    write_dataset(dataset, out_dir, overwrite=overwrite)
    return dataset
