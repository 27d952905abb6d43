"""What every simulated task shares: parameters and bounds, grids, validation, scenes, replay logs, verdicts.

A task turns task parameters into a scene (static objects in a :class:`~nfmp.sim.world.World`), into the
Cartesian waypoints (and tool orientations) of its scripted expert, and judges a replayed motion from its
:class:`ReplayLog`.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from nfmp.errors import ConfigError
from nfmp.sim.camera import CameraConfig
from nfmp.sim.robot import RobotConfig
from nfmp.sim.world import TABLE_TOP_Z, Solid

HOME_SEED = (0.0, -1.2, 1.8, -2.17, -1.5708, 0.0)
"""Joint angles (rad) that seed the IK of every task's home pose: elbow up, tool pointing down."""
TOOL_DOWN = (-0.7071067811865476, 0.7071067811865476, 0.0, 0.0)
"""Tool orientation (xyzw) kept along every expert path: approach axis straight down, the gripper's wide side
(and finger opening) along world y, its narrow side (84 mm) along x, the direction the wall task moves in."""
MAX_GRID = 20
GRASP_TOLERANCE = 0.01
"""A carried object is grasped only if the tool centre point starts within this distance (m) of its centre."""


@dataclass(frozen=True)
class TaskParameter:
    """One named scalar that describes a scene.

    Attributes:
        name: key in ``Demonstration.task_parameters``.
        low: lower bound (inclusive).
        high: upper bound (inclusive).
        unit: unit of the value.
        description: what it is, for help texts and docs.
        integer: only whole numbers are valid (a count, e.g. of wall boxes).
        buildable: the range ``(low, high)`` the simulator can build at all (the table's edge, a wall's least
            height), of which ``low``-``high`` is the demonstrated part; probes past the range
            (``validate(..., outside_range=True)``) must stay inside it.
    """

    name: str
    low: float
    high: float
    unit: str
    description: str
    integer: bool = False
    buildable: tuple[float, float] = (-math.inf, math.inf)


@dataclass(frozen=True)
class Distractor:
    """An object a task does not involve, standing on the table at ``(x, y)`` m."""

    solid: Solid
    x: float
    y: float

    def to_dict(self) -> dict:
        """JSON form (kept in a dataset's metadata so that a replay rebuilds the same scene)."""
        return {"kind": self.solid.kind, "size": list(self.solid.size), "rgba": list(self.solid.rgba), "x": self.x, "y": self.y}

    @classmethod
    def from_dict(cls, item: dict) -> Distractor:
        """The inverse of :meth:`to_dict`; :class:`ConfigError` for a malformed entry."""
        try:
            solid = Solid(str(item["kind"]), tuple(map(float, item["size"])), tuple(map(float, item["rgba"])))
            distractor = cls(solid, float(item["x"]), float(item["y"]))
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"malformed distractor entry {item!r} ({err})") from None
        if solid.kind not in ("box", "cylinder", "sphere") or len(solid.size) != 3 or len(solid.rgba) != 4:
            raise ConfigError(f"malformed distractor entry {item!r}: kind box/cylinder/sphere, 3 sizes, 4 colour values")
        return distractor


@dataclass
class Scene:
    """A built scene.

    Attributes:
        parameters: the task parameters it was built from.
        bodies: ``{object name: PyBullet body id}`` of the task's objects (checked for contacts).
        carried: PyBullet body id of a loose object the robot carries (grasped at the start of a replay and
            released at its end, see :mod:`nfmp.sim.execute`), or None.
        carried_contacts: names in ``bodies`` that the carried object must not touch while it is held.
    """

    parameters: dict[str, float]
    bodies: dict[str, int]
    carried: int | None = None
    carried_contacts: tuple[str, ...] = ()


