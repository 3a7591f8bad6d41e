"""Meshes for the scene, built with trimesh: the arm from the URDF's visuals, and the patient.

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
from PIL import Image

from hisar.transforms import Mat, make_pose, quat_wxyz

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


def ellipsoid(radii: tuple[float, float, float], subdivisions: int = 3) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    mesh.apply_scale(radii)
    return mesh


def tissue_texture(size: int = 512, seed: int = 3) -> NDArray[np.uint8]:
    """A pink, mottled, vascular-looking texture for the inside of the abdomen."""
    rng = np.random.default_rng(seed)
    noise = np.zeros((size, size))
    for scale, amplitude in ((6, 0.5), (16, 0.3), (48, 0.2)):
        coarse = Image.fromarray((rng.random((scale, scale)) * 255).astype(np.uint8))
        noise += amplitude * np.asarray(coarse.resize((size, size), Image.Resampling.BICUBIC), dtype=float) / 255
    y, x = np.mgrid[0:size, 0:size] / size
    vessels = np.exp(-(((np.sin(9 * x + 3 * np.sin(5 * y)) - 0.2 * np.cos(7 * y)) / 0.08) ** 2))
    base = np.array([214, 120, 118], dtype=float)
    image = base[None, None, :] * (0.75 + 0.35 * noise[..., None])
    image[..., 1:] *= 1 - 0.35 * vessels[..., None]
    image[..., 0] *= 1 - 0.1 * vessels
    return np.clip(image, 0, 255).astype(np.uint8)


def textured_disc(radii: tuple[float, float], texture: NDArray[np.uint8], segments: int = 64) -> trimesh.Trimesh:
    """A flat elliptical disc in the xy plane, facing +z, with the texture mapped across it."""

    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    rim = np.column_stack([radii[0] * np.cos(angles), radii[1] * np.sin(angles), np.zeros(segments)])
    vertices = np.vstack([[0.0, 0.0, 0.0], rim])
    faces = np.array([[0, 1 + i, 1 + (i + 1) % segments] for i in range(segments)])
    uv = 0.5 + 0.5 * vertices[:, :2] / np.array(radii)
    material = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(texture))
    visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    return trimesh.Trimesh(vertices, faces, visual=visual, process=False)


def tube(points: NDArray[np.float64], radius: float, sections: int = 16) -> trimesh.Trimesh:
    """A smooth tube swept along a polyline (bowel loops, vessels): one ring of vertices per point."""
    points = np.asarray(points, dtype=float)
    tangents = np.gradient(points, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    # A rotation-minimising frame: carry the normal along the path instead of recomputing it.
    normal = np.cross(tangents[0], [0.0, 0.0, 1.0] if abs(tangents[0][2]) < 0.9 else [1.0, 0.0, 0.0])
    angles = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = []
    for t in tangents:
        normal = normal - (normal @ t) * t
        normal /= np.linalg.norm(normal)
        binormal = np.cross(t, normal)
        rings.append(np.outer(np.cos(angles), normal) + np.outer(np.sin(angles), binormal))
    vertices = (points[:, None, :] + radius * np.array(rings)).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(len(points) - 1), np.arange(sections), indexing="ij")
    a, b = i * sections + j, i * sections + (j + 1) % sections
    c, d = a + sections, b + sections
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    ends = [trimesh.creation.icosphere(subdivisions=2, radius=radius).apply_translation(p) for p in points[[0, -1]]]
    return trimesh.util.concatenate([trimesh.Trimesh(vertices, faces), *ends])


def organs(center: NDArray[np.float64]) -> list[tuple[str, trimesh.Trimesh, Color]]:
    """Organ-like shapes on the cavity floor around ``center`` (where the home view looks), in {b}.

    Sized for a scope 60-100 mm away, whose 70° view covers about a 100 mm patch: the liver's edge
    across the top of the image, the gallbladder under it, bowel loops and a vessel below.
    """
    c = np.asarray(center, dtype=float)
    liver = ellipsoid((0.10, 0.055, 0.022)).apply_translation(c + np.array([-0.05, 0.075, 0.012]))
    stomach = ellipsoid((0.05, 0.04, 0.02)).apply_translation(c + np.array([0.085, 0.07, 0.01]))
    gallbladder = ellipsoid((0.028, 0.012, 0.011)).apply_translation(c + np.array([0.0, 0.022, 0.012]))
    t = np.linspace(0, 4 * np.pi, 60)
    bowel_path = c + np.column_stack(
        [0.02 + 0.03 * np.cos(t) + 0.006 * t, -0.045 + 0.02 * np.sin(t), 0.01 + 0.003 * np.sin(3 * t)]
    )
    bowel = tube(bowel_path, 0.009)
    s = np.linspace(0, 1, 25)
    vessel_path = c + np.column_stack([-0.15 + 0.3 * s, -0.012 + 0.008 * np.sin(6 * s), 0.004 + 0 * s])
    vessel = tube(vessel_path, 0.003, sections=8)
    return [
        ("liver", liver, (128, 40, 38)),
        ("stomach", stomach, (222, 150, 140)),
        ("gallbladder", gallbladder, (92, 140, 60)),
        ("bowel", bowel, (196, 112, 100)),
        ("vessel", vessel, (170, 20, 30)),
    ]


def set_pose(handle: viser.SceneNodeHandle, T: Mat) -> None:
    """Place a scene node at the 4x4 pose T."""
    handle.position = T[:3, 3]
    handle.wxyz = quat_wxyz(T[:3, :3])


def pose_along(axis: NDArray[np.float64], origin: NDArray[np.float64]) -> Mat:
    """A pose at ``origin`` whose z axis is ``axis`` (any roll)."""
    z = axis / np.linalg.norm(axis)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return make_pose(np.column_stack([x, np.cross(z, x), z]), origin)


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
