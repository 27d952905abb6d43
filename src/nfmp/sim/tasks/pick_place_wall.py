"""Task C, pick and place around a wall: carry a cube past either end of a wall into a container (two right motions).

The scene: a wall of ``boxes`` blocks lying along the robot's x axis at y = 0, a cube on the +y side and an open
container on the -y side, shifted along x by ``offset``. The expert lifts the cube, goes around the near or the far
end of the wall (the two :attr:`PickPlaceWall.modes`, both right) below the wall's top, and lowers the cube over the
container, where it is released. Demonstrations are tool-centre-point **positions** (m); replay turns them into
joints by IK at every step. Objects of other shapes and colours (distractors) can be added where neither path
passes low enough to touch them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.errors import ConfigError
from nfmp.sim.camera import CameraConfig
from nfmp.sim.robot import RobotConfig
from nfmp.sim.tasks.base import GRASP_TOLERANCE, Distractor, ReplayLog, Scene, Task, TaskParameter, Verdict
from nfmp.sim.world import ROBOT_BASE, TABLE_TOP_Z, TABLE_X, TABLE_Y, Box, Solid

WALL_NAME = "wall"
CONTAINER_NAME = "container"
"""The container's four walls (its floor is a separate body, ``container_floor``, that the cube lands on)."""
FLOOR_NAME = "container_floor"
MODES = ("near", "far")
"""Around the end of the wall nearer to the robot (smaller x) or the farther one."""
_WALL_RGBA = (0.55, 0.55, 0.6, 1.0)
_CUBE_RGBA = (0.1, 0.25, 0.9, 1.0)
_CONTAINER_RGBA = (0.15, 0.6, 0.25, 1.0)
_DISTRACTOR_RGBA = ((0.9, 0.15, 0.15, 1.0), (0.95, 0.8, 0.1, 1.0), (0.6, 0.2, 0.7, 1.0), (0.95, 0.5, 0.1, 1.0), (0.1, 0.75, 0.8, 1.0))
_DISTRACTOR_KINDS = ("cylinder", "sphere", "box")


@dataclass(frozen=True)
class PickPlaceWallConfig:
    """Geometry and expert settings of the pick-and-place task (metres; heights relative to the table top).

    Attributes:
        boxes_bounds: range of the number of wall blocks (whole numbers).
        offset_bounds: range of the container's shift along x from ``centre_x``.
        centre_x: x of the wall's centre, the cube and the unshifted container.
        block_size: extents of one wall block (along x, y, z); the wall is ``boxes`` blocks end to end along x.
        cube_size: side of the cube to carry.
        cube_y: y of the cube's start.
        container_size: outer extents of the container.
        container_wall: thickness of its walls and floor.
        container_y: y of the container's centre.
        carry_height: tool centre point height while carrying (below the wall's top: the motion must go around).
        end_clearance: x distance of the expert's path from the wall's end (half the gripper's 84 mm depth, half
            the cube, and a margin).
        release_height: tool centre point height over the container where the cube is released.
        side_y: y where the path turns around the wall's end (on either side).
        cube_mass: mass (kg) of the cube.
        grasp_angle: scripted ``finger_joint`` angle (rad) of the fingers around the 5 cm cube.
        distractor_height: the tallest distractor (m); the carried cube passes 10 cm above the table.
        distractor_clearance: distance (m) a distractor keeps from the wall, the cube, the container and each other.
    """

    boxes_bounds: tuple[float, float] = (1, 5)
    offset_bounds: tuple[float, float] = (-0.15, 0.15)
    centre_x: float = 0.70
    block_size: tuple[float, float, float] = (0.08, 0.06, 0.22)
    cube_size: float = 0.05
    cube_y: float = 0.35
    container_size: tuple[float, float, float] = (0.16, 0.16, 0.08)
    container_wall: float = 0.005
    container_y: float = -0.35
    carry_height: float = 0.13
    end_clearance: float = 0.12
    release_height: float = 0.10
    side_y: float = 0.12
    cube_mass: float = 0.1
    grasp_angle: float = 0.3
    distractor_height: float = 0.06
    distractor_clearance: float = 0.05


