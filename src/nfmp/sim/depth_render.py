"""Depth images of a simulated scene, as a depth camera would take them, rendered with PyBullet's TinyRenderer.

A :class:`~nfmp.codecs.depth.PinholeCamera` (OpenCV optical frame: +z forward, +y down) becomes an OpenGL view
matrix (camera looking along -z, +y up) and a projection matrix with the same focal lengths and principal point.
The z-buffer is turned into metric depth along the optical axis; optional Gaussian noise and missing pixels (anywhere, or at
depth edges) make the images closer to a real sensor's.
"""

from __future__ import annotations

import numpy as np

from nfmp.codecs.depth import DepthView, PinholeCamera

NEAR = 0.05
FAR = 5.0
"""Default clipping distances (m) of the depth cameras: nothing nearer or farther is measured."""
_EMPTY = 1.0 - 1e-7
"""z-buffer values at or above this (float32 resolution next to 1) are pixels where no geometry was drawn."""
_OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0])
EDGE_JUMP = 0.01
"""A depth step (m) between neighbouring pixels larger than this is a depth edge (:func:`depth_edges`)."""


def view_matrix(camera: PinholeCamera) -> list[float]:
    """The world-to-camera transform of ``camera`` in OpenGL's camera frame, 16 values in column-major order."""
    pose = np.asarray(camera.camera_to_world, dtype=np.float64)
    rotation = pose[:3, :3] @ _OPENCV_TO_OPENGL  # the OpenGL camera axes in world coordinates
    view = np.eye(4)
    view[:3, :3] = rotation.T
    view[:3, 3] = -rotation.T @ pose[:3, 3]
    return view.T.ravel().tolist()


def projection_matrix(camera: PinholeCamera, near: float = NEAR, far: float = FAR) -> list[float]:
    """The OpenGL projection of ``camera``'s pinhole model (focal lengths and principal point in pixels, the centre
    of pixel (0, 0) at (0, 0)) between ``near`` and ``far`` m, 16 values in column-major order."""
    width, height = camera.width, camera.height
    projection = np.zeros((4, 4))
    projection[0, 0] = 2.0 * camera.fx / width
    projection[1, 1] = 2.0 * camera.fy / height
    # the principal point shifts the frustum. TinyRenderer samples pixel u at the viewport's x = u (not u + 0.5)
    # and row v of the returned image at y = height - 1 - v of its bottom-up buffer (measured: back-projected
    # depth then lies on the rendered faces to float precision)
    projection[0, 2] = (width - 2.0 * camera.cx) / width
    projection[1, 2] = (2.0 * camera.cy + 2.0 - height) / height
    projection[2, 2] = -(far + near) / (far - near)
    projection[2, 3] = -2.0 * far * near / (far - near)
    projection[3, 2] = -1.0
    return projection.T.ravel().tolist()


def render_depth(
    client,
    camera: PinholeCamera,
    near: float = NEAR,
    far: float = FAR,
    noise_mm: float = 0.0,
    dropout: float = 0.0,
    rng: np.random.Generator | None = None,
    edge_dropout: float = 0.0,
) -> np.ndarray:
    """The depth image ``(H, W)`` float32 (m, the z coordinate in the camera frame) of ``client``'s world seen by
    ``camera``; 0 where nothing lies between ``near`` and ``far``.

    Args:
        client: a PyBullet client.
        camera: the pinhole camera (image size, intrinsics, pose).
        near, far: clipping distances (m).
        noise_mm: standard deviation (mm) of Gaussian noise added to every measured depth.
        dropout: fraction of pixels, drawn at random, left without a measurement (0).
        rng: the random generator of the noise and dropout; needed when either is positive.
        edge_dropout: chance that a pixel on a depth edge (:func:`depth_edges`) is left without a measurement, as
            real depth cameras lose the pixels where a surface ends.
    """
    if (noise_mm > 0 or dropout > 0 or edge_dropout > 0) and rng is None:
        raise ValueError("depth noise and dropout need a random generator (rng)")
    _, _, _, zbuffer, _ = client.getCameraImage(
        camera.width,
        camera.height,
        viewMatrix=view_matrix(camera),
        projectionMatrix=projection_matrix(camera, near, far),
        renderer=client.ER_TINY_RENDERER,
        shadow=0,
        flags=client.ER_NO_SEGMENTATION_MASK,
    )
    zbuffer = np.asarray(zbuffer, dtype=np.float64).reshape(camera.height, camera.width)
    depth = far * near / (far - (far - near) * zbuffer)
    measured = zbuffer < _EMPTY
    if noise_mm > 0:
        depth += rng.normal(0.0, noise_mm / 1000.0, depth.shape)
    if dropout > 0:
        measured &= rng.random(depth.shape) >= dropout
    if edge_dropout > 0:
        measured &= ~(depth_edges(np.where(measured, depth, 0.0)) & (rng.random(depth.shape) < edge_dropout))
    return np.where(measured & (depth > 0), depth, 0.0).astype(np.float32)


def depth_edges(depth: np.ndarray, jump: float = EDGE_JUMP) -> np.ndarray:
    """Pixels ``(H, W)`` bool of a depth image ``(H, W)`` (m, 0: no measurement) on a depth edge: a 4-neighbour
    lies more than ``jump`` m nearer or farther, or has no measurement while this one has."""
    padded = np.pad(depth, 1, mode="edge")
    edges = np.zeros(depth.shape, dtype=bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        neighbour = padded[dy : dy + depth.shape[0], dx : dx + depth.shape[1]]
        edges |= (np.abs(neighbour - depth) > jump) & (depth > 0)
    return edges


def render_depth_views(
    client,
    cameras: list[PinholeCamera],
    near: float = NEAR,
    far: float = FAR,
    noise_mm: float = 0.0,
    dropout: float = 0.0,
    rng: np.random.Generator | None = None,
    edge_dropout: float = 0.0,
    recorded: list[PinholeCamera] | None = None,
) -> list[DepthView]:
    """:func:`render_depth` of every camera, each with its camera as a :class:`~nfmp.codecs.depth.DepthView`
    (``recorded``: the camera each view is given instead, e.g. one whose pose is off as a calibration error is)."""
    recorded = cameras if recorded is None else recorded
    return [
        DepthView(render_depth(client, camera, near, far, noise_mm, dropout, rng, edge_dropout), given)
        for camera, given in zip(cameras, recorded)
    ]
