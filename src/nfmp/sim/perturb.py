"""Scenes as a real camera sees them: the perturbations of ``nfmp generate --perturb`` and their per-scene draws.

A real workcell's light changes over a day, its camera is bumped by a few millimetres, its images carry sensor
noise and compression, its table has other things on it, and its depth cameras lose pixels at edges and are
calibrated a little off. Each of these is one named perturbation with a documented unit and range
(:data:`PERTURBATIONS`), off by default; :class:`Perturbations` holds the levels of a dataset (``--perturb
light=0.3,noise=3`` or ``--perturb realistic``, :data:`REALISTIC`). Every scene draws its own light, camera pose,
colours, clutter and noise from the dataset's seed and its index (:meth:`Perturbations.draw`), so a dataset is
reproduced from its seed, and a perturbed set holds the same scenes (task parameters, distractors) as the clean set
of the same seed. What each scene drew is kept in the dataset's metadata (:meth:`ScenePerturbation.to_dict`).

The physics never changes: a perturbation changes what the camera sees, not where the task's objects are; the
clutter objects are real solids that the replay rebuilds (``metadata["distractor_objects"]``), placed away from
every expert path.
"""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nfmp.errors import ConfigError
from nfmp.sim.camera import CameraConfig
from nfmp.sim.world import ROBOT_BASE, TABLE_RGBA, TABLE_TOP_Z, TABLE_X, TABLE_Y, Solid

if TYPE_CHECKING:  # the tasks import SciPy; the command line's help text needs only this module's table
    from nfmp.sim.tasks.base import Distractor, Task

PERTURBATION_STREAM = 31
"""Mixed into every scene's random generator (``[seed, PERTURBATION_STREAM, index]``) so that the perturbations
draw from a stream of their own: the scenes and distractors stay those of the clean set with the same seed."""
CLUTTER_STREAM = 1
"""The ``part`` of :meth:`Perturbations.rng` that places clutter (its draws do not shift the other draws)."""
LIGHT_DIRECTION_DEG = 20.0 / 0.3
"""Largest turn (deg) of the light direction per unit of ``light``: 20 deg at the realistic 0.3."""
LIGHT_TEMPERATURE_K = 5000.0
"""Largest change of the light's colour temperature (K) from :data:`NEUTRAL_TEMPERATURE_K` per unit of ``light``."""
NEUTRAL_TEMPERATURE_K = 6500.0
CAMERA_DEG_PER_MM = 0.1
"""``camera=`` turns the camera by up to a tenth of its shift: 5 mm and 0.5 deg."""
MAX_RECOLOURED = 16
"""``colour=`` recolours the table and up to this many objects of a scene."""
CLUTTER_PATH_CLEARANCE = 0.15
"""Least distance (m, in the table plane) from a clutter object to every expert path, the arm's reach around it."""
CLUTTER_OBJECT_CLEARANCE = 0.05
"""Least distance (m) from a clutter object to the task's objects and to another clutter object."""
CLUTTER_BASE_CLEARANCE = 0.35
"""Least distance (m) from a clutter object to the robot's base, where the arm's shoulder turns."""
CLUTTER_VIEW = 0.85
"""Clutter stands inside this share of the camera's half field of view (it is in the image, not at its rim)."""
_CLUTTER_KINDS = ("box", "cylinder", "sphere")
_TEMPERATURES_K = np.array([2000.0, 3000.0, 4000.0, 5000.0, 6500.0, 8000.0, 10000.0, 12000.0])
_TEMPERATURE_RGB = np.array(
    [
        (1.000, 0.541, 0.071),
        (1.000, 0.706, 0.420),
        (1.000, 0.820, 0.639),
        (1.000, 0.894, 0.808),
        (1.000, 0.976, 0.996),
        (0.890, 0.917, 1.000),
        (0.788, 0.843, 1.000),
        (0.743, 0.804, 1.000),
    ]
)
"""A black body's colour (sRGB, brightest channel 1) at :data:`_TEMPERATURES_K`, from the CIE 1931 observer."""


