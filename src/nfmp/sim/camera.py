"""The fixed scene camera and CPU rendering with PyBullet's TinyRenderer (deterministic, no GL needed)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nfmp.errors import ConfigError

DEFAULT_IMAGE_SIZE = 128
DEFAULT_SUPERSAMPLING = 4
"""Rays per pixel side (16 per pixel at 4): a real camera's pixel integrates the light over its area, TinyRenderer
samples one point of it. With one ray an edge moves in whole pixels (aliasing): a box or a camera that moves by
0.3 px does not change the image, then changes a whole row of it, and no alignment or centroid can read where it
is to better than about half a pixel, 5 mm at peg-in-hole's 7 mm per pixel against its 7.5 mm clearance
(BENCHMARKS.md, "A camera's pixel integrates the light"). Rendering 4 times the side and averaging makes generating
a training grid about 1.5 times as long (``benchmarks/bench_perturb_cost.py``: peg-in-hole's 9 scenes 4.0 s against
2.8 s with one ray)."""
MAX_RENDERED_SIDE = 4096
"""The largest side (pixels) TinyRenderer is asked to render: ``image_size`` × ``supersampling``."""


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole camera looking from ``eye`` at ``target``; square images of ``image_size`` pixels.

    The default sits on the far side of the table from the robot, raised, looking back at the workspace, so the
    task objects are in front of the arm. Its narrow field of view frames the region where the task objects move
    (the arm's base is at the top edge): at 128 pixels one pixel spans about 7 mm on the table.

    Attributes:
        eye: camera position ``(3,)`` in metres.
        target: point looked at ``(3,)`` in metres.
        up: up vector ``(3,)``.
        fov_deg: vertical field of view in degrees.
        image_size: width = height in pixels.
        supersampling: rays per pixel side, averaged into the pixel (:data:`DEFAULT_SUPERSAMPLING`; 1 is
            TinyRenderer's single sample, the images of datasets generated before 2026-12-24).
        near: near clipping distance (m).
        far: far clipping distance (m).
        light_direction: direction ``(3,)`` towards the light, for TinyRenderer's diffuse shading.
        light_colour: RGB gains ``(3,)`` of the light (white: 1, 1, 1; a colour temperature tints it).
        light_ambient, light_diffuse, light_specular: TinyRenderer's shading coefficients (its defaults; scaled
            together they make the light brighter or dimmer).
    """

    eye: tuple[float, float, float] = (1.9, 0.0, 1.75)
    target: tuple[float, float, float] = (0.68, 0.0, 0.72)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 32.0
    image_size: int = DEFAULT_IMAGE_SIZE
    supersampling: int = DEFAULT_SUPERSAMPLING
    near: float = 0.1
    far: float = 5.0
    light_direction: tuple[float, float, float] = (0.6, 0.3, 1.0)
    light_colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    light_ambient: float = 0.6
    light_diffuse: float = 0.35
    light_specular: float = 0.05

    def to_dict(self) -> dict:
        """JSON-serialisable settings (for dataset metadata)."""
        return asdict(self)


def render(client, camera: CameraConfig) -> np.ndarray:
    """Render the current state of ``client``'s world: an ``(H, W, 3)`` uint8 RGB image, H = W = image_size.

    TinyRenderer runs on the CPU and is deterministic: the same world state gives the same bytes. Every light
    setting is passed on each call: TinyRenderer keeps the last one given otherwise. The image is rendered
    ``supersampling`` times larger and each pixel is the mean of its rays (rounded), as a camera's pixel integrates
    the light that falls on it.
    """
    view = client.computeViewMatrix(camera.eye, camera.target, camera.up)
    projection = client.computeProjectionMatrixFOV(camera.fov_deg, 1.0, camera.near, camera.far)
    factor = check_supersampling(camera.supersampling, camera.image_size)
    size = camera.image_size * factor
    _, _, rgba, _, _ = client.getCameraImage(
        size,
        size,
        viewMatrix=view,
        projectionMatrix=projection,
        renderer=client.ER_TINY_RENDERER,
        lightDirection=list(camera.light_direction),
        lightColor=list(camera.light_colour),
        lightAmbientCoeff=camera.light_ambient,
        lightDiffuseCoeff=camera.light_diffuse,
        lightSpecularCoeff=camera.light_specular,
        shadow=0,
        flags=client.ER_NO_SEGMENTATION_MASK,
    )
    rays = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3]
    if factor == 1:
        return rays.copy()
    side = camera.image_size
    mean = rays.reshape(side, factor, side, factor, 3).mean(axis=(1, 3), dtype=np.float64)
    return np.rint(mean).astype(np.uint8)


def check_supersampling(supersampling: int, image_size: int) -> int:
    """``supersampling`` as an int; :class:`ConfigError` unless it is a whole number from 1 with ``image_size``
    × it at most :data:`MAX_RENDERED_SIDE`."""
    if isinstance(supersampling, bool) or not isinstance(supersampling, (int, np.integer)) or supersampling < 1:
        raise ConfigError(f"supersampling must be a whole number of rays per pixel side from 1, got {supersampling!r}")
    if int(supersampling) * int(image_size) > MAX_RENDERED_SIDE:
        raise ConfigError(f"supersampling {supersampling} at {image_size} px renders {int(supersampling) * int(image_size)} px a side; at most {MAX_RENDERED_SIDE}")
    return int(supersampling)