class PickPlaceWall(Task):
    """Task C of the paper. Parameters ``boxes`` (wall blocks, 1-5) and ``offset`` (container shift along x, m)."""

    name = "pick-place-wall"
    motion_space = "position"
    modes = MODES

    def __init__(self, config: PickPlaceWallConfig | None = None) -> None:
        self.config = config or PickPlaceWallConfig()
        c = self.config
        self.parameters = (
            TaskParameter("boxes", *c.boxes_bounds, "blocks", "number of blocks in the wall", integer=True, buildable=(1, 9)),
            TaskParameter("offset", *c.offset_bounds, "m", "container shift along x (away from the robot)", buildable=(-0.35, 0.45)),
        )
        self._container = _open_box(c.container_size, c.container_wall)

    def robot_config(self) -> RobotConfig:
        return RobotConfig(base_position=ROBOT_BASE, finger_angle=self.config.grasp_angle)

    def start_position(self) -> np.ndarray:
        """The grasp: fingertips at the cube's centre, where every motion starts."""
        c = self.config
        return np.array([c.centre_x, c.cube_y, TABLE_TOP_Z + c.cube_size / 2])

    def camera(self, image_size: int) -> CameraConfig:
        """From above the far side of the table: shows the wall's length, the container and the distractors."""
        return CameraConfig(eye=(1.55, 0.0, 2.1), target=(0.70, 0.0, 0.70), fov_deg=45.0, image_size=int(image_size))

    def image_pose(self, home: np.ndarray) -> np.ndarray:
        """The arm turned away (base joint + pi) so that it is out of the camera's view."""
        parked = np.array(home, dtype=np.float64)
        parked[0] += np.pi
        return parked

    def workspace(self) -> dict[str, tuple[float, float]]:
        """The table in front of the robot, from its surface to 0.6 m above it."""
        return {"tcp_x": (0.2, TABLE_X[1]), "tcp_y": TABLE_Y, "tcp_z": (TABLE_TOP_Z, TABLE_TOP_Z + 0.6)}

    def named_sets(self) -> dict[str, list[dict[str, float]]]:
        """``test``: the paper's 12 unseen scenes, 2 and 4 blocks x offsets +-0.025, +-0.075, +-0.125 m."""
        offsets = (-0.125, -0.075, -0.025, 0.025, 0.075, 0.125)
        return {"test": [{"boxes": float(k), "offset": o} for k in (2, 4) for o in offsets]}

    def wall_length(self, parameters: dict[str, float]) -> float:
        return parameters["boxes"] * self.config.block_size[0]

    def container_centre(self, parameters: dict[str, float]) -> np.ndarray:
        """The container's floor centre ``(3,)`` m (world frame, on the table)."""
        c = self.config
        return np.array([c.centre_x + parameters["offset"], c.container_y, TABLE_TOP_Z])

    def build(self, world, parameters: dict[str, float]) -> Scene:
        c = self.config
        world.clear_objects()
        k = int(parameters["boxes"])
        length, depth, height = c.block_size
        blocks = tuple(Box(c.block_size, ((i - (k - 1) / 2) * length, 0.0, height / 2)) for i in range(k))
        wall = world.add_object(blocks, _WALL_RGBA, (c.centre_x, 0.0, TABLE_TOP_Z))
        centre = self.container_centre(parameters)
        container = world.add_object(self._container[1:], _CONTAINER_RGBA, centre)
        floor = world.add_object(self._container[:1], _CONTAINER_RGBA, centre)
        cube = world.add_loose_box((c.cube_size,) * 3, _CUBE_RGBA, self.start_position(), c.cube_mass)
        bodies = {WALL_NAME: wall, CONTAINER_NAME: container, FLOOR_NAME: floor}
        return Scene(parameters=dict(parameters), bodies=bodies, carried=cube, carried_contacts=(WALL_NAME, CONTAINER_NAME))

    def waypoints(self, parameters: dict[str, float], mode: str = "near") -> np.ndarray:
        c = self.config
        if mode not in MODES:
            raise ConfigError(f"task {self.name!r} has the modes {', '.join(MODES)}, not {mode!r}")
        side = -1.0 if mode == "near" else 1.0
        x_end = c.centre_x + side * (self.wall_length(parameters) / 2 + c.end_clearance)
        over = self.container_centre(parameters)[:2]
        z = TABLE_TOP_Z + c.carry_height
        return np.array(
            [
                self.start_position(),
                (c.centre_x, c.cube_y, z),
                (x_end, c.side_y, z),
                (x_end, -c.side_y, z),
                (over[0], over[1], z),
                (over[0], over[1], TABLE_TOP_Z + c.release_height),
            ]
        )

    def distractors(self, parameters: dict[str, float], count: int, rng: np.random.Generator) -> list[Distractor]:
        """``count`` objects (a cylinder, sphere or box of another colour, up to ``distractor_height`` tall) at
        ``(x, y)`` on the table, clear of the wall, cube, container and each other; drawn with ``rng``."""
        c = self.config
        wall_half = (self.wall_length(parameters) / 2, c.block_size[1] / 2)
        container = self.container_centre(parameters)[:2]
        placed: list[Distractor] = []
        for _ in range(int(count)):
            for _attempt in range(1000):
                kind = _DISTRACTOR_KINDS[rng.integers(len(_DISTRACTOR_KINDS))]
                rgba = _DISTRACTOR_RGBA[rng.integers(len(_DISTRACTOR_RGBA))]
                width = float(rng.uniform(0.03, 0.06))
                height = float(rng.uniform(0.03, c.distractor_height))
                size = {"cylinder": (width / 2, width / 2, height), "sphere": (width / 2,) * 3, "box": (width, width, height)}[kind]
                solid = Solid(kind, size, rgba)
                x, y = float(rng.uniform(0.35, 1.10)), float(rng.uniform(-0.55, 0.55))
                margin = solid.radius + c.distractor_clearance
                clear = (
                    _box_distance((x, y), (c.centre_x, 0.0), wall_half) > margin
                    and _box_distance((x, y), container, (c.container_size[0] / 2, c.container_size[1] / 2)) > margin
                    and _box_distance((x, y), (c.centre_x, c.cube_y), (c.cube_size / 2, c.cube_size / 2)) > margin + 0.05
                    and all(np.hypot(x - other.x, y - other.y) > margin + other.solid.radius for other in placed)
                )
                if clear:
                    placed.append(Distractor(solid, x, y))
                    break
            else:
                raise ConfigError(f"no free table space for {count} distractors in {self.name} scene {parameters}")
        return placed

    def judge(self, scene: Scene, log: ReplayLog) -> Verdict:
        c = self.config
        obstacles = [name for name in scene.bodies if name != FLOOR_NAME]
        reasons = self.contact_failures(log, obstacles, None)
        for name, steps in log.carried_contact_steps.items():
            if steps:
                reasons.append(f"the cube touched {name} in {steps} steps while carried")
        if log.grasp_distance is None or log.carried_final is None:
            raise ConfigError(f"{self.name}: the replay log has no carried cube")
        if log.grasp_distance > GRASP_TOLERANCE:
            reasons.append(
                f"starts {1000 * log.grasp_distance:.0f} mm from the cube (a grasp needs {1000 * GRASP_TOLERANCE:.0f} mm)"
            )
        offset = log.carried_final[:2] - self.container_centre(scene.parameters)[:2]
        inner = c.container_size[0] / 2 - c.container_wall
        below_rim = TABLE_TOP_Z + c.container_size[2] - log.carried_final[2]
        if np.max(np.abs(offset)) > inner or below_rim <= 0:
            dx, dy = 1000 * offset
            reasons.append(f"the cube ends {dx:+.0f} mm in x and {dy:+.0f} mm in y from the container centre, not inside it")
        details = {
            "cube_offset_mm": float(1000 * np.linalg.norm(offset)),
            "cube_below_rim_mm": float(1000 * below_rim),
            "grasp_distance_mm": float(1000 * log.grasp_distance),
        } | {f"{n}_contact_steps": float(log.contact_steps[n]) for n in obstacles}
        return Verdict(success=not reasons, reasons=reasons, details=details)


def _open_box(size: tuple[float, float, float], wall: float) -> tuple[Box, ...]:
    """An open-topped box standing on z = 0: the floor first, then the four walls."""
    x, y, z = size
    height = z - wall
    return (
        Box((x, y, wall), (0.0, 0.0, wall / 2)),
        Box((x, wall, height), (0.0, (y - wall) / 2, wall + height / 2)),
        Box((x, wall, height), (0.0, -(y - wall) / 2, wall + height / 2)),
        Box((wall, y - 2 * wall, height), ((x - wall) / 2, 0.0, wall + height / 2)),
        Box((wall, y - 2 * wall, height), (-(x - wall) / 2, 0.0, wall + height / 2)),
    )


def _box_distance(point, centre, half) -> float:
    """Distance (m) from ``point`` ``(2,)`` to an axis-aligned rectangle of ``centre`` and half extents ``half``."""
    gap = np.maximum(np.abs(np.subtract(point, centre)) - np.asarray(half), 0.0)
    return float(np.hypot(*gap))