@dataclass(frozen=True)
class Perturbation:
    """One perturbation of ``--perturb``: its name on the command line, unit, range and the scenes it applies to.

    Attributes:
        name: the name in ``--perturb NAME=LEVEL``.
        unit: the unit of the level.
        low: the least level (0 or the lowest value allowed, inclusive).
        high: the largest level (inclusive).
        modality: the scene modality whose observations it changes: ``rgb`` (the scene camera's image) or ``sdf``
            (the depth views fused into a surface).
        description: what a level means, for help texts and docs.
        integer: only whole levels (a count, a JPEG quality).
    """

    name: str
    unit: str
    low: float
    high: float
    modality: str
    description: str
    integer: bool = False


PERTURBATIONS: dict[str, Perturbation] = {
    p.name: p
    for p in (
        Perturbation(
            "light", "relative", 0.0, 0.9, "rgb",
            "light intensity spread: every scene's light is 1 ± LEVEL times as bright, its direction turned by up to "
            "LEVEL × 66.7 deg (20 deg at 0.3) and its colour temperature 6500 K ± LEVEL × 5000 K",
        ),
        Perturbation("camera", "mm", 0.0, 50.0, "rgb", "camera pose jitter per scene: shifted by up to LEVEL mm and turned by up to LEVEL / 10 deg"),
        Perturbation("noise", "grey levels", 0.0, 50.0, "rgb", "Gaussian image noise, standard deviation in grey levels (0-255)"),
        Perturbation("jpeg", "quality", 5, 100, "rgb", "JPEG compression of every image at this quality (100: best; lower is worse)", integer=True),
        Perturbation("clutter", "objects", 0, 8, "rgb", "this many objects the task does not involve on the table, in the image and away from every expert path", integer=True),
        Perturbation("colour", "relative", 0.0, 0.5, "rgb", "table and object colours: every RGB channel of the table and of each task object scaled by 1 ± LEVEL"),
        Perturbation("depth-noise", "mm", 0.0, 20.0, "sdf", "Gaussian noise (standard deviation, mm) on every depth pixel (as --depth-noise)"),
        Perturbation("depth-edge", "share", 0.0, 1.0, "sdf", "share of the depth pixels on depth edges (a 10 mm step to a neighbour) left without a measurement"),
        Perturbation("depth-pose", "mm", 0.0, 50.0, "sdf", "pose error of every depth camera in cameras.json: the recorded pose shifted by up to LEVEL mm and turned by up to LEVEL / 10 deg from the true one"),
    )
}
"""Every perturbation by name; each is off (level 0) unless given."""

REALISTIC: dict[str, dict[str, float]] = {
    "rgb": {"light": 0.3, "camera": 5.0, "noise": 3.0, "jpeg": 85, "clutter": 2},
    "sdf": {"depth-noise": 3.0, "depth-edge": 0.05},
}
"""``--perturb realistic`` per scene modality: light intensity ± 30 % and direction ± 20 deg, camera 5 mm / 0.5
deg, noise σ 3 grey levels and JPEG 85, two clutter objects; for depth, 3 mm noise and 5 % edge dropout."""


@dataclass(frozen=True)
class ScenePerturbation:
    """What one scene drew (:meth:`Perturbations.draw`).

    Attributes:
        light_gain: factor on the light's ambient, diffuse and specular shading.
        light_turn: rotation vector ``(3,)`` (rad) that turns the camera's light direction.
        temperature_k: the light's colour temperature (K).
        camera_shift: translation ``(3,)`` m of the scene camera.
        camera_turn: rotation vector ``(3,)`` rad of the scene camera about its own position.
        table_gain: RGB factors ``(3,)`` on the table's colour.
        object_gains: RGB factors ``(MAX_RECOLOURED, 3)`` on the colours of the scene's objects, in the order they
            were built.
        noise_seed: seed of the image noise.
    """

    light_gain: float
    light_turn: np.ndarray
    temperature_k: float
    camera_shift: np.ndarray
    camera_turn: np.ndarray
    table_gain: np.ndarray
    object_gains: np.ndarray
    noise_seed: int

    def to_dict(self) -> dict:
        """JSON form of the draws (kept per demo in ``metadata["perturbed_scenes"]``): mm and deg."""
        return {
            "light_gain": self.light_gain,
            "light_turn_deg": float(np.degrees(np.linalg.norm(self.light_turn))),
            "temperature_k": self.temperature_k,
            "camera_shift_mm": (1000 * self.camera_shift).tolist(),
            "camera_turn_deg": float(np.degrees(np.linalg.norm(self.camera_turn))),
            "table_gain": self.table_gain.tolist(),
        }


