"""Exact nearest points between the scope inside the body and what it must keep clear of.

The scope inside the body is the segment of its axis from the fulcrum (where it enters) to the lens
(the camera frame {c}'s origin, at the distal tip). An obstacle is a tissue mesh of the anatomy (coal,
on a bounding-volume hierarchy of its triangles) or a no-go region (a sphere, analytically, or an
axis-aligned box, coal's). Each answers one question: the distance from the segment (or from the lens
alone, for a mesh the scope passes through at the port) and the two witness points. These queries
cost 10-40 µs each for a mesh on this machine, so the clearance term (hisar.control.clearance) asks
them only when what it remembers from the last one might no longer hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import coal
import numpy as np
import trimesh

Point = tuple[float, float, float]


@dataclass(frozen=True)
class Nearest:
    """The nearest points of the scope and an obstacle, in {b} (m)."""

    distance: float  # m; 0 when they touch or overlap (then the witnesses mean nothing)
    on_obstacle: Point
    on_scope: Point


class Obstacle(Protocol):
    """What the scope keeps clear of."""

    label: str  # for people: "liver" ("10 mm to the liver"), "no-go sphere 1"
    clearance: float  # m: the distance the scope's axis keeps from it
    shaft: bool  # whether the whole segment keeps it, or only the lens
    tissue: bool  # tissue (the anatomy's), or a no-go region

    def nearest(self, top: Point, lens: Point) -> Nearest:
        """The nearest points of the segment top-lens (or of the lens, if not ``shaft``) and the obstacle."""
        ...


_REQUEST = coal.DistanceRequest()
_IDENTITY = coal.Transform3s()


def _segment_frame(top: Point, lens: Point, frame: coal.Transform3s) -> float:
    """Place ``frame`` at the segment's middle with its z along it; the half length (m)."""
    dx, dy, dz = lens[0] - top[0], lens[1] - top[1], lens[2] - top[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length < 1e-12:
        frame.setRotation(np.eye(3))
    else:
        z = (dx / length, dy / length, dz / length)
        a = (1.0, 0.0, 0.0) if abs(z[0]) < 0.9 else (0.0, 1.0, 0.0)
        x = (a[1] * z[2] - a[2] * z[1], a[2] * z[0] - a[0] * z[2], a[0] * z[1] - a[1] * z[0])
        n = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        x = (x[0] / n, x[1] / n, x[2] / n)
        y = (z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0])
        frame.setRotation(np.array([[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]]))
    frame.setTranslation(np.array([(top[0] + lens[0]) / 2, (top[1] + lens[1]) / 2, (top[2] + lens[2]) / 2]))
    return length / 2


class _CoalObstacle:
    """An obstacle coal measures: the scope as a capsule of radius 0 (the segment) or a point (the lens)."""

    def __init__(
        self, label: str, clearance: float, shaft: bool, tissue: bool, geometry: coal.CollisionGeometry
    ) -> None:
        self.label, self.clearance, self.shaft, self.tissue = label, clearance, shaft, tissue
        self._geometry = geometry
        self._placement = _IDENTITY
        self._frame = coal.Transform3s()
        self._result = coal.DistanceResult()
        self._lens = coal.Sphere(0.0)

    def nearest(self, top: Point, lens: Point) -> Nearest:
        result, frame = self._result, self._frame
        if self.shaft:
            half = _segment_frame(top, lens, frame)
            # A new capsule each time: coal keeps a shape's bounding box from its construction. (Its
            # constructor takes the whole length, its halfLength is half of it.)
            scope: coal.CollisionGeometry = coal.Capsule(0.0, 2.0 * half) if half > 0 else self._lens
        else:
            frame.setTranslation(np.array(lens, dtype=float))
            scope = self._lens
        result.clear()
        distance = coal.distance(scope, frame, self._geometry, self._placement, _REQUEST, result)
        if not distance > 0:  # touching or inside: no meaningful witnesses
            return Nearest(0.0, lens, lens)
        on_scope = result.getNearestPoint1().tolist()
        on_obstacle = result.getNearestPoint2().tolist()
        return Nearest(float(distance), tuple(on_obstacle), tuple(on_scope))  # type: ignore[arg-type]


def mesh_bvh(mesh: trimesh.Trimesh) -> coal.BVHModelOBBRSS:
    """coal's bounding-volume hierarchy of a mesh's triangles (a surface, not a solid); read-only once built."""
    bvh = coal.BVHModelOBBRSS()
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int32)
    bvh.beginModel(len(faces), len(vertices))
    bvh.addVertices(vertices)
    bvh.addTriangles(faces)
    bvh.endModel()
    return bvh


class MeshObstacle(_CoalObstacle):
    """A tissue mesh in {b}, as its hierarchy (:func:`mesh_bvh`, which obstacles may share)."""

    def __init__(self, label: str, bvh: coal.BVHModelOBBRSS, clearance: float, shaft: bool = True) -> None:
        super().__init__(label, clearance, shaft, True, bvh)


class BoxObstacle(_CoalObstacle):
    """An axis-aligned box in {b}: centre and half extents (m)."""

    def __init__(self, label: str, centre: Point, half_extents: Point, clearance: float) -> None:
        super().__init__(label, clearance, True, False, coal.Box(*(2.0 * float(h) for h in half_extents)))
        self._placement = coal.Transform3s(np.eye(3), np.array(centre, dtype=float))


class SphereObstacle:
    """A sphere in {b}, measured in closed form."""

    def __init__(self, label: str, centre: Point, radius: float, clearance: float) -> None:
        self.label, self.clearance, self.shaft, self.tissue = label, clearance, True, False
        self.centre, self.radius = tuple(float(c) for c in centre), float(radius)

    def nearest(self, top: Point, lens: Point) -> Nearest:
        (cx, cy, cz), (tx, ty, tz) = self.centre, top
        dx, dy, dz = lens[0] - tx, lens[1] - ty, lens[2] - tz
        length2 = dx * dx + dy * dy + dz * dz
        t = ((cx - tx) * dx + (cy - ty) * dy + (cz - tz) * dz) / length2 if length2 > 0 else 1.0
        t = min(1.0, max(0.0, t))
        px, py, pz = tx + t * dx, ty + t * dy, tz + t * dz
        ux, uy, uz = px - cx, py - cy, pz - cz
        r = math.sqrt(ux * ux + uy * uy + uz * uz)
        if r <= self.radius:
            return Nearest(0.0, (px, py, pz), (px, py, pz))
        k = self.radius / r
        return Nearest(r - self.radius, (cx + k * ux, cy + k * uy, cz + k * uz), (px, py, pz))
