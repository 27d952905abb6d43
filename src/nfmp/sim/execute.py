"""Replaying joint trajectories on the simulated robot and judging success per scene.

A trajectory ``(T, 6)`` on normalised time [0, 1] is stretched over :data:`EXECUTION_TIME` seconds. The robot
is first placed at the trajectory's first configuration; then, at every physics step, the joint targets are the
linear interpolation of the trajectory at that time (with its slope as feed-forward velocity) for PyBullet's
position motors, followed by :data:`SETTLE_TIME` seconds holding the last configuration. Contacts between the
robot (including the gripper and a held peg) and each task object are recorded at every step; the task judges
the log.

A task whose motions are tool-centre-point positions (``motion_space`` ``position``, ``(T, 3)`` m) has them turned
into joints first, by IK at every row seeded with the previous row's solution (the first with the task's home
pose), the way its expert was planned. A scene with a carried object (a cube to pick and place) grasps it at the
start if the tool centre point is within :data:`GRASP_TOLERANCE` of it: a fixed constraint then holds it to the
tool (the gripper's collisions with it are off, the fingers stand closed around it) until the motion ends, when
it is released and falls for the settle time. Its contacts with the task's objects are recorded while held.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from nfmp.errors import ConfigError
from nfmp.sim.experts import follow_path, home_joints
from nfmp.sim.tasks import Distractor, Scene, Task, get_task
from nfmp.sim.tasks.base import GRASP_TOLERANCE, ReplayLog
from nfmp.sim.world import TIME_STEP, World

EXECUTION_TIME = 5.0
"""Seconds of simulated time over which a whole trajectory (t from 0 to 1) is replayed."""
SETTLE_TIME = 0.5
"""Seconds the last configuration is held before the end state is judged."""
CONTACT_DISTANCE = 0.0
"""A contact point counts as touching when its signed distance (m) is at most this (penetration is negative)."""
PATH_TOLERANCE = 0.002
"""Largest IK position error (m) accepted when a position trajectory is turned into joints for replay."""


@dataclass
class SceneResult:
    """The outcome for one scene: its demo name, task parameters, ``success``, failure ``reasons`` and measurements."""

    name: str
    parameters: dict[str, float]
    success: bool
    reasons: list[str]
    details: dict[str, float]


@dataclass
class ExecutionReport:
    """Per-scene results and the overall success rate of one batch of trajectories."""

    task: str
    scenes: list[SceneResult]
    thresholds: dict[str, float] = field(default_factory=dict)

    @property
    def success_rate(self) -> float:
        return float(np.mean([s.success for s in self.scenes])) if self.scenes else 0.0

    def to_dict(self) -> dict:
        """A JSON-serialisable dict: ``task``, ``success_rate``, ``num_success``, ``num_scenes``, ``thresholds``, ``scenes``."""
        return {
            "task": self.task,
            "success_rate": self.success_rate,
            "num_success": int(sum(s.success for s in self.scenes)),
            "num_scenes": len(self.scenes),
            "thresholds": dict(self.thresholds),
            "scenes": [asdict(s) for s in self.scenes],
        }

    def format_table(self) -> str:
        """A plain-text table, one row per scene, and the overall rate."""
        names = list(self.scenes[0].parameters) if self.scenes else []
        header = ["scene", *names, "result", "reasons"]
        rows = [
            [s.name, *(f"{s.parameters[n]:.3f}" for n in names), "ok" if s.success else "FAIL", "; ".join(s.reasons)]
            for s in self.scenes
        ]
        widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header) - 1)]
        lines = ["  ".join(str(c).ljust(w) for c, w in zip(r[:-1], widths)) + "  " + r[-1] for r in [header, *rows]]
        total = sum(s.success for s in self.scenes)
        lines.append(f"success: {total}/{len(self.scenes)} = {100 * self.success_rate:.1f} %")
        return "\n".join(lines)


def replay(world: World, scene: Scene, trajectory: np.ndarray) -> ReplayLog:
    """Replay ``trajectory`` ``(T, 6)`` rad (times ``linspace(0, 1, T)``) in the built ``scene``; return the log."""
    robot, client = world.robot, world.client
    trajectory = np.asarray(trajectory, dtype=np.float64)
    targets, velocities = _step_targets(trajectory)
    robot.reset(trajectory[0])
    grasp_distance = None if scene.carried is None else _distance_to(client, robot, scene.carried)
    grasp = _grasp(world, scene) if grasp_distance is not None and grasp_distance <= GRASP_TOLERANCE else None
    release_step = int(round(EXECUTION_TIME / TIME_STEP))
    max_force = dict.fromkeys(scene.bodies, 0.0)
    contact_steps = dict.fromkeys(scene.bodies, 0)
    contact_links: dict[str, set[str]] = {name: set() for name in scene.bodies}
    carried_steps = dict.fromkeys(scene.carried_contacts, 0)
    max_tracking = 0.0
    for step, (target, velocity) in enumerate(zip(targets, velocities)):
        if grasp is not None and step == release_step:
            client.removeConstraint(grasp)
            grasp = None
        robot.command(target, velocity)
        world.step()
        max_tracking = max(max_tracking, float(np.max(np.abs(robot.joint_positions() - target))))
        for name, body in scene.bodies.items():
            points = _touching(client, robot.body, body)
            if points:
                contact_steps[name] += 1
                max_force[name] = max(max_force[name], float(sum(pt[9] for pt in points)))
                contact_links[name].update(robot.link_names[pt[3]] for pt in points)
        if grasp is not None:
            for name in scene.carried_contacts:
                carried_steps[name] += bool(_touching(client, scene.carried, scene.bodies[name]))
    carried = scene.carried is not None
    return ReplayLog(
        max_force=max_force,
        contact_steps=contact_steps,
        contact_links={name: sorted(links) for name, links in contact_links.items()},
        final_tcp=robot.tcp_pose()[0],
        max_tracking_error=max_tracking,
        grasp_distance=grasp_distance,
        carried_contact_steps=carried_steps,
        carried_final=np.array(client.getBasePositionAndOrientation(scene.carried)[0]) if carried else None,
    )


def _touching(client, body_a: int, body_b: int) -> list:
    """Contact points between two bodies at most :data:`CONTACT_DISTANCE` apart."""
    return [pt for pt in client.getContactPoints(bodyA=body_a, bodyB=body_b) if pt[8] <= CONTACT_DISTANCE]


def _distance_to(client, robot, body: int) -> float:
    """Distance (m) from the tool centre point to the origin of ``body``."""
    return float(np.linalg.norm(robot.tcp_pose()[0] - client.getBasePositionAndOrientation(body)[0]))


def _grasp(world: World, scene: Scene) -> int:
    """Hold the scene's carried object to the tool where it is now; returns the fixed constraint's id."""
    robot, client = world.robot, world.client
    tcp_position, tcp_orientation = robot.tcp_pose()
    position, orientation = client.getBasePositionAndOrientation(scene.carried)
    for link in robot.link_names:
        client.setCollisionFilterPair(robot.body, scene.carried, link, -1, 0)
    inverse = client.invertTransform(tcp_position.tolist(), tcp_orientation.tolist())
    offset, rotation = client.multiplyTransforms(inverse[0], inverse[1], position, orientation)
    constraint = client.createConstraint(
        robot.body, robot.tcp_link, scene.carried, -1, client.JOINT_FIXED, [0, 0, 0], offset, [0, 0, 0], rotation
    )
    client.changeConstraint(constraint, maxForce=200.0)
    return constraint


def _step_targets(trajectory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-physics-step joint targets and feed-forward velocities, both ``(steps, 6)``, for a ``(T, 6)`` trajectory.

    Linear interpolation over :data:`EXECUTION_TIME`, then :data:`SETTLE_TIME` holding the last row at rest.
    """
    times = np.linspace(0.0, 1.0, len(trajectory))
    moving = int(round(EXECUTION_TIME / TIME_STEP))
    settle = int(round(SETTLE_TIME / TIME_STEP))
    t = np.arange(1, moving + 1) / moving
    targets = np.stack([np.interp(t, times, column) for column in trajectory.T], axis=1)
    slopes = np.diff(trajectory, axis=0) / np.diff(times)[:, None] / EXECUTION_TIME
    segment = np.minimum(np.searchsorted(times, t, side="right") - 1, len(trajectory) - 2)
    velocities = slopes[segment]
    targets = np.vstack([targets, np.repeat(trajectory[-1:], settle, axis=0)])
    velocities = np.vstack([velocities, np.zeros((settle, trajectory.shape[1]))])
    return targets, velocities