@dataclass(frozen=True)
class Perturbations:
    """The levels of every perturbation of a dataset (:data:`PERTURBATIONS`; 0 is off). Field names are the
    command-line names with ``_`` for ``-``.

    Attributes:
        light: relative intensity spread (and with it the light's direction and colour temperature).
        camera: camera pose jitter, mm (and a tenth of it in deg).
        noise: Gaussian image noise, grey levels.
        jpeg: JPEG quality (0: no compression).
        clutter: clutter objects per scene.
        colour: relative spread of the table's and objects' colours.
        depth_noise: depth noise, mm.
        depth_edge: share of depth-edge pixels dropped.
        depth_pose: depth cameras' recorded pose error, mm (and a tenth of it in deg).
    """

    light: float = 0.0
    camera: float = 0.0
    noise: float = 0.0
    jpeg: int = 0
    clutter: int = 0
    colour: float = 0.0
    depth_noise: float = 0.0
    depth_edge: float = 0.0
    depth_pose: float = 0.0

    @classmethod
    def parse(cls, text: str, modality: str, option: str = "--perturb") -> Perturbations:
        """The levels of ``NAME=LEVEL,...``; ``realistic`` stands for :data:`REALISTIC` of ``modality`` (and may be
        followed by levels that replace some of it, ``realistic,noise=6``). :class:`ConfigError` naming ``option``
        for an unknown name, a malformed or out-of-range level, a name given twice."""
        levels: dict[str, float] = {}
        given: set[str] = set()
        for item in (part.strip() for part in str(text).split(",")):
            if item == "realistic":
                if levels:
                    raise ConfigError(f"{option}: 'realistic' comes first, before the levels that replace some of it")
                levels.update(REALISTIC[modality])
                continue
            name, equals, value = item.partition("=")
            name = name.strip()
            if not equals:
                raise ConfigError(f"{option}: expected NAME=LEVEL or 'realistic', got {item!r}")
            if name not in PERTURBATIONS:
                raise ConfigError(f"{option}: unknown perturbation {name!r}; known: {', '.join(PERTURBATIONS)}, or 'realistic'")
            if name in given:
                raise ConfigError(f"{option}: {name} is given twice")
            given.add(name)
            try:
                levels[name] = float(value)
            except ValueError:
                raise ConfigError(f"{option}: {name}={value.strip()!r} is not a number") from None
        return cls.of(levels, option)

    @classmethod
    def of(cls, levels: dict[str, float], option: str = "--perturb") -> Perturbations:
        """The perturbations with ``levels`` (``{command-line name: level}``), checked against their ranges."""
        values = {}
        for name, level in levels.items():
            spec = PERTURBATIONS.get(name)
            if spec is None:
                raise ConfigError(f"{option}: unknown perturbation {name!r}; known: {', '.join(PERTURBATIONS)}")
            level = float(level)
            if not (np.isfinite(level) and spec.low <= level <= spec.high) or (spec.integer and level != round(level)):
                whole = "a whole number " if spec.integer else ""
                raise ConfigError(f"{option}: {name}={level:g} is outside its range; give {whole}{spec.low:g} to {spec.high:g} {spec.unit}")
            values[name.replace("-", "_")] = int(round(level)) if spec.integer else level
        return cls(**values)

    def levels(self) -> dict[str, float]:
        """``{command-line name: level}`` of every perturbation that is on."""
        return {name: getattr(self, name.replace("-", "_")) for name in PERTURBATIONS if getattr(self, name.replace("-", "_"))}

    @property
    def active(self) -> bool:
        """Whether any perturbation is on."""
        return bool(self.levels())

    def check_task(self, task: Task, option: str = "--perturb") -> None:
        """Refuse a perturbation ``task`` cannot apply (one of another scene modality), naming ``option``."""
        foreign = [name for name in self.levels() if PERTURBATIONS[name].modality != task.scene_modality]
        if foreign:
            seen = "depth cameras fused into a surface" if task.scene_modality == "sdf" else "an RGB camera"
            raise ConfigError(f"{option}: task {task.name!r} is observed by {seen}; it cannot apply {', '.join(foreign)}")

    def scaled(self, factor: float) -> Perturbations:
        """These levels ``factor`` times as strong (``jpeg``: its loss, 100 minus the quality; ``clutter`` rounded),
        e.g. twice the realistic levels; clipped to each range."""
        levels = {}
        for name, level in self.levels().items():
            spec = PERTURBATIONS[name]
            value = 100 - factor * (100 - level) if name == "jpeg" else factor * level
            value = float(np.clip(round(value) if spec.integer else value, spec.low, spec.high))
            if value != 0:
                levels[name] = value
        return Perturbations.of(levels)

    def to_dict(self) -> dict:
        """JSON form for a dataset's metadata: ``{name: {"level": ..., "unit": ...}}`` of every one that is on."""
        return {name: {"level": level, "unit": PERTURBATIONS[name].unit} for name, level in self.levels().items()}

    def rng(self, seed: int, index: int, part: int = 0) -> np.random.Generator:
        """The random generator of scene ``index``'s perturbations in a dataset generated with ``seed`` (``part``:
        0 for :meth:`draw`, :data:`CLUTTER_STREAM` for :func:`place_clutter`)."""
        return np.random.default_rng([int(seed), PERTURBATION_STREAM, int(index), int(part)])

    def draw(self, rng: np.random.Generator) -> ScenePerturbation:
        """One scene's light, scene camera pose, colours (of up to :data:`MAX_RECOLOURED` objects) and noise seed;
        the draws of a perturbation that is off are neutral (no light turn, no shift, gains of 1)."""
        light_axis = _unit(rng.normal(size=3))
        light_angle = np.radians(LIGHT_DIRECTION_DEG * self.light) * rng.uniform()
        shift, turn = pose_jitter(rng, self.camera)
        return ScenePerturbation(
            light_gain=float(1 + self.light * rng.uniform(-1, 1)),
            light_turn=light_axis * light_angle,
            temperature_k=float(NEUTRAL_TEMPERATURE_K + LIGHT_TEMPERATURE_K * self.light * rng.uniform(-1, 1)),
            camera_shift=shift,
            camera_turn=turn,
            table_gain=1 + self.colour * rng.uniform(-1, 1, 3),
            object_gains=1 + self.colour * rng.uniform(-1, 1, (MAX_RECOLOURED, 3)),
            noise_seed=int(rng.integers(2**31)),
        )


