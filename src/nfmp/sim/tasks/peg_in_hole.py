"""Task A, peg-in-hole: insert a held square peg into the slot of a box placed at (x, y) on the table."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.sim.robot import FINGERTIP_OFFSET, HeldObject, RobotConfig
from nfmp.sim.tasks.base import ReplayLog, Scene, Task, TaskParameter, Verdict
from nfmp.sim.world import ROBOT_BASE, TABLE_TOP_Z, Box

BOX_FORCE_LIMIT = 5.0
"""Largest allowed total normal force (N) between robot/peg and the box at any physics step."""
MIN_INSERTION_DEPTH = 0.03
"""The peg tip must end at least this far (m) below the box rim, inside the slot's footprint."""


@dataclass(frozen=True)
class PegInHoleConfig:
    """Geometry and expert settings of the peg-in-hole task (lengths in metres, relative to the table top).

    Attributes:
        x_bounds: range of the box centre x (distance from the robot base).
        y_bounds: range of the box centre y (sideways).
        box_size: outer side of the square box.
        box_height: box height (its rim above the table).
        slot_width: side of the square slot through the box top.
        floor: thickness of the slot's floor.
        peg_width: side of the square peg (7.5 mm clearance each side in the default slot).
        peg_length: length of the peg.
        peg_protrusion: how far the peg tip sticks out beyond the fingertips.
        finger_angle: scripted ``finger_joint`` angle (rad) that closes the pads on the peg.
        start: tool centre point (peg tip) of the home pose, ``(3,)`` above the table top.
        approach_height: peg tip height above the rim before the straight descent.
        final_gap: the peg tip's height above the slot floor at the end.
        force_limit: :data:`BOX_FORCE_LIMIT`.
        min_depth: :data:`MIN_INSERTION_DEPTH`.
    """

    x_bounds: tuple[float, float] = (0.55, 0.85)
    y_bounds: tuple[float, float] = (-0.20, 0.20)
    box_size: float = 0.16
    box_height: float = 0.10
    slot_width: float = 0.045
    floor: float = 0.02
    peg_width: float = 0.03
    peg_length: float = 0.12
    peg_protrusion: float = 0.082
    finger_angle: float = 0.55
    start: tuple[float, float, float] = (0.40, 0.0, 0.40)
    approach_height: float = 0.10
    final_gap: float = 0.01
    force_limit: float = BOX_FORCE_LIMIT
    min_depth: float = MIN_INSERTION_DEPTH


class PegInHole(Task):
    """Task A of the paper. Parameters ``x``, ``y``: the box centre on the table (m, world frame)."""

    name = "peg-in-hole"

    def __init__(self, config: PegInHoleConfig | None = None) -> None:
        self.config = config or PegInHoleConfig()
        c = self.config
        self.parameters = (
            TaskParameter("x", *c.x_bounds, "m", "box centre x (away from the robot)", buildable=(0.35, 1.15)),
            TaskParameter("y", *c.y_bounds, "m", "box centre y (sideways)", buildable=(-0.5, 0.5)),
        )
        self._box = _slotted_box(c.box_size, c.box_height, c.slot_width, c.floor)

    def robot_config(self) -> RobotConfig:
        c = self.config
        tip = FINGERTIP_OFFSET + c.peg_protrusion
        peg = HeldObject(
            name="peg",
            size=(c.peg_width, c.peg_width, c.peg_length),
            centre=(0.0, 0.0, tip - c.peg_length / 2),
            rgba=(0.95, 0.78, 0.1, 1.0),
        )
        return RobotConfig(base_position=ROBOT_BASE, tcp_offset=tip, finger_angle=c.finger_angle, held=(peg,))

    def start_position(self) -> np.ndarray:
        return np.add(self.config.start, (0.0, 0.0, TABLE_TOP_Z))

    def build(self, world, parameters: dict[str, float]) -> Scene:
        world.clear_objects()
        box = world.add_object(self._box, (0.85, 0.12, 0.12, 1.0), (parameters["x"], parameters["y"], TABLE_TOP_Z))
        return Scene(parameters=dict(parameters), bodies={"box": box})

    def waypoints(self, parameters: dict[str, float], mode: str = "") -> np.ndarray:
        c = self.config
        x, y = parameters["x"], parameters["y"]
        above = TABLE_TOP_Z + c.box_height + c.approach_height
        inserted = TABLE_TOP_Z + c.floor + c.final_gap
        return np.array([self.start_position(), (x, y, above), (x, y, inserted)])

    def judge(self, scene: Scene, log: ReplayLog) -> Verdict:
        c = self.config
        tip = log.final_tcp
        offset = tip[:2] - (scene.parameters["x"], scene.parameters["y"])
        depth = TABLE_TOP_Z + c.box_height - tip[2]
        reasons = self.contact_failures(log, ["box"], c.force_limit)
        if np.max(np.abs(offset)) > c.slot_width / 2:
            dx, dy = 1000 * offset
            reasons.append(
                f"peg tip ends {dx:+.0f} mm in x and {dy:+.0f} mm in y from the slot centre "
                f"(outside the slot: at most {500 * c.slot_width:.1f} mm along each axis)"
            )
        if depth < c.min_depth:
            reasons.append(f"peg tip only {1000 * depth:.0f} mm below the rim (needs {1000 * c.min_depth:.0f} mm)")
        details = {
            "tip_offset_mm": float(1000 * np.linalg.norm(offset)),  # distance; the slot test is per axis
            "tip_offset_x_mm": float(1000 * offset[0]),
            "tip_offset_y_mm": float(1000 * offset[1]),
            "depth_below_rim_mm": float(1000 * depth),
            "max_box_force_n": float(log.max_force["box"]),
        }
        return Verdict(success=not reasons, reasons=reasons, details=details)


def _slotted_box(size: float, height: float, slot: float, floor: float) -> tuple[Box, ...]:
    """A square box with a square slot: floor plus four blocks around the slot, ``(size, size, height)``."""
    side = (size - slot) / 2
    wall_height = height - floor
    z = floor + wall_height / 2
    offset = slot / 2 + side / 2
    return (
        Box((size, size, floor), (0.0, 0.0, floor / 2)),
        Box((size, side, wall_height), (0.0, offset, z)),
        Box((size, side, wall_height), (0.0, -offset, z)),
        Box((side, slot, wall_height), (offset, 0.0, z)),
        Box((side, slot, wall_height), (-offset, 0.0, z)),
    )