def execute_scene(
    task: Task,
    world: World,
    name: str,
    parameters: dict[str, float],
    trajectory: np.ndarray,
    distractors: list[Distractor] = (),
    outside_range: bool = False,
) -> SceneResult:
    """Build the scene for ``parameters`` (with ``distractors``; ``outside_range``: a probe scene past the task's
    bounds, :meth:`~nfmp.sim.tasks.Task.validate`), replay ``trajectory`` and judge it.

    ``trajectory``: ``(T, 6)`` joint angles (rad), or ``(T, 3)`` tool centre point positions (m) for a task whose
    ``motion_space`` is ``position`` (turned into joints by IK first; a path IK cannot follow fails).
    """
    scene = task.build_with(world, task.validate(parameters, outside_range), distractors)
    if task.motion_space == "position":
        trajectory, errors = follow_path(world.robot, trajectory, home_joints(task, world.robot))
        if errors.max() > PATH_TOLERANCE:
            worst = int(np.argmax(errors))
            reason = (
                f"IK cannot follow the path: {1000 * errors[worst]:.0f} mm off at t = {worst / (len(errors) - 1):.2f} "
                f"(out of the arm's reach)"
            )
            return SceneResult(name, dict(scene.parameters), False, [reason], {"max_ik_error_mm": float(1000 * errors.max())})
    return judged_replay(task, world, name, scene, trajectory)