def pose_jitter(rng: np.random.Generator, mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A camera pose error of up to ``mm``: a shift ``(3,)`` m of uniform length up to ``mm`` in a uniform
    direction, and a rotation vector ``(3,)`` rad of up to :data:`CAMERA_DEG_PER_MM` × ``mm`` degrees."""
    shift = _unit(rng.normal(size=3)) * mm / 1000 * rng.uniform()
    turn = _unit(rng.normal(size=3)) * np.radians(CAMERA_DEG_PER_MM * mm) * rng.uniform()
    return shift, turn


def perturbed_camera(camera: CameraConfig, scene: ScenePerturbation) -> CameraConfig:
    """``camera`` moved and turned by ``scene``'s pose jitter, lit by its light (brightness, direction, colour)."""
    from scipy.spatial.transform import Rotation

    turn = Rotation.from_rotvec(scene.camera_turn)
    eye = np.add(camera.eye, scene.camera_shift)
    target = eye + turn.apply(np.subtract(camera.target, camera.eye))
    direction = Rotation.from_rotvec(scene.light_turn).apply(camera.light_direction)
    return dataclasses.replace(
        camera,
        eye=tuple(map(float, eye)),
        target=tuple(map(float, target)),
        up=tuple(map(float, turn.apply(camera.up))),
        light_direction=tuple(map(float, direction)),
        light_colour=tuple(map(float, light_colour(scene.temperature_k))),
        light_ambient=camera.light_ambient * scene.light_gain,
        light_diffuse=camera.light_diffuse * scene.light_gain,
        light_specular=camera.light_specular * scene.light_gain,
    )


def perturbed_pose(camera_to_world: np.ndarray, shift: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """A ``(4, 4)`` camera pose moved by ``shift`` ``(3,)`` m and turned about its own position by the rotation
    vector ``turn`` ``(3,)`` rad (:func:`pose_jitter`)."""
    from scipy.spatial.transform import Rotation

    pose = np.array(camera_to_world, dtype=np.float64)
    pose[:3, :3] = Rotation.from_rotvec(turn).as_matrix() @ pose[:3, :3]
    pose[:3, 3] += shift
    return pose


def light_colour(temperature_k: float) -> np.ndarray:
    """RGB gains ``(3,)`` of light at ``temperature_k`` relative to :data:`NEUTRAL_TEMPERATURE_K` (white there)."""
    colour = np.array([np.interp(temperature_k, _TEMPERATURES_K, _TEMPERATURE_RGB[:, k]) for k in range(3)])
    neutral = np.array([np.interp(NEUTRAL_TEMPERATURE_K, _TEMPERATURES_K, _TEMPERATURE_RGB[:, k]) for k in range(3)])
    gains = colour / neutral
    return gains / gains.max()


def finish_image(image: np.ndarray, perturbations: Perturbations, scene: ScenePerturbation) -> np.ndarray:
    """The rendered ``(H, W, 3)`` uint8 ``image`` as the sensor delivers it: Gaussian noise, then JPEG compression
    (Pillow), as a camera's pipeline does; unchanged where both are off."""
    if perturbations.noise > 0:
        noise = np.random.default_rng(scene.noise_seed).normal(0.0, perturbations.noise, image.shape)
        image = np.clip(np.rint(image + noise), 0, 255).astype(np.uint8)
    if perturbations.jpeg:
        from PIL import Image

        buffer = io.BytesIO()
        Image.fromarray(image).save(buffer, format="JPEG", quality=int(perturbations.jpeg))
        image = np.asarray(Image.open(io.BytesIO(buffer.getvalue())).convert("RGB"), dtype=np.uint8)
    return image


def recolour(world, bodies: list[int], scene: ScenePerturbation | None) -> None:
    """Scale the table's colour :data:`~nfmp.sim.world.TABLE_RGBA` and each of ``bodies``' by ``scene``'s colour
    gains (the table is set on every call, so a scene never keeps the last one's colour; ``scene`` None gives the
    table its own colour back)."""
    client = world.client
    gain = np.ones(3) if scene is None else scene.table_gain
    rgb = np.clip(np.multiply(TABLE_RGBA[:3], gain), 0, 1)
    client.changeVisualShape(world.table, -1, rgbaColor=[*map(float, rgb), 1.0])
    for body, gain in zip(bodies, () if scene is None else scene.object_gains):
        shapes = client.getVisualShapeData(body)
        if shapes:
            rgba = shapes[0][7]
            client.changeVisualShape(body, -1, rgbaColor=[*map(float, np.clip(np.multiply(rgba[:3], gain), 0, 1)), rgba[3]])


def place_clutter(task: Task, world, parameters: dict[str, float], bodies: list[int], count: int, rng: np.random.Generator, camera: CameraConfig) -> list[Distractor]:
    """``count`` clutter objects (boxes, cylinders or spheres of random colour, 3-6 cm wide, 3-8 cm tall) on the
    table of the scene built in ``world``: in ``camera``'s view, at least :data:`CLUTTER_PATH_CLEARANCE` from every
    expert path of every mode, :data:`CLUTTER_OBJECT_CLEARANCE` from the task's ``bodies`` and each other and
    :data:`CLUTTER_BASE_CLEARANCE` from the robot base. :class:`ConfigError` where the table has no room."""
    from nfmp.sim.tasks.base import Distractor

    paths = [task.waypoints(parameters, mode)[:, :2] if mode else task.waypoints(parameters)[:, :2] for mode in task.modes]
    boxes = []
    for body in bodies:
        low, high = world.client.getAABB(body)
        if high[0] - low[0] < 1.0 and high[1] - low[1] < 1.0:  # not a floor or a ground plane under everything
            boxes.append((np.array(low[:2]), np.array(high[:2])))
    placed: list[Distractor] = []
    for _ in range(int(count)):
        for _attempt in range(2000):
            kind = _CLUTTER_KINDS[rng.integers(len(_CLUTTER_KINDS))]
            width, height = float(rng.uniform(0.03, 0.06)), float(rng.uniform(0.03, 0.08))
            size = {"cylinder": (width / 2, width / 2, height), "sphere": (width / 2,) * 3, "box": (width, width, height)}[kind]
            solid = Solid(kind, size, (*map(float, rng.uniform(0.1, 0.9, 3)), 1.0))
            point = np.array([rng.uniform(TABLE_X[0] + 0.1, TABLE_X[1] - 0.1), rng.uniform(TABLE_Y[0] + 0.1, TABLE_Y[1] - 0.1)])
            r = solid.radius
            clear = (
                np.hypot(*(point - ROBOT_BASE[:2])) > CLUTTER_BASE_CLEARANCE + r
                and all(_path_distance(point, path) > CLUTTER_PATH_CLEARANCE + r for path in paths)
                and all(np.linalg.norm(np.maximum(np.maximum(low - point, point - high), 0)) > CLUTTER_OBJECT_CLEARANCE + r for low, high in boxes)
                and all(np.hypot(point[0] - o.x, point[1] - o.y) > CLUTTER_OBJECT_CLEARANCE + r + o.solid.radius for o in placed)
                and _in_view(camera, (point[0], point[1], TABLE_TOP_Z + solid.height / 2))
            )
            if clear:
                placed.append(Distractor(solid, float(point[0]), float(point[1])))
                break
        else:
            raise ConfigError(f"--perturb clutter={count}: no free table space in view for {count} clutter objects in {task.name} scene {parameters}")
    return placed


def _path_distance(point: np.ndarray, path: np.ndarray) -> float:
    """Distance (m) from ``point`` ``(2,)`` to the polyline ``path`` ``(K, 2)``."""
    start, end = path[:-1], path[1:]
    along = end - start
    length = np.maximum((along**2).sum(1), 1e-12)
    t = np.clip(((point - start) * along).sum(1) / length, 0, 1)
    return float(np.min(np.linalg.norm(start + t[:, None] * along - point, axis=1)))


def _in_view(camera: CameraConfig, point) -> bool:
    """Whether ``point`` ``(3,)`` lies inside :data:`CLUTTER_VIEW` of ``camera``'s half field of view."""
    eye = np.asarray(camera.eye)
    forward = _unit(np.subtract(camera.target, eye))
    right = _unit(np.cross(forward, camera.up))
    up = np.cross(right, forward)
    offset = np.subtract(point, eye)
    depth = offset @ forward
    limit = CLUTTER_VIEW * np.tan(np.radians(camera.fov_deg) / 2) * depth
    return bool(depth > 0 and abs(offset @ right) < limit and abs(offset @ up) < limit)


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)
