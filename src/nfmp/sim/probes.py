"""Scenes a trained model should or should not accept, for measuring an out-of-distribution flag.

- :func:`beyond_range`: the task parameters of scenes with one parameter a given share of its range beyond its
  bounds, for ``generate_dataset(..., outside_range=True)`` (every task, every scene modality, with the expert).
- :func:`distractor_scenes`: in-range scenes with small objects the task does not involve (cubes of 3-5 cm in
  colours of their own) on free table space. The motion is still the in-range one.

:func:`distractor_scenes` makes images only, with no expert planned.
"""

from __future__ import annotations

import numpy as np

from nfmp.errors import ConfigError
from nfmp.sim.camera import CameraConfig
from nfmp.sim.experts import home_joints
from nfmp.sim.tasks import get_task
from nfmp.sim.tasks.base import Task
from nfmp.sim.world import TABLE_TOP_Z, Box, World


def beyond_range(task_name: str, parameter: str, fraction: float, count: int, seed: int = 0) -> list[dict[str, float]]:
    """``count`` scenes' task parameters, uniform inside the bounds except ``parameter``, which lies ``fraction``
    of its range beyond them (a ``-`` before its name: below the low bound, else above the high one; a whole-number
    parameter rounded outwards), for :meth:`~nfmp.sim.tasks.Task.validate` ``outside_range`` (e.g.
    ``generate_dataset(..., scenes=..., outside_range=True)``); a :class:`ConfigError` where that lies beyond what
    the simulator can build."""
    task, rng = get_task(task_name), np.random.default_rng(seed)
    below, name = parameter.startswith("-"), parameter.lstrip("+-")
    known = {p.name: p for p in task.parameters}
    if name not in known:
        raise ConfigError(f"task {task.name!r} has the parameters {sorted(known)}, not {name!r}")
    spec = known[name]
    value = spec.low - fraction * (spec.high - spec.low) if below else spec.high + fraction * (spec.high - spec.low)
    if spec.integer:
        value = float(np.floor(value) if below else np.ceil(value))
    if not spec.buildable[0] <= value <= spec.buildable[1]:
        raise ConfigError(f"task {task.name!r}: {name} = {value:g} {spec.unit} is beyond what the simulator can build {list(spec.buildable)}")
    scenes = task.sample(count, int(rng.integers(2**31)))
    return [scene | {name: value} for scene in scenes]


def distractor_scenes(
    task_name: str, count: int, seed: int = 0, image_size: int = 128, distractors: int = 2
) -> tuple[list[np.ndarray], list[dict]]:
    """``count`` images of in-range scenes (uniform in the bounds) with ``distractors`` small cubes each, and the
    task parameters."""
    task, rng = get_task(task_name), np.random.default_rng(seed)
    parameters = task.sample(count, int(rng.integers(2**31)))
    cubes = [[_distractor(task, p, rng) for _ in range(distractors)] for p in parameters]
    return _render(task, parameters, image_size, cubes), parameters


def _distractor(task: Task, parameters: dict[str, float], rng: np.random.Generator) -> tuple[float, tuple, tuple]:
    """A cube (side, centre, rgba) on free table space in front of the robot, away from the task's objects."""
    side = rng.uniform(0.03, 0.05)
    rgba = (*rng.choice([(0.2, 0.3, 0.9), (0.1, 0.7, 0.8), (0.9, 0.9, 0.9), (0.6, 0.2, 0.7)]), 1.0)
    while True:
        x, y = rng.uniform(0.35, 1.05), rng.uniform(-0.45, 0.45)
        if task.name == "peg-in-hole":
            clear = max(abs(x - parameters["x"]), abs(y - parameters["y"])) > 0.14
        else:  # between the walls, clear of them and of the goal
            clear = all(abs(x - wall) > 0.06 for wall in task.config.wall_x) and np.hypot(x - task.config.goal[0], y - task.config.goal[1]) > 0.12
        if clear:
            return side, (x, y, TABLE_TOP_Z), rgba


def _render(task: Task, parameters: list[dict], image_size: int, cubes: list[list]) -> list[np.ndarray]:
    with World(task.robot_config(), CameraConfig(image_size=image_size)) as world:
        home = home_joints(task, world.robot)
        images = []
        for scene, extra in zip(parameters, cubes):
            task.build(world, scene)
            for side, position, rgba in extra:
                world.add_object((Box((side, side, side), (0.0, 0.0, side / 2)),), rgba, position)
            world.robot.reset(home)
            images.append(world.render())
        return images