def judged_replay(task: Task, world: World, name: str, scene: Scene, joints: np.ndarray) -> SceneResult:
    """Replay joint angles ``joints`` ``(T, 6)`` rad in the freshly built ``scene`` and judge it."""
    log = replay(world, scene, joints)
    verdict = task.judge(scene, log)
    details = verdict.details | {"max_tracking_error_deg": float(np.degrees(log.max_tracking_error))}
    return SceneResult(name, dict(scene.parameters), verdict.success, verdict.reasons, details)


def execute_trajectories(
    task_name: str,
    dataset,
    trajectories: np.ndarray | None = None,
    *,
    modes: list[np.ndarray] | None = None,
    world: World | None = None,
    progress: bool = False,
) -> ExecutionReport:
    """Replay one trajectory per scene of ``dataset`` and report success.

    Args:
        task_name: a simulated task (:data:`nfmp.sim.tasks.TASKS`); must match ``dataset.task``.
        dataset: a :class:`nfmp.data.DemonstrationSet` whose demos carry the task parameters of their scenes (and,
            in ``metadata["distractor_objects"]``, the objects added to each scene).
        trajectories: ``(S, T, n)`` one per demo in dataset order, on ``linspace(0, 1, T)``: joint angles in rad
            (n = 6), or positions in m (n = 3) for a task whose ``motion_space`` is ``position``. ``None`` replays
            the dataset's own (expert) trajectories, every one of a scene with several.
        modes: instead of ``trajectories``, every mode of each scene, ``(K_i, T, n)`` per demo in dataset order
            (best first, as ``nfmp predict --modes all`` writes them); each is replayed, reported as ``<demo>#k``.
        world: a world built for this task to reuse (otherwise one is made and closed).
        progress: show a progress bar.

    Returns:
        An :class:`ExecutionReport`; ``report.to_dict()`` is JSON-serialisable.
    """
    task = get_task(task_name)
    if dataset.task != task.name:
        raise ConfigError(f"the dataset is for task {dataset.task!r}, not {task.name!r}")
    by_scene = scene_distractors(dataset)
    outside_range = bool(dataset.metadata.get("outside_range", False))
    if modes is not None:
        if trajectories is not None:
            raise ConfigError("give the trajectories of one mode per scene or every mode of each scene, not both")
        if len(modes) != len(dataset):
            raise ConfigError(f"got the modes of {len(modes)} scenes for a dataset of {len(dataset)} scenes")
        replays = [
            (f"{demo.name}#{k}", demo.task_parameters, by_scene[demo.name], trajectory)
            for demo, every in zip(dataset.demos, modes)
            for k, trajectory in enumerate(check_trajectories(every, len(every), motion_dimension(task)))
        ]
    else:
        if trajectories is None:
            distractors = [by_scene[d.name] for d in dataset.demos for _ in d.trajectories]
            dataset = dataset.one_trajectory_per_demo()
            trajectories = dataset.trajectories(len(dataset.demos[0].trajectories[0].times))
        else:
            distractors = [by_scene[d.name] for d in dataset.demos]
        trajectories = check_trajectories(trajectories, len(dataset), motion_dimension(task))
        replays = [(d.name, d.task_parameters, extra, t) for d, extra, t in zip(dataset.demos, distractors, trajectories)]
    own_world = world is None
    world = world or World(task.robot_config())
    try:
        items = replays
        if progress:
            from tqdm import tqdm

            items = tqdm(replays, desc=f"execute {task.name}", unit="scene")
        scenes = [execute_scene(task, world, name, parameters, trajectory, extra, outside_range) for name, parameters, extra, trajectory in items]
    finally:
        if own_world:
            world.close()
    return ExecutionReport(task.name, scenes, thresholds=thresholds(task))


