"""Meshes for the scene, built with trimesh: the arm from the URDF's visuals (the patient's are hisar.anatomy's).

The arm's link meshes are the visuals of the URDF the robot model is built from, read by pinocchio
(its visual GeometryModel), so what the browser shows is the model the controller uses.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import trimesh
import viser
from numpy.typing import ArrayLike, NDArray

from hisar.transforms import Mat, quat_wxyz

Color = tuple[int, int, int]


def _colored(mesh: trimesh.Trimesh, rgba: NDArray[np.float64]) -> trimesh.Trimesh:
    mesh.visual.face_colors = np.tile((np.clip(rgba, 0, 1) * 255).astype(np.uint8), (len(mesh.faces), 1))
    return mesh


def _primitive(shape: coal.CollisionGeometry) -> trimesh.Trimesh | None:
    """A URDF primitive (box or cylinder along z, centred) as a mesh; None for any other shape."""
    if isinstance(shape, coal.Box):
        return trimesh.creation.box(extents=2 * np.asarray(shape.halfSide))
    if isinstance(shape, coal.Cylinder):
        return trimesh.creation.cylinder(radius=shape.radius, height=2 * shape.halfLength, sections=28)
    return None


def link_meshes(model: pin.Model, urdf: str) -> dict[str, trimesh.Trimesh]:
    """One coloured mesh per link with visuals, in the link's own frame (the frame of that name).

    The visuals are pinocchio's visual GeometryModel of the URDF the model was built from, so the
    scene draws the description the controller uses, placed as pinocchio places it. A visual's
    placement is relative to its parent joint; the link frame's placement is too.
    """
    visuals = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.VISUAL)
    parts: dict[str, list[trimesh.Trimesh]] = {}
    for visual in visuals.geometryObjects:
        mesh = _primitive(visual.geometry)
        if mesh is None:
            continue
        link = model.frames[visual.parentFrame]
        mesh.apply_transform((link.placement.inverse() * visual.placement).homogeneous)
        parts.setdefault(link.name, []).append(_colored(mesh, np.asarray(visual.meshColor, dtype=float)))
    return {name: trimesh.util.concatenate(meshes) for name, meshes in parts.items()}


def set_pose(handle: viser.SceneNodeHandle, T: Mat) -> None:
    """Place a scene node at the 4x4 pose T."""
    handle.position = T[:3, 3]
    handle.wxyz = quat_wxyz(T[:3, :3])


def ray_hit(mesh: trimesh.Trimesh, origin: ArrayLike, direction: ArrayLike) -> NDArray[np.float64] | None:
    """Where a ray first meets the mesh (Möller–Trumbore over every face at once), or None.

    trimesh's own ray queries need rtree for their bounds tree; a click tests one ray against a few
    thousand faces, for which this is a fraction of a millisecond.
    """
    o, d = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
    triangles = mesh.triangles
    a, e1, e2 = triangles[:, 0], triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1.0 / det
        s = o - a
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = (np.abs(det) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not np.any(hit):
        return None
    return o + d * float(np.min(t[hit]))
