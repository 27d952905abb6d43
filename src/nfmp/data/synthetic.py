"""A small synthetic task that needs no simulator: a coloured box at (x, y) in an image, and a 3-joint reaching
motion whose shape depends smoothly (and non-linearly) on that position.

Used by tests and as a quick sanity check of the whole pipeline. Task parameters are ``x`` and ``y`` in [0, 1].
The surface variant (:func:`surface_dataset`, modality ``sdf``) shows the same task as a sphere whose centre moves
with x and whose radius grows with y, sampled from its exact signed distance.
The two-way variant (``sides=(-1, 1)``) demonstrates two right motions per scene, the same reach with a detour of
joint 2 one way or the other (as around either end of a wall), for multi-valued motion fields.
The three joints are those of a planar arm (:func:`planar_arm`, links of :data:`LINK_LENGTHS` turning about z);
``robot=True`` gives a dataset its description, so that a method can learn the motions as tool poses.
"""

from __future__ import annotations

import itertools

import numpy as np

from nfmp.codecs import SurfaceSamples
from nfmp.codecs.fusion import FusionConfig, signed_distance_samples
from nfmp.codecs.mesh import marching_cubes
from nfmp.data.demonstration import Demonstration, DemonstrationSet, Trajectory
from nfmp.kinematics import RobotDescription

JOINT_NAMES = ["joint_1", "joint_2", "joint_3"]
BOUNDS = {"x": (0.0, 1.0), "y": (0.0, 1.0)}
LINK_LENGTHS = (0.4, 0.3, 0.2)
"""Lengths (m) of the planar arm's links, each along x of its joint's frame."""
TOOL_FRAME = "tool"


def planar_arm() -> RobotDescription:
    """The synthetic task's robot: three revolute joints about z (:data:`JOINT_NAMES`, limits +-pi), links of
    :data:`LINK_LENGTHS`, and the :data:`TOOL_FRAME` link at the end of the last. Joint 2 is mounted turned by a
    quarter turn, so that the arm's singular (stretched or folded) poses, joint 2 at -+pi/2, lie outside every
    demonstrated motion: IK then follows the demonstrations' branch."""
    links = ["base", "link_1", "link_2", "link_3", TOOL_FRAME]
    offsets = (0.0, *LINK_LENGTHS)
    joints = []
    for index, (parent, child, offset) in enumerate(zip(links, links[1:], offsets)):
        kind = "fixed" if child == TOOL_FRAME else "revolute"
        name = f"{child}_mount" if kind == "fixed" else JOINT_NAMES[index]
        limit = '<limit lower="-3.14159" upper="3.14159" effort="10" velocity="2"/><axis xyz="0 0 1"/>' if kind == "revolute" else ""
        joints.append(
            f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{offset} 0 0" rpy="0 0 {np.pi / 2 if index == 1 else 0!r}"/>{limit}</joint>'
        )
    body = "".join(f'<link name="{link}"/>' for link in links) + "".join(joints)
    return RobotDescription(f'<robot name="planar_arm">{body}</robot>', TOOL_FRAME, "synthetic planar arm")


def render_scene(x: float, y: float, size: int = 32) -> np.ndarray:
    """An ``(size, size, 3)`` uint8 image: a shaded table, a fixed dark base, a red box centred by (x, y)."""
    rows, cols = np.mgrid[0:size, 0:size] / (size - 1)
    image = np.empty((size, size, 3))
    image[..., 0] = 0.55 + 0.15 * rows
    image[..., 1] = 0.55 + 0.10 * cols
    image[..., 2] = 0.60
    base = (rows - 0.85) ** 2 + (cols - 0.15) ** 2 < 0.012
    image[base] = (0.15, 0.15, 0.2)
    centre_row, centre_col = 0.2 + 0.5 * y, 0.25 + 0.5 * x
    half = 0.12
    box = (np.abs(rows - centre_row) < half) & (np.abs(cols - centre_col) < half)
    image[box] = (0.85, 0.2, 0.15)
    return np.clip(np.round(image * 255), 0, 255).astype(np.uint8)


DETOUR = 0.6
"""How far (rad) joint 2 swings out, at mid-motion, on either side of a two-way demonstration."""
TWO_WAY_IMPLICIT = (
    "model.motion.time_scale=0.5",
    "model.motion.clip=0.5",
    "model.motion.noise_scales=0.005,0.02,0.08",
    "model.motion.near_share=0.5",
    "model.motion.smoothness=0.001",
)
"""Implicit-field settings for the two-way task (``--set`` overrides): its motions span about 1 rad, several
times the 10-40 cm of the pick-and-place positions the defaults of :class:`nfmp.motions.ImplicitOptions` are set
for, so it takes wider noise, a longer clip, a softer time scale and less smoothing (measured: BENCHMARKS.md
"Implicit motion")."""


