"""Task B, wall avoidance: move over wall 1, through the gap in wall 2 and over wall 3 to a fixed goal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.sim.robot import RobotConfig
from nfmp.sim.tasks.base import ReplayLog, Scene, Task, TaskParameter, Verdict
from nfmp.sim.world import ROBOT_BASE, TABLE_TOP_Z, Box

GOAL_TOLERANCE = 0.02
"""The tool centre point must end within this distance (m) of the goal."""
WALL_NAMES = ("wall_1", "wall_2", "wall_3")
_WALL_RGBA = ((0.2, 0.45, 0.85, 1.0), (0.15, 0.65, 0.3, 1.0), (0.9, 0.5, 0.1, 1.0))


@dataclass(frozen=True)
class WallAvoidanceConfig:
    """Geometry and expert settings of the wall task (metres; heights relative to the table top).

    The walls stand across the direction of motion (+x, away from the robot), each spanning ``wall_width`` in y.
    Wall 2 has a fixed height and a vertical gap, open at the top, whose centre y is a task parameter. Heights
    above about 0.28 m make the UR10's forearm touch wall 1 or 3 on the expert path, hence the 0.26 m bound.

    Attributes:
        wall_1_bounds: range of wall 1's height.
        gap_bounds: range of the y centre of wall 2's gap.
        wall_3_bounds: range of wall 3's height.
        wall_x: x of the three wall centres.
        wall_thickness: wall thickness along x.
        wall_width: wall extent along y.
        wall_2_height: wall 2's fixed height.
        gap_width: width of wall 2's gap along y (the gripper is 156 mm wide along y).
        clearance: tool centre point height above a wall top while over it.
        pass_height: tool centre point height while going through the gap.
        standoff: x distance from a wall centre where the tool may go below the wall top (half the wall,
            half the gripper's 84 mm depth along x, and a margin).
        start: tool centre point (fingertips) of the home pose.
        goal: where the motion must end.
        goal_tolerance: :data:`GOAL_TOLERANCE`.
    """

    wall_1_bounds: tuple[float, float] = (0.05, 0.26)
    gap_bounds: tuple[float, float] = (-0.15, 0.15)
    wall_3_bounds: tuple[float, float] = (0.05, 0.26)
    wall_x: tuple[float, float, float] = (0.46, 0.68, 0.90)
    wall_thickness: float = 0.04
    wall_width: float = 0.80
    wall_2_height: float = 0.25
    gap_width: float = 0.22
    clearance: float = 0.06
    pass_height: float = 0.08
    standoff: float = 0.09
    start: tuple[float, float, float] = (0.32, 0.0, 0.12)
    goal: tuple[float, float, float] = (1.10, 0.0, 0.06)
    goal_tolerance: float = GOAL_TOLERANCE


class WallAvoidance(Task):
    """Task B of the paper. Parameters: ``wall_1_height``, ``gap_y`` (wall 2's gap centre), ``wall_3_height``."""

    name = "wall-avoidance"

    def __init__(self, config: WallAvoidanceConfig | None = None) -> None:
        self.config = config or WallAvoidanceConfig()
        c = self.config
        self.parameters = (
            TaskParameter("wall_1_height", *c.wall_1_bounds, "m", "height of wall 1 (nearest the robot)", buildable=(0.01, 0.5)),
            TaskParameter("gap_y", *c.gap_bounds, "m", "sideways position of the gap in wall 2", buildable=(-0.45, 0.45)),
            TaskParameter("wall_3_height", *c.wall_3_bounds, "m", "height of wall 3 (nearest the goal)", buildable=(0.01, 0.5)),
        )

    def robot_config(self) -> RobotConfig:
        return RobotConfig(base_position=ROBOT_BASE)

    def start_position(self) -> np.ndarray:
        return np.add(self.config.start, (0.0, 0.0, TABLE_TOP_Z))

    def goal_position(self) -> np.ndarray:
        """The goal ``(3,)`` m in the world frame."""
        return np.add(self.config.goal, (0.0, 0.0, TABLE_TOP_Z))

    def build(self, world, parameters: dict[str, float]) -> Scene:
        c = self.config
        world.clear_objects()
        half = c.wall_width / 2
        gap_low, gap_high = parameters["gap_y"] - c.gap_width / 2, parameters["gap_y"] + c.gap_width / 2
        shapes = (
            (_wall(-half, half, parameters["wall_1_height"], c.wall_thickness),),
            (
                _wall(-half, gap_low, c.wall_2_height, c.wall_thickness),
                _wall(gap_high, half, c.wall_2_height, c.wall_thickness),
            ),
            (_wall(-half, half, parameters["wall_3_height"], c.wall_thickness),),
        )
        bodies = {
            name: world.add_object(boxes, rgba, (x, 0.0, TABLE_TOP_Z))
            for name, boxes, rgba, x in zip(WALL_NAMES, shapes, _WALL_RGBA, c.wall_x)
        }
        world.add_marker((0.08, 0.08, 0.002), (0.1, 0.8, 0.2, 1.0), (c.goal[0], c.goal[1], TABLE_TOP_Z + 0.001))
        return Scene(parameters=dict(parameters), bodies=bodies)

    def waypoints(self, parameters: dict[str, float], mode: str = "") -> np.ndarray:
        c = self.config
        x1, x2, x3 = c.wall_x
        d = c.standoff
        over_1 = parameters["wall_1_height"] + c.clearance
        over_3 = parameters["wall_3_height"] + c.clearance
        gap = parameters["gap_y"]
        points = [
            (x1 - d, 0.0, over_1),
            (x1 + d, 0.0, over_1),
            (x2 - d, gap, c.pass_height),
            (x2 + d, gap, c.pass_height),
            (x3 - d, 0.0, over_3),
            (x3 + d, 0.0, over_3),
        ]
        inner = np.array(points) + (0.0, 0.0, TABLE_TOP_Z)
        return np.vstack([self.start_position(), inner, self.goal_position()])

    def judge(self, scene: Scene, log: ReplayLog) -> Verdict:
        c = self.config
        reasons = self.contact_failures(log, list(WALL_NAMES), None)
        miss = float(np.linalg.norm(log.final_tcp - self.goal_position()))
        if miss > c.goal_tolerance:
            reasons.append(f"ends {1000 * miss:.0f} mm from the goal (tolerance {1000 * c.goal_tolerance:.0f} mm)")
        details = {"goal_error_mm": 1000 * miss} | {f"{n}_contact_steps": float(log.contact_steps[n]) for n in WALL_NAMES}
        return Verdict(success=not reasons, reasons=reasons, details=details)


def _wall(y_low: float, y_high: float, height: float, thickness: float) -> Box:
    """A wall slab spanning ``[y_low, y_high]``, standing on the table, centred on x = 0 of its object."""
    return Box((thickness, y_high - y_low, height), (0.0, (y_low + y_high) / 2, height / 2))