@dataclass
class ReplayLog:
    """What happened while a joint trajectory was replayed in a scene.

    Attributes:
        max_force: ``{object name: largest total normal force (N) between the robot and it at any step}``.
        contact_steps: ``{object name: number of physics steps with at least one touching contact point}``.
        contact_links: ``{object name: sorted robot link names that touched it}``.
        final_tcp: tool centre point position ``(3,)`` m after the settle time.
        max_tracking_error: largest joint error (rad) between the commanded and the simulated arm.
        grasp_distance: distance (m) from the tool centre point to the carried object at the start (None: the
            scene has no carried object); the grasp is made only within :data:`GRASP_TOLERANCE`.
        carried_contact_steps: ``{object name: steps in which the held object touched it}``.
        carried_final: the carried object's position ``(3,)`` m after the settle time, or None.
    """

    max_force: dict[str, float]
    contact_steps: dict[str, int]
    contact_links: dict[str, list[str]]
    final_tcp: np.ndarray
    max_tracking_error: float
    grasp_distance: float | None = None
    carried_contact_steps: dict[str, int] = field(default_factory=dict)
    carried_final: np.ndarray | None = None


@dataclass
class Verdict:
    """A task's judgement of one replay: ``success`` and, when it failed, human-readable ``reasons``."""

    success: bool
    reasons: list[str] = field(default_factory=list)
    details: dict[str, float] = field(default_factory=dict)


