"""Task D, placement into a tilted box: put a held cube through the opening in the lid of a box that is turned and
tilted towards the robot, a 6-D motion (the tool must turn to approach along the opening's axis).

The box stands on a stand: a plate on the table, the box's lower bottom edge resting on it and its bottom face
carried near the raised edge by the top edge of a support block, whose height sets the tilt (``gap`` 1-5). The
whole stand and box are turned by ``yaw`` about the vertical through the box's bottom centre.

Box frame: origin at the centre of the box's outer bottom face, z along its axis (the opening's outward normal),
y along the opening's long side (where the fingers open), x across it; it is the world frame turned by ``yaw``
about z and then by ``-pitch`` about the turned y, so that the opening tilts towards the robot (-x). The tool
enters in the same pose relative to the box as :data:`~nfmp.sim.tasks.base.TOOL_DOWN` relative to the world.

The scene is meant to be seen by depth cameras (:meth:`TiltedBox.depth_cameras`, fused into a signed-distance
field inside :meth:`TiltedBox.fusion_bounds`); its RGB camera is for figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from nfmp.codecs.depth import PinholeCamera
from nfmp.sim.camera import CameraConfig
from nfmp.sim.robot import FINGERTIP_OFFSET, HeldObject, RobotConfig
from nfmp.sim.tasks.base import TOOL_DOWN, ReplayLog, Scene, Task, TaskParameter, Verdict
from nfmp.sim.world import ROBOT_BASE, TABLE_TOP_Z, Box

BOX_NAME = "box"
STAND_NAME = "stand"
TABLE_NAME = "table"
"""Body names in :attr:`Scene.bodies`; the robot, its cube included, must touch none of them."""
MIN_PLACEMENT_DEPTH = 0.03
"""The cube's centre must end at least this far (m) below the rim (the lid's inner face), along the box's axis."""
_BOX_RGBA = (0.85, 0.45, 0.1, 1.0)
_STAND_RGBA = (0.45, 0.45, 0.5, 1.0)
_CUBE_RGBA = (0.1, 0.25, 0.9, 1.0)


@dataclass(frozen=True)
class TiltedBoxConfig:
    """Geometry, expert and camera settings of the tilted-box task (metres and degrees).

    Attributes:
        yaw_bounds: range (deg) of the turn of box and stand about the vertical through the box's bottom centre.
        gap_bounds: range of the support setting (whole numbers); setting g tilts the box by
            ``first_pitch + pitch_step * (g - 1)`` deg.
        first_pitch: pitch (deg) of setting 1.
        pitch_step: pitch increase (deg) per setting.
        centre: ``(x, y)`` of the box's bottom centre, the vertical axis ``yaw`` turns about.
        box_size: outer extents of the box along the box frame's x (across the tilt axis), y and z (its height).
        wall: thickness of its walls, floor and lid.
        opening: extents of the lid's rectangular opening along the box frame's x and y. The long side is where
            the fingers open: the finger links, not the cube, set the clearance.
        plate_size: extents of the stand's plate lying on the table (along the turned x and y; thickness).
        support_contact: distance along the box's bottom face, from its lower edge, where the support's top edge
            carries it; the support is ``support_contact * sin(pitch)`` high above the plate.
        support_width: extent of the support block along the turned x, from its top edge away from the robot (the
            bottom face rises over it, so it only touches the box along that edge).
        cube_size: side of the cube held between the fingertips (its centre is the tool centre point).
        grasp_angle: scripted ``finger_joint`` angle (rad) of the fingers around the cube.
        start: tool centre point of the home pose (tool down), above the table top.
        approach_distance: the pre-place pose: the cube's centre this far out from the lid's outer face, along the
            box's axis.
        insert_depth: the final pose: the cube's centre this far below the lid's inner face, along the box's axis.
        min_depth: :data:`MIN_PLACEMENT_DEPTH`.
        depth_target: the point every depth camera looks at (about the box's centre over the parameter range).
        depth_views: rings of depth cameras: ``(elevation deg, distance m, azimuths deg)``; azimuth 0 is on the far
            side of the box from the robot (+x), 180 on the robot's side.
        depth_image: ``(width, height)`` of the depth images in pixels.
        depth_fov_deg: vertical field of view of the depth cameras.
        fusion_margin: margin (m) of :meth:`TiltedBox.fusion_bounds` around box and stand.
    """

    yaw_bounds: tuple[float, float] = (-30.0, 30.0)
    gap_bounds: tuple[float, float] = (1, 5)
    first_pitch: float = 10.0
    pitch_step: float = 7.5
    centre: tuple[float, float] = (0.78, 0.0)
    box_size: tuple[float, float, float] = (0.20, 0.22, 0.14)
    wall: float = 0.015
    opening: tuple[float, float] = (0.09, 0.16)
    plate_size: tuple[float, float, float] = (0.26, 0.26, 0.01)
    support_contact: float = 0.17
    support_width: float = 0.04
    cube_size: float = 0.05
    grasp_angle: float = 0.3
    start: tuple[float, float, float] = (0.40, 0.0, 0.40)
    approach_distance: float = 0.12
    insert_depth: float = 0.06
    min_depth: float = MIN_PLACEMENT_DEPTH
    depth_target: tuple[float, float, float] = (0.75, 0.0, 0.81)
    depth_views: tuple[tuple[float, float, tuple[float, ...]], ...] = (
        (35.0, 0.55, (120.0, 160.0, 200.0, 240.0)),
        (65.0, 0.50, (90.0, 150.0, 210.0, 270.0)),
    )
    depth_image: tuple[int, int] = (320, 240)
    depth_fov_deg: float = 58.0
    fusion_margin: float = 0.02