def expert_motion(x: float, y: float, steps: int = 100, side: int = 0) -> np.ndarray:
    """The ``(steps, 3)`` joint trajectory (radians) that reaches the box at (x, y); ``side`` -1 or +1 adds the
    detour of joint 2 to one side (0: none)."""
    t = np.linspace(0.0, 1.0, steps)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    bump = np.sin(np.pi * t)
    q1 = 0.2 + s * (0.9 * x - 0.3)
    q2 = -0.5 + s * 0.7 * y + 0.35 * bump * x * y + side * DETOUR * bump * (0.75 + 0.25 * x)
    q3 = 0.1 + 0.5 * bump * (1.0 - x) + s * 0.5 * y**2
    return np.stack([q1, q2, q3], axis=1)


def grid_points(grid: int) -> list[tuple[float, float]]:
    """``grid x grid`` evenly spaced (x, y) over the bounds, bounds included."""
    values = np.linspace(0.0, 1.0, grid)
    return [(float(x), float(y)) for y, x in itertools.product(values, values)]


def make_dataset(
    points: list[tuple[float, float]],
    size: int = 32,
    steps: int = 100,
    prefix: str = "demo",
    sides: tuple[int, ...] = (0,),
    robot: bool = False,
) -> DemonstrationSet:
    """A dataset with one demo per (x, y) point, one trajectory per entry of ``sides`` (see :func:`expert_motion`);
    ``robot``: with the :func:`planar_arm` description."""
    demos = [
        Demonstration(
            f"{prefix}_{i:03d}", render_scene(x, y, size), [Trajectory(expert_motion(x, y, steps, side)) for side in sides], {"x": x, "y": y}
        )
        for i, (x, y) in enumerate(points)
    ]
    return DemonstrationSet(
        task="synthetic-reach" if sides == (0,) else "synthetic-reach-two-way",
        scene_modality="rgb",
        joint_names=list(JOINT_NAMES),
        units="rad",
        demos=demos,
        task_parameter_bounds=dict(BOUNDS),
        metadata={"generator": "nfmp.data.synthetic", "image_size": size},
        robot=planar_arm() if robot else None,
    )


SURFACE_BOUNDS = np.array([[-0.15, -0.15, -0.15], [0.15, 0.15, 0.15]])
"""The scene box (m) of the surface variant."""


def sphere(x: float, y: float) -> tuple[np.ndarray, float]:
    """Centre ``(3,)`` and radius (m) of the surface variant's sphere for task parameters (x, y)."""
    return np.array([-0.05 + 0.1 * x, 0.0, 0.0]), 0.05 + 0.03 * y


def surface_scene(x: float, y: float, near: int = 6000, uniform: int = 2000, seed: int = 0) -> SurfaceSamples:
    """The sphere of (x, y) as signed-distance samples in :data:`SURFACE_BOUNDS` (its mesh: marching cubes of the
    exact distance on a 3 mm grid)."""
    centre, radius = sphere(x, y)

    def distance(points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(points - centre, axis=-1) - radius

    spacing = 0.003
    axes = [np.arange(lo, hi + spacing / 2, spacing) for lo, hi in SURFACE_BOUNDS.T]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    mesh = marching_cubes(distance(grid), SURFACE_BOUNDS, spacing)
    return signed_distance_samples(distance, mesh, SURFACE_BOUNDS, FusionConfig(near_samples=near, uniform_samples=uniform, seed=seed))


def surface_dataset(points: list[tuple[float, float]], steps: int = 100, near: int = 6000, uniform: int = 2000) -> DemonstrationSet:
    """One demo per (x, y) point: its sphere (:func:`surface_scene`) and the reach of :func:`expert_motion`."""
    demos = [
        Demonstration(f"demo_{i:03d}", surface_scene(x, y, near, uniform, seed=i), [Trajectory(expert_motion(x, y, steps))], {"x": x, "y": y})
        for i, (x, y) in enumerate(points)
    ]
    return DemonstrationSet(
        task="synthetic-reach-surface", scene_modality="sdf", joint_names=list(JOINT_NAMES), units="rad", demos=demos,
        task_parameter_bounds=dict(BOUNDS), metadata={"generator": "nfmp.data.synthetic"},
    )


def grid_dataset(grid: int, size: int = 32, steps: int = 100, sides: tuple[int, ...] = (0,), robot: bool = False) -> DemonstrationSet:
    """The ``grid x grid`` dataset (3: training grid; 4 and 5: test grids inside it)."""
    return make_dataset(grid_points(grid), size, steps, sides=sides, robot=robot)