def scene_distractors(dataset) -> dict[str, list[Distractor]]:
    """``{demo name: its distractor objects}`` from ``dataset.metadata["distractor_objects"]`` (none where absent)."""
    stored = dataset.metadata.get("distractor_objects") or {}
    if not isinstance(stored, dict) or not all(isinstance(items, list) for items in stored.values()):
        raise ConfigError("dataset metadata 'distractor_objects' must map demo names to lists of objects")
    return {demo.name: [Distractor.from_dict(item) for item in stored.get(demo.name, [])] for demo in dataset.demos}


def motion_dimension(task: Task) -> int:
    """Values per trajectory row of ``task``: 6 joint angles, or 3 coordinates of a position."""
    return 3 if task.motion_space == "position" else 6


def thresholds(task: Task) -> dict[str, float]:
    """The success thresholds and replay settings of ``task``, for reports."""
    config = {k: v for k, v in vars(task.config).items() if k in ("force_limit", "min_depth", "goal_tolerance")}
    settings = {"execution_time_s": EXECUTION_TIME, "settle_time_s": SETTLE_TIME, "contact_distance_m": CONTACT_DISTANCE}
    if task.motion_space == "position":
        settings |= {"grasp_tolerance_m": GRASP_TOLERANCE, "path_tolerance_m": PATH_TOLERANCE}
    return config | settings


def check_trajectories(trajectories: np.ndarray, num_scenes: int, dimension: int = 6) -> np.ndarray:
    """Validate an ``(S, T, dimension)`` array of finite values for ``num_scenes`` scenes; raise :class:`ConfigError`."""
    array = np.asarray(trajectories, dtype=np.float64)
    if array.ndim != 3 or array.shape[2] != dimension or array.shape[1] < 2:
        raise ConfigError(f"trajectories must have shape (S, T, {dimension}) with T >= 2, got {array.shape}")
    if array.shape[0] != num_scenes:
        raise ConfigError(f"got {array.shape[0]} trajectories for a dataset of {num_scenes} scenes")
    if not np.isfinite(array).all():
        raise ConfigError("trajectories contain NaN or infinite values")
    return array


def load_mode_trajectories(path: str | os.PathLike) -> list[np.ndarray]:
    """Every mode of each scene, ``(K_i, T, n)`` per scene, from a ``.json`` that ``nfmp predict --modes all``
    wrote (``{"scenes": [{"modes": [{"trajectory": [[...]]}, ...]}, ...]}``)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: predictions file does not exist")
    try:
        scenes = json.loads(path.read_text())["scenes"]
        if not all("modes" in scene for scene in scenes):
            raise ConfigError(f"{path}: its scenes have no modes; write it with nfmp predict --modes all --out FILE.json")
        return [np.asarray([mode["trajectory"] for mode in scene["modes"]], dtype=np.float64) for scene in scenes]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{path}: expected the JSON of nfmp predict --modes all ({err})") from None


def load_trajectories(path: str | os.PathLike) -> np.ndarray:
    """Read ``(S, T, 6)`` trajectories from ``.npy`` or ``.json`` (``{"trajectories": [[[...]]]}``)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: trajectories file does not exist")
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as err:
            raise ConfigError(f"{path}: not a readable .npy array ({err})") from None
    if path.suffix.lower() == ".json":
        try:
            content = json.loads(path.read_text())
            return np.asarray(content["trajectories"], dtype=np.float64)
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{path}: expected JSON {{\"trajectories\": [[[...]]]}} of numbers ({err})") from None
    raise ConfigError(f"{path}: unsupported trajectories file type {path.suffix!r}; use .npy or .json")