class Task(ABC):
    """A simulated benchmark task. Subclasses define the scene, the expert's waypoints and the success check.

    Class attributes:
        name: the task's name on the command line.
        parameters: the task parameters.
        motion_space: ``joints`` (demonstrations are joint angles, rad) or ``position`` (tool centre point
            positions, m, turned into joints by IK at every step when replayed).
        modes: names of the expert's alternative motions in one scene (one demonstration each, in this order).
        scene_modality: how its scenes are observed: ``rgb`` (the scene camera's image, :meth:`camera`) or ``sdf``
            (depth images of :meth:`depth_cameras` fused into a surface inside :meth:`fusion_bounds`).
    """

    name: str
    parameters: tuple[TaskParameter, ...]
    motion_space: str = "joints"
    modes: tuple[str, ...] = ("",)
    scene_modality: str = "rgb"

    @abstractmethod
    def robot_config(self) -> RobotConfig:
        """How the robot is assembled for this task (held objects, tool centre point, finger angle)."""

    @abstractmethod
    def start_position(self) -> np.ndarray:
        """The tool centre point ``(3,)`` m of the home pose, where every motion starts (also the scene image pose)."""

    @abstractmethod
    def build(self, world, parameters: dict[str, float]) -> Scene:
        """Add the scene's objects for (validated) ``parameters`` to ``world``, whose old objects are cleared."""

    @abstractmethod
    def waypoints(self, parameters: dict[str, float], mode: str = "") -> np.ndarray:
        """The expert's Cartesian tool-centre-point waypoints ``(K, 3)`` m, from the start to the end, for one of
        :attr:`modes`."""

    def tool_orientations(self, parameters: dict[str, float], mode: str = "") -> np.ndarray:
        """The tool orientation ``(K, 4)`` xyzw at each of :meth:`waypoints` (the expert turns the tool from one to
        the next along its path); by default :data:`TOOL_DOWN` at every waypoint."""
        waypoints = self.waypoints(parameters, mode) if mode else self.waypoints(parameters)
        return np.tile(TOOL_DOWN, (len(waypoints), 1))

    def camera(self, image_size: int) -> CameraConfig:
        """The scene camera of this task, rendering ``image_size`` square images."""
        return CameraConfig(image_size=int(image_size))

    def depth_cameras(self) -> list:
        """The depth cameras (:class:`nfmp.codecs.depth.PinholeCamera`) of an ``sdf`` task."""
        raise ConfigError(f"task {self.name!r} is observed by its RGB camera and has no depth cameras")

    def fusion_bounds(self) -> np.ndarray:
        """The box ``(2, 3)`` m (world frame) an ``sdf`` task's depth views are fused in, the same for every scene."""
        raise ConfigError(f"task {self.name!r} is observed by its RGB camera and has no fusion box")

    def image_pose(self, home: np.ndarray) -> np.ndarray:
        """Arm joint angles ``(6,)`` while the scene image is rendered; by default the ``home`` pose."""
        return home

    def distractors(self, parameters: dict[str, float], count: int, rng: np.random.Generator) -> list[Distractor]:
        """``count`` objects the task does not involve, placed where no expert path can touch them."""
        raise ConfigError(f"task {self.name!r} has no layout for distractor objects")

    def build_with(self, world, parameters: dict[str, float], distractors: list[Distractor] = ()) -> Scene:
        """:meth:`build`, then the ``distractors`` on the table (bodies ``distractor_1`` ...; nothing may touch them)."""
        scene = self.build(world, parameters)
        for index, item in enumerate(distractors, start=1):
            name = f"distractor_{index}"
            scene.bodies[name] = world.add_solid(item.solid, (item.x, item.y, TABLE_TOP_Z))
            scene.carried_contacts = (*scene.carried_contacts, name)
        return scene

    def workspace(self) -> dict[str, tuple[float, float]]:
        """Bounds (m) of the tool centre point for a position task: ``{tcp_x|tcp_y|tcp_z: (low, high)}``, the
        ``joint_limits`` of its datasets."""
        raise ConfigError(f"task {self.name!r} moves in joint space and has no position workspace")

    def named_sets(self) -> dict[str, list[dict[str, float]]]:
        """Scene sets the task defines besides grids and random draws (e.g. the paper's unseen scenes)."""
        return {}

    @abstractmethod
    def judge(self, scene: Scene, log: ReplayLog) -> Verdict:
        """Decide success of a replay from its log."""

    def contact_failures(self, log: ReplayLog, objects: list[str], force_limit: float | None) -> list[str]:
        """Reasons a replay broke a contact rule: with ``force_limit`` None any touch of ``objects`` fails,
        otherwise a total normal force above ``force_limit`` N in some step."""
        reasons = []
        for name in objects:
            links = ", ".join(log.contact_links[name])
            if force_limit is None and log.contact_steps[name] > 0:
                reasons.append(f"touched {name} ({links}) in {log.contact_steps[name]} steps")
            elif force_limit is not None and log.max_force[name] > force_limit:
                reasons.append(f"pressed on {name} with {log.max_force[name]:.1f} N > {force_limit} N ({links})")
        return reasons

    @property
    def parameter_names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def bounds(self) -> dict[str, tuple[float, float]]:
        """``{name: (low, high)}`` of every task parameter."""
        return {p.name: (p.low, p.high) for p in self.parameters}

    def validate(self, parameters: dict[str, float], outside_range: bool = False) -> dict[str, float]:
        """Check names and bounds; return the parameters as floats in declared order, or raise :class:`ConfigError`.

        ``outside_range``: a probe scene past the demonstrated range, checked against what the simulator can build
        (:attr:`TaskParameter.buildable`) instead of the bounds."""
        names = self.parameter_names
        given = set(parameters)
        if given != set(names):
            missing = sorted(set(names) - given)
            unknown = sorted(given - set(names))
            raise ConfigError(
                f"task {self.name!r} takes parameters {names}; missing {missing}, unknown {unknown}"
            )
        checked = {}
        for p in self.parameters:
            value = float(parameters[p.name])
            low, high = p.buildable if outside_range else (p.low, p.high)
            tolerance = 1e-9 * max(1.0, abs(p.high - p.low))
            if not np.isfinite(value) or value < low - tolerance or value > high + tolerance:
                what = "what the simulator can build" if outside_range else "its bounds"
                hint = "" if outside_range else " (--outside-range builds probe scenes past them)"
                raise ConfigError(f"task {self.name!r}: parameter {p.name} = {value} {p.unit} is outside {what} [{low}, {high}] {p.unit}{hint}")
            if p.integer and value != round(value):
                raise ConfigError(f"task {self.name!r}: parameter {p.name} = {value} must be a whole number")
            checked[p.name] = float(round(value)) if p.integer else value
        return checked

    def grid(self, size: int) -> list[dict[str, float]]:
        """Every combination of ``size`` evenly spaced values per parameter, bounds included: ``size**m`` scenes.

        Ordered with the last parameter varying fastest. ``size`` 3 is the training grid, 4 and 5 test grids.
        """
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 2 <= size <= MAX_GRID:
            raise ConfigError(f"grid size must be an integer from 2 to {MAX_GRID}, got {size!r}")
        axes = [np.linspace(p.low, p.high, int(size)) for p in self.parameters]
        for axis, p in zip(axes, self.parameters):
            if p.integer and not np.allclose(axis, np.round(axis)):
                raise ConfigError(
                    f"task {self.name!r}: a grid of {size} values of {p.name} from {p.low:g} to {p.high:g} is not made "
                    f"of whole numbers; choose a size with (high - low) divisible by size - 1"
                )
        return [dict(zip(self.parameter_names, map(float, values))) for values in itertools.product(*axes)]

    def sample(self, count: int, seed: int) -> list[dict[str, float]]:
        """``count`` scenes drawn uniformly inside the bounds with ``numpy.random.default_rng(seed)``."""
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ConfigError(f"the number of random scenes must be a positive integer, got {count!r}")
        rng = np.random.default_rng(seed)
        lows = np.array([p.low for p in self.parameters])
        highs = np.array([p.high for p in self.parameters])
        draws = rng.uniform(lows, highs, size=(int(count), len(lows)))
        for column, p in enumerate(self.parameters):
            if p.integer:  # every whole number equally likely, bounds included
                draws[:, column] = np.floor(p.low + (draws[:, column] - p.low) / (p.high - p.low) * (p.high - p.low + 1))
                draws[:, column] = np.minimum(draws[:, column], p.high)
        return [dict(zip(self.parameter_names, map(float, row))) for row in draws]

    def sequence(self, count: int, step: float, seed: int, turn: float = 0.3) -> list[dict[str, float]]:
        """``count`` consecutive frames of a scene that moves: the task parameters (every one a length in m) walk
        ``step`` m per frame (Euclidean, over all parameters) from a uniform draw inside the bounds, in a direction
        that turns a little each frame (Gaussian noise of scale ``turn`` on the unit direction) and is mirrored off
        the bounds, so every frame stays inside them. Deterministic by ``seed``.
        """
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 2:
            raise ConfigError(f"a sequence needs at least 2 frames, got {count!r}")
        odd = [f"{p.name} ({'whole numbers' if p.integer else p.unit})" for p in self.parameters if p.integer or p.unit != "m"]
        if odd:
            raise ConfigError(f"task {self.name!r} cannot move in a sequence: its parameters {', '.join(odd)} are not lengths in m")
        lows, highs = np.array([p.low for p in self.parameters]), np.array([p.high for p in self.parameters])
        if not (np.isfinite(step) and 0 < step <= (highs - lows).min() / 2):
            raise ConfigError(f"the sequence step must be > 0 and at most half the smallest parameter range ({(highs - lows).min() / 2 * 1000:g} mm), got {step * 1000:g} mm")
        rng = np.random.default_rng(seed)
        position = rng.uniform(lows, highs)
        direction = rng.normal(size=len(lows))
        frames = [position]
        for _ in range(int(count) - 1):
            direction = direction / np.linalg.norm(direction) + turn * rng.normal(size=len(lows))
            direction /= np.linalg.norm(direction)
            ahead = position + step * direction
            direction[(ahead < lows) | (ahead > highs)] *= -1.0  # mirrored: inside again, as the step is <= half a range
            position = position + step * direction
            frames.append(position)
        return [dict(zip(self.parameter_names, map(float, row))) for row in frames]
