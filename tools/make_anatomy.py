"""Write the demo patient's anatomy to assets/anatomy/: one binary PLY per mesh and anatomy.json.

The meshes are in the robot's base frame {b}, in metres, for the demo's trocar (Geometry().port: the
apex of the abdomen): the abdominal wall, the cavity floor (the posterior abdominal wall, textured),
the organs and a vessel. hisar.anatomy reads them; the format is in docs/anatomy.md. Run

    python tools/make_anatomy.py [--out DIR]

to make them again (the files are committed; this script is how they were made). The shapes are
what app/meshes.py used to generate on every start, sized for a scope 60-100 mm away whose 70° view
covers about a 100 mm patch: the liver's edge across the top of the image, the gallbladder under it,
bowel loops and a vessel below.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray
from PIL import Image

from hisar.anatomy import FORMAT, MANIFEST, VERSION
from hisar.assets import assets_dir
from hisar.geometry import Geometry

ABDOMEN_RADII = (0.30, 0.18, 0.22)  # m, x (head-foot), y (left-right), z (up); the port is its apex
TABLE_TOP = -1.03  # m in {b}: the abdomen is cut 20 mm below it
CAVITY_FLOOR = -0.995  # m, the posterior abdominal wall inside the insufflated abdomen
# The floor reaches the wall (0.97 of the abdomen's radii; the wall is at 0.987 at this height), so
# that no gap between them is wide enough for the lens to pass below the floor at the clearance.
FLOOR_RADII = (0.97 * ABDOMEN_RADII[0], 0.97 * ABDOMEN_RADII[1])
TEXTURE = "cavity_floor.jpg"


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


def textured_disc(radii: tuple[float, float], segments: int = 64) -> trimesh.Trimesh:
    """A flat elliptical disc in the xy plane, facing +z, its texture coordinates across it."""
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    rim = np.column_stack([radii[0] * np.cos(angles), radii[1] * np.sin(angles), np.zeros(segments)])
    vertices = np.vstack([[0.0, 0.0, 0.0], rim])
    faces = np.array([[0, 1 + i, 1 + (i + 1) % segments] for i in range(segments)])
    uv = 0.5 + 0.5 * vertices[:, :2] / np.array(radii)
    return trimesh.Trimesh(vertices, faces, visual=trimesh.visual.TextureVisuals(uv=uv), process=False)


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


def abdominal_wall(port: NDArray[np.float64]) -> trimesh.Trimesh:
    """The abdomen above the table, its apex at the port (seen from outside: the skin)."""
    center = np.array([port[0], port[1], port[2] - ABDOMEN_RADII[2]])
    skin = ellipsoid(ABDOMEN_RADII, subdivisions=4)
    keep = skin.vertices[:, 2] > TABLE_TOP - center[2] - 0.02  # the part above the table
    skin.update_faces(np.all(keep[skin.faces], axis=1))
    skin.remove_unreferenced_vertices()
    return skin.apply_translation(center)


def organs(c: NDArray[np.float64]) -> list[tuple[str, trimesh.Trimesh, tuple[int, int, int]]]:
    """Organ-like shapes on the cavity floor around ``c`` (below the port, where the home view looks)."""
    liver = ellipsoid((0.10, 0.055, 0.022)).apply_translation(c + np.array([-0.05, 0.075, 0.012]))
    stomach = ellipsoid((0.05, 0.04, 0.02)).apply_translation(c + np.array([0.085, 0.07, 0.01]))
    gallbladder = ellipsoid((0.028, 0.012, 0.011)).apply_translation(c + np.array([0.0, 0.022, 0.012]))
    t = np.linspace(0, 4 * np.pi, 60)
    bowel_path = c + np.column_stack(
        [0.02 + 0.03 * np.cos(t) + 0.006 * t, -0.045 + 0.02 * np.sin(t), 0.01 + 0.003 * np.sin(3 * t)]
    )
    s = np.linspace(0, 1, 25)
    vessel_path = c + np.column_stack([-0.15 + 0.3 * s, -0.012 + 0.008 * np.sin(6 * s), 0.004 + 0 * s])
    return [
        ("liver", liver, (128, 40, 38)),
        ("stomach", stomach, (222, 150, 140)),
        ("gallbladder", gallbladder, (92, 140, 60)),
        ("bowel", tube(bowel_path, 0.009), (196, 112, 100)),
        ("vessel", tube(vessel_path, 0.003, sections=8), (170, 20, 30)),
    ]


def write(out: Path, port: NDArray[np.float64]) -> dict[str, int]:
    """Write the meshes, the floor's texture and the manifest into ``out``; the bytes of each file."""
    out.mkdir(parents=True, exist_ok=True)
    floor_center = np.array([port[0], port[1], CAVITY_FLOOR])
    entries: list[dict[str, object]] = []
    parts: list[tuple[str, trimesh.Trimesh]] = []

    def add(name: str, mesh: trimesh.Trimesh, **fields: object) -> None:
        parts.append((name, mesh))
        entries.append({"name": name, "file": f"{name}.ply", **fields})

    add(
        "abdominal_wall",
        abdominal_wall(port),
        label="abdominal wall",
        color=[236, 190, 160],
        opacity=0.38,
        shaft=False,  # the scope passes through it at the port: only the lens keeps the clearance from it
    )
    floor = textured_disc(FLOOR_RADII).apply_translation(floor_center)
    add("cavity_floor", floor, label="cavity floor", texture=TEXTURE)
    for name, mesh, color in organs(floor_center):
        add(name, mesh, color=list(color))
    sizes = {}
    for name, mesh in parts:
        path = out / f"{name}.ply"
        path.write_bytes(mesh.export(file_type="ply", encoding="binary"))
        sizes[path.name] = path.stat().st_size
    Image.fromarray(tissue_texture()).save(out / TEXTURE, quality=88)
    sizes[TEXTURE] = (out / TEXTURE).stat().st_size
    head = {"format": FORMAT, "version": VERSION, "frame": "b", "units": "m", "port": [float(v) for v in port]}
    lines = [f"  {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
    meshes = ",\n".join(f"    {json.dumps(entry)}" for entry in entries)  # one mesh a line
    (out / MANIFEST).write_text("{\n" + "\n".join(lines) + f'\n  "meshes": [\n{meshes}\n  ]\n}}\n', encoding="utf-8")
    sizes[MANIFEST] = (out / MANIFEST).stat().st_size
    return sizes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=assets_dir() / "anatomy", help="the folder to write")
    args = parser.parse_args()
    sizes = write(args.out, np.asarray(Geometry().port, dtype=float))
    for name, size in sizes.items():
        print(f"{size / 1024:7.1f} KiB  {args.out / name}")
    print(f"{sum(sizes.values()) / 1024:7.1f} KiB in all")


if __name__ == "__main__":
    main()
