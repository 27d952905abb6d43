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

TABLE_RGBA = (0.72, 0.58, 0.42, 1.0)
"""The table's colour (``--perturb colour=`` scales it per scene)."""
_LEG_RGBA = (0.35, 0.3, 0.25, 1.0)
_GROUND_RGBA = (0.82, 0.82, 0.85, 1.0)


@dataclass(frozen=True)
class Box:
    """One box of a compound object: full extents ``size`` ``(3,)`` m and centre ``(3,)`` m in the object frame."""

    size: tuple[float, float, float]
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Solid:
    """A simple static object: ``kind`` ``box`` (``size`` = full extents), ``cylinder`` (``size`` = radius, radius,
    height; upright) or ``sphere`` (``size`` = radius, radius, radius); ``rgba`` its colour."""

    kind: str
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]

    @property
    def height(self) -> float:
        """Height (m) of the object standing on the table."""
        return 2 * self.size[0] if self.kind == "sphere" else self.size[2]

    @property
    def radius(self) -> float:
        """Radius (m) of a vertical cylinder that holds the object's footprint."""
        return float(np.hypot(self.size[0], self.size[1]) / 2) if self.kind == "box" else self.size[0]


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
        # the arm is bolted onto the table: its base (the links before the first joint) always touches it, which is
        # no contact a task should judge
        base = self.client.getJointInfo(self.robot.body, self.robot.arm_joints[0])[16]
        for link in {-1, base}:
            self.client.setCollisionFilterPair(self.robot.body, self.table, link, -1, 0)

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
        self.table = self._create((top,), TABLE_RGBA, (0.0, 0.0, 0.0))
        self.table_legs = self._create(legs, _LEG_RGBA, (0.0, 0.0, 0.0))

    def add_object(
        self, boxes: tuple[Box, ...], rgba: tuple[float, float, float, float], position, orientation=(0.0, 0.0, 0.0, 1.0)
    ) -> int:
        """Add a static compound object made of ``boxes`` at ``position`` ``(3,)``, its frame turned by ``orientation``
        ``(4,)`` xyzw; removed by :meth:`clear_objects`."""
        body = self._create(boxes, rgba, position, orientation)
        self._objects.append(body)
        return body

    def add_loose_box(self, size: tuple[float, float, float], rgba, position, mass: float) -> int:
        """Add a box of ``mass`` kg that moves under physics (e.g. an object to carry); removed by :meth:`clear_objects`."""
        key = ("loose", tuple(size), tuple(rgba))
        if key not in self._shapes:
            half = [s / 2 for s in size]
            self._shapes[key] = (
                self.client.createCollisionShape(self.client.GEOM_BOX, halfExtents=half),
                self.client.createVisualShape(self.client.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba)),
            )
        collision, visual = self._shapes[key]
        body = self.client.createMultiBody(
            baseMass=float(mass), baseCollisionShapeIndex=collision, baseVisualShapeIndex=visual, basePosition=list(map(float, position))
        )
        self.client.changeDynamics(body, -1, lateralFriction=0.8)
        self._objects.append(body)
        return body

    def add_solid(self, shape: Solid, position) -> int:
        """Add a static cylinder, sphere or box standing on its lowest point at ``position`` ``(3,)``."""
        key = ("solid", shape)
        if key not in self._shapes:
            c = self.client
            if shape.kind == "cylinder":
                radius, height = shape.size[0], shape.size[2]
                geometry = {"shapeType": c.GEOM_CYLINDER, "radius": radius}
                collision = c.createCollisionShape(**geometry, height=height)
                visual = c.createVisualShape(**geometry, length=height, rgbaColor=list(shape.rgba))
            elif shape.kind == "sphere":
                collision = c.createCollisionShape(c.GEOM_SPHERE, radius=shape.size[0])
                visual = c.createVisualShape(c.GEOM_SPHERE, radius=shape.size[0], rgbaColor=list(shape.rgba))
            elif shape.kind == "box":
                half = [s / 2 for s in shape.size]
                collision = c.createCollisionShape(c.GEOM_BOX, halfExtents=half)
                visual = c.createVisualShape(c.GEOM_BOX, halfExtents=half, rgbaColor=list(shape.rgba))
            else:
                raise ValueError(f"unknown solid kind {shape.kind!r}")
            self._shapes[key] = (collision, visual)
        collision, visual = self._shapes[key]
        centre = np.add(position, (0.0, 0.0, shape.height / 2))
        body = self.client.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=collision, baseVisualShapeIndex=visual, basePosition=list(map(float, centre))
        )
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

    def _create(self, boxes: tuple[Box, ...], rgba, position, orientation=(0.0, 0.0, 0.0, 1.0)) -> int:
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
            baseOrientation=list(map(float, orientation)),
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