class TiltedBox(Task):
    """Task D of the paper. Parameters ``yaw`` (deg, box and stand turned about the vertical) and ``gap`` (support
    setting 1-5, the tilt)."""

    name = "tilted-box"
    scene_modality = "sdf"

    def __init__(self, config: TiltedBoxConfig | None = None) -> None:
        self.config = config or TiltedBoxConfig()
        c = self.config
        self.parameters = (
            TaskParameter("yaw", *c.yaw_bounds, "deg", "turn of the box and its stand about the vertical", buildable=(-90.0, 90.0)),
            TaskParameter("gap", *c.gap_bounds, "setting", "height setting of the stand's support: the tilt", integer=True, buildable=(0, 8)),
        )
        self._box = _lidded_box(c.box_size, c.wall, c.opening)

    def robot_config(self) -> RobotConfig:
        c = self.config
        cube = HeldObject(name="cube", size=(c.cube_size,) * 3, centre=(0.0, 0.0, FINGERTIP_OFFSET), rgba=_CUBE_RGBA)
        return RobotConfig(base_position=ROBOT_BASE, finger_angle=c.grasp_angle, held=(cube,))

    def start_position(self) -> np.ndarray:
        return np.add(self.config.start, (0.0, 0.0, TABLE_TOP_Z))

    def pitch(self, parameters: dict[str, float]) -> float:
        """The box's tilt (deg) towards the robot for the stand setting ``parameters["gap"]``."""
        c = self.config
        return c.first_pitch + c.pitch_step * (parameters["gap"] - 1)

    def box_pose(self, parameters: dict[str, float]) -> tuple[np.ndarray, Rotation]:
        """The box frame in the world: its origin (the outer bottom face's centre, ``(3,)`` m) and rotation."""
        c = self.config
        pitch = self.pitch(parameters)
        # the lower bottom edge rests on the plate
        height = TABLE_TOP_Z + c.plate_size[2] + c.box_size[0] / 2 * np.sin(np.radians(pitch))
        return np.array([*c.centre, height]), Rotation.from_euler("ZY", [parameters["yaw"], -pitch], degrees=True)

    def to_world(self, parameters: dict[str, float], points: np.ndarray) -> np.ndarray:
        """Points ``(N, 3)`` m of the box frame in world coordinates ``(N, 3)``."""
        origin, rotation = self.box_pose(parameters)
        return origin + rotation.apply(np.asarray(points, dtype=np.float64))

    def stand_pose(self, parameters: dict[str, float]) -> tuple[np.ndarray, Rotation]:
        """The stand frame in the world: its origin ``(3,)`` m on the table top below the box's bottom centre, and
        its rotation (``yaw`` about the vertical; x points away from the robot)."""
        return np.array([*self.config.centre, TABLE_TOP_Z]), Rotation.from_euler("Z", parameters["yaw"], degrees=True)

    def stand_boxes(self, parameters: dict[str, float]) -> tuple[Box, ...]:
        """The plate and the support, in the stand frame (:meth:`stand_pose`)."""
        c = self.config
        length, width, _ = c.box_size
        pitch = np.radians(self.pitch(parameters))
        plate = c.plate_size[2]
        edge = (c.support_contact - length / 2) * np.cos(pitch)
        height = c.support_contact * np.sin(pitch)
        return (
            Box(c.plate_size, (0.0, 0.0, plate / 2)),
            Box((c.support_width, width, height), (edge + c.support_width / 2, 0.0, plate + height / 2)),
        )

    def build(self, world, parameters: dict[str, float]) -> Scene:
        world.clear_objects()
        origin, rotation = self.stand_pose(parameters)
        stand = world.add_object(self.stand_boxes(parameters), _STAND_RGBA, origin, rotation.as_quat())
        origin, rotation = self.box_pose(parameters)
        box = world.add_object(self._box, _BOX_RGBA, origin, rotation.as_quat())
        return Scene(parameters=dict(parameters), bodies={BOX_NAME: box, STAND_NAME: stand, TABLE_NAME: world.table})

    def waypoints(self, parameters: dict[str, float], mode: str = "") -> np.ndarray:
        """Home, the pre-place pose out along the box's axis, and the cube inside the box (world, m)."""
        c = self.config
        height = c.box_size[2]
        local = [(0.0, 0.0, height + c.approach_distance), (0.0, 0.0, height - c.wall - c.insert_depth)]
        return np.vstack([self.start_position(), self.to_world(parameters, local)])

    def tool_orientations(self, parameters: dict[str, float], mode: str = "") -> np.ndarray:
        """Tool down at home, then approaching along the box's axis with the fingers along the opening's long side."""
        placing = (self.box_pose(parameters)[1] * Rotation.from_quat(TOOL_DOWN)).as_quat()
        return np.array([TOOL_DOWN, placing, placing])

    def image_pose(self, home: np.ndarray) -> np.ndarray:
        """The arm turned away (base joint + pi), out of the scene camera's and every depth camera's view."""
        parked = np.array(home, dtype=np.float64)
        parked[0] += np.pi
        return parked

    def camera(self, image_size: int) -> CameraConfig:
        """From the robot's side, to the left and above: shows the opening, the tilt and the stand (for figures)."""
        return CameraConfig(eye=(0.05, -0.75, 1.45), target=(0.74, 0.0, 0.78), fov_deg=30.0, image_size=int(image_size))

    def depth_cameras(self) -> list[PinholeCamera]:
        """The depth cameras of :attr:`TiltedBoxConfig.depth_views`, each looking at ``depth_target`` (render them
        with the arm in :meth:`image_pose`)."""

        c = self.config
        cameras = []
        for elevation, distance, azimuths in c.depth_views:
            for azimuth in azimuths:
                up, around = np.radians(elevation), np.radians(azimuth)
                direction = np.array([np.cos(up) * np.cos(around), np.cos(up) * np.sin(around), np.sin(up)])
                eye = np.add(c.depth_target, distance * direction)
                cameras.append(PinholeCamera.looking_at(eye, c.depth_target, *c.depth_image, c.depth_fov_deg))
        return cameras

    def fusion_bounds(self) -> np.ndarray:
        """The box ``(2, 3)`` m (world frame, low and high corners) that holds box and stand for every parameter
        value, with :attr:`TiltedBoxConfig.fusion_margin` around them: where the depth views are fused."""
        c = self.config
        corners = []
        # a turn's extremes lie at the bounds or where a corner crosses an axis: 1-degree steps miss them by < 0.1 mm
        for yaw in np.linspace(*c.yaw_bounds, int(c.yaw_bounds[1] - c.yaw_bounds[0]) + 1):
            for gap in range(int(c.gap_bounds[0]), int(c.gap_bounds[1]) + 1):
                parameters = {"yaw": float(yaw), "gap": float(gap)}
                origin, rotation = self.stand_pose(parameters)
                corners.append(origin + rotation.apply(np.vstack([_corners(b) for b in self.stand_boxes(parameters)])))
                corners.append(self.to_world(parameters, np.vstack([_corners(b) for b in self._box])))
        corners = np.vstack(corners)
        return np.stack([corners.min(axis=0) - c.fusion_margin, corners.max(axis=0) + c.fusion_margin])

    def named_sets(self) -> dict[str, list[dict[str, float]]]:
        """``train``: yaw -30, 0, 30 deg x gap 1, 3, 5 (9 scenes, the grid of 3); ``test``: 12 unseen scenes, yaw
        +-15 deg x every gap and yaw 0 x gaps 2 and 4."""
        turned = [{"yaw": yaw, "gap": float(gap)} for yaw in (-15.0, 15.0) for gap in range(1, 6)]
        return {"train": self.grid(3), "test": turned + [{"yaw": 0.0, "gap": float(gap)} for gap in (2, 4)]}

    def judge(self, scene: Scene, log: ReplayLog) -> Verdict:
        c = self.config
        obstacles = [BOX_NAME, STAND_NAME, TABLE_NAME]
        reasons = self.contact_failures(log, obstacles, None)
        origin, rotation = self.box_pose(scene.parameters)
        cube = rotation.inv().apply(log.final_tcp - origin)  # the cube's centre is the tool centre point
        rim = c.box_size[2] - c.wall
        depth = rim - cube[2]
        if np.any(np.abs(cube[:2]) > np.divide(c.opening, 2)):
            dx, dy = 1000 * cube[:2]
            reasons.append(
                f"the cube's centre ends {dx:+.0f} mm across and {dy:+.0f} mm along the opening from its axis, outside "
                f"the opening ({500 * c.opening[0]:.0f} x {500 * c.opening[1]:.0f} mm either way)"
            )
        if depth < c.min_depth:
            reasons.append(f"the cube's centre ends {1000 * depth:.0f} mm below the rim (needs {1000 * c.min_depth:.0f} mm)")
        elif cube[2] < c.wall:
            reasons.append(f"the cube's centre ends {1000 * (c.wall - cube[2]):.0f} mm below the box's floor, not in it")
        details = {
            "cube_below_rim_mm": float(1000 * depth),
            "cube_offset_x_mm": float(1000 * cube[0]),
            "cube_offset_y_mm": float(1000 * cube[1]),
        } | {f"{name}_contact_steps": float(log.contact_steps[name]) for name in obstacles}
        return Verdict(success=not reasons, reasons=reasons, details=details)


