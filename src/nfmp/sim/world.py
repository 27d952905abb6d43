"""The PyBullet world shared by both tasks: ground, table, the robot at one side, the scene camera.

Task objects (the slotted box, the walls) are added as static compound boxes and removed again between scenes;
their collision and visual shapes are cached by geometry, so rebuilding a scene is cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.sim import camera as camera_module
from nfmp.sim.assets import require_pybullet
from nfmp.sim.camera import CameraConfig
from nfmp.sim.quiet import quiet_output
from nfmp.sim.robot import Robot, RobotConfig

TABLE_TOP_Z = 0.70
"""Height (m) of the table top; the robot stands on it."""
TABLE_X = (-0.25, 1.35)
TABLE_Y = (-0.65, 0.65)
TABLE_THICKNESS = 0.05
ROBOT_BASE = (0.0, 0.0, TABLE_TOP_Z)
"""UR10 base position (m): on the table, at its near (-x) end, facing +x."""
TIME_STEP = 1.0 / 240.0
"""Physics time step (s)."""
GRAVITY = -9.81

_TABLE_RGBA = (0.72, 0.58, 0.42, 1.0)
_LEG_RGBA = (0.35, 0.3, 0.25, 1.0)
_GROUND_RGBA = (0.82, 0.82, 0.85, 1.0)


@dataclass(frozen=True)
class Box:
    """One box of a compound object: full extents ``size`` ``(3,)`` m and centre ``(3,)`` m in the object frame."""

    size: tuple[float, float, float]
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)


class World:
    """A PyBullet physics world with the table, robot and camera.

    Args:
        robot: how the robot is assembled (held objects, tool centre point, finger angle).
        camera: the scene camera.
        gui: open the PyBullet GUI instead of the headless DIRECT mode (for :mod:`nfmp.sim.viewer`).
    """

    def __init__(self, robot: RobotConfig, camera: CameraConfig | None = None, gui: bool = False) -> None:
        pybullet = require_pybullet()
        from pybullet_utils.bullet_client import BulletClient

        with quiet_output():
            self.client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        self.camera = camera or CameraConfig()
        self.client.setGravity(0.0, 0.0, GRAVITY)
        self.client.setTimeStep(TIME_STEP)
        self._shapes: dict[tuple, tuple[int, int]] = {}
        self._objects: list[int] = []
        self._build_static_scene()
        self.robot = Robot(self.client, robot)

    def _build_static_scene(self) -> None:
        x0, x1 = TABLE_X
        y0, y1 = TABLE_Y
        self.ground = self._create((Box((6.0, 6.0, 0.02), (0.0, 0.0, -0.01)),), _GROUND_RGBA, (0.0, 0.0, 0.0))
        top = Box((x1 - x0, y1 - y0, TABLE_THICKNESS), ((x0 + x1) / 2, (y0 + y1) / 2, TABLE_TOP_Z - TABLE_THICKNESS / 2))
        leg_height = TABLE_TOP_Z - TABLE_THICKNESS
        legs = tuple(
            Box((0.06, 0.06, leg_height), (x, y, leg_height / 2))
            for x in (x0 + 0.05, x1 - 0.05)
            for y in (y0 + 0.05, y1 - 0.05)
        )
        self.table = self._create((top,), _TABLE_RGBA, (0.0, 0.0, 0.0))
        self.table_legs = self._create(legs, _LEG_RGBA, (0.0, 0.0, 0.0))

    def add_object(self, boxes: tuple[Box, ...], rgba: tuple[float, float, float, float], position) -> int:
        """Add a static compound object made of ``boxes`` at ``position`` ``(3,)``; removed by :meth:`clear_objects`."""
        body = self._create(boxes, rgba, position)
        self._objects.append(body)
        return body

    def add_marker(self, size: tuple[float, float, float], rgba: tuple[float, float, float, float], position) -> int:
        """Add a visual-only box (no collision), e.g. a goal marker; removed by :meth:`clear_objects`."""
        key = ("marker", size, rgba)
        if key not in self._shapes:
            visual = self.client.createVisualShape(
                self.client.GEOM_BOX, halfExtents=[s / 2 for s in size], rgbaColor=list(rgba)
            )
            self._shapes[key] = (-1, visual)
        _, visual = self._shapes[key]
        body = self.client.createMultiBody(baseMass=0.0, baseVisualShapeIndex=visual, basePosition=list(position))
        self._objects.append(body)
        return body

    def clear_objects(self) -> None:
        """Remove every object added since the last call (the table and robot stay)."""
        for body in self._objects:
            self.client.removeBody(body)
        self._objects = []

    def _create(self, boxes: tuple[Box, ...], rgba, position) -> int:
        key = (boxes, tuple(rgba))
        if key not in self._shapes:
            half_extents = [[s / 2 for s in box.size] for box in boxes]
            centres = [list(box.centre) for box in boxes]
            collision = self.client.createCollisionShapeArray(
                [self.client.GEOM_BOX] * len(boxes), halfExtents=half_extents, collisionFramePositions=centres
            )
            visual = self.client.createVisualShapeArray(
                [self.client.GEOM_BOX] * len(boxes),
                halfExtents=half_extents,
                visualFramePositions=centres,
                rgbaColors=[list(rgba)] * len(boxes),
            )
            self._shapes[key] = (collision, visual)
        collision, visual = self._shapes[key]
        return self.client.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=list(map(float, position)),
        )

    def render(self) -> np.ndarray:
        """The scene camera's current view: ``(H, W, 3)`` uint8."""
        return camera_module.render(self.client, self.camera)

    def step(self) -> None:
        """Advance the physics by one :data:`TIME_STEP`."""
        self.client.stepSimulation()

    def close(self) -> None:
        """Disconnect the physics client."""
        self.client.disconnect()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
