"""The simulated tasks, by name: ``peg-in-hole`` (paper's A), ``wall-avoidance`` (B), ``pick-place-wall`` (C),
``tilted-box`` (D)."""

from __future__ import annotations

from nfmp.errors import ConfigError
from nfmp.sim.tasks.base import Distractor, ReplayLog, Scene, Task, TaskParameter, Verdict
from nfmp.sim.tasks.peg_in_hole import PegInHole, PegInHoleConfig
from nfmp.sim.tasks.pick_place_wall import PickPlaceWall, PickPlaceWallConfig
from nfmp.sim.tasks.tilted_box import TiltedBox, TiltedBoxConfig
from nfmp.sim.tasks.wall_avoidance import WallAvoidance, WallAvoidanceConfig

TASKS: dict[str, type[Task]] = {
    PegInHole.name: PegInHole,
    WallAvoidance.name: WallAvoidance,
    PickPlaceWall.name: PickPlaceWall,
    TiltedBox.name: TiltedBox,
}


def get_task(name: str) -> Task:
    """The task called ``name`` with its default configuration; :class:`ConfigError` for an unknown name."""
    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")
    return TASKS[name]()


__all__ = [
    "TASKS",
    "Distractor",
    "PegInHole",
    "PegInHoleConfig",
    "PickPlaceWall",
    "PickPlaceWallConfig",
    "ReplayLog",
    "Scene",
    "Task",
    "TaskParameter",
    "TiltedBox",
    "TiltedBoxConfig",
    "Verdict",
    "WallAvoidance",
    "WallAvoidanceConfig",
    "get_task",
]