def _lidded_box(size: tuple[float, float, float], wall: float, opening: tuple[float, float]) -> tuple[Box, ...]:
    """A closed box of outer ``size`` standing on z = 0 with walls, floor and lid ``wall`` thick and a centred
    ``opening`` (x, y) through the lid: the floor, four walls, then the four lid pieces around the opening."""
    x, y, z = size
    ox, oy = opening
    inner = z - 2 * wall
    lid = z - wall / 2
    return (
        Box((x, y, wall), (0.0, 0.0, wall / 2)),
        Box((wall, y, inner), ((x - wall) / 2, 0.0, z / 2)),
        Box((wall, y, inner), (-(x - wall) / 2, 0.0, z / 2)),
        Box((x - 2 * wall, wall, inner), (0.0, (y - wall) / 2, z / 2)),
        Box((x - 2 * wall, wall, inner), (0.0, -(y - wall) / 2, z / 2)),
        Box((x, (y - oy) / 2, wall), (0.0, (y + oy) / 4, lid)),
        Box((x, (y - oy) / 2, wall), (0.0, -(y + oy) / 4, lid)),
        Box(((x - ox) / 2, oy, wall), ((x + ox) / 4, 0.0, lid)),
        Box(((x - ox) / 2, oy, wall), (-(x + ox) / 4, 0.0, lid)),
    )


def _corners(box: Box) -> np.ndarray:
    """The eight corners ``(8, 3)`` of ``box`` in its object's frame."""
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
    return np.add(box.centre, signs * np.divide(box.size, 2))
