"""The exact geometry of a simulated scene, read back from PyBullet: its bodies' boxes, their signed distance and
points on their outer surface (the ground truth a fused or decoded surface is measured against)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OrientedBox:
    """A box: ``centre (3,)`` m, ``axes (3, 3)`` its unit axes as columns, ``half (3,)`` its half extents (m)."""

    centre: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Exact signed distance ``(P,)`` m of ``points (P, 3)`` to the box (negative inside)."""
        local = np.abs((np.asarray(points, dtype=np.float64) - self.centre) @ self.axes) - self.half
        return np.linalg.norm(np.maximum(local, 0.0), axis=1) + np.minimum(local.max(axis=1), 0.0)

    def face_points(self, spacing: float) -> np.ndarray:
        """Points ``(P, 3)`` on a grid of about ``spacing`` m over each of the six faces."""
        points = []
        for axis in range(3):
            others = [k for k in range(3) if k != axis]
            counts = [max(2, int(np.ceil(2 * self.half[k] / spacing)) + 1) for k in others]
            u, v = np.meshgrid(*(np.linspace(-self.half[k], self.half[k], n) for k, n in zip(others, counts)), indexing="ij")
            for side in (-1.0, 1.0):
                local = np.zeros((u.size, 3))
                local[:, others[0]], local[:, others[1]], local[:, axis] = u.ravel(), v.ravel(), side * self.half[axis]
                points.append(self.centre + local @ self.axes.T)
        return np.concatenate(points)


def body_boxes(client, bodies) -> list[OrientedBox]:
    """Every box collision shape of the base links of ``bodies`` (PyBullet ids), in the world frame."""
    boxes = []
    for body in bodies:
        position, orientation = client.getBasePositionAndOrientation(body)
        base = np.array(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        for shape in client.getCollisionShapeData(body, -1):
            if shape[2] != client.GEOM_BOX:
                raise ValueError(f"body {body} has a collision shape of type {shape[2]}, not a box")
            local = np.array(client.getMatrixFromQuaternion(shape[6])).reshape(3, 3)
            centre = np.asarray(position) + base @ np.asarray(shape[5])
            boxes.append(OrientedBox(centre, base @ local, np.asarray(shape[3], dtype=np.float64) / 2))
    return boxes


def union_distance(boxes: list[OrientedBox], points: np.ndarray) -> np.ndarray:
    """Signed distance ``(P,)`` m of ``points (P, 3)`` to the union of ``boxes``: exact outside it (inside, where
    boxes overlap, it can be nearer zero than the true depth)."""
    return np.min([box.distance(points) for box in boxes], axis=0)


def outer_surface(boxes: list[OrientedBox], bounds: np.ndarray, spacing: float = 0.002) -> np.ndarray:
    """Points ``(P, 3)`` about ``spacing`` apart on the outer surface of the union of ``boxes`` inside ``bounds
    (2, 3)``: face points that lie strictly outside every other box (faces pressed against another box are not
    surface)."""
    bounds = np.asarray(bounds, dtype=np.float64)
    kept = []
    for index, box in enumerate(boxes):
        points = box.face_points(spacing)
        points = points[((points >= bounds[0]) & (points <= bounds[1])).all(axis=1)]
        others = [other for k, other in enumerate(boxes) if k != index]
        if others and len(points):
            points = points[union_distance(others, points) > 1e-6]
        kept.append(points)
    return np.concatenate(kept)
