"""The patient's anatomy as data: named meshes in the robot's base frame {b}, metres, and a manifest.

A folder (``assets/anatomy/`` by default; ``hisar-demo --anatomy DIR`` for another) holds one mesh
file per part (binary PLY, STL, OBJ or OFF: what trimesh reads as one mesh) and ``anatomy.json``::

    {"format": "hisar-anatomy", "version": 1, "frame": "b", "units": "m",
     "port": [0.0, 0.425, -0.81],
     "meshes": [
       {"name": "abdominal_wall", "file": "abdominal_wall.ply", "label": "abdominal wall",
        "color": [236, 190, 160], "opacity": 0.38, "shaft": false},
       {"name": "cavity_floor", "file": "cavity_floor.ply", "texture": "cavity_floor.jpg"},
       {"name": "liver", "file": "liver.ply", "color": [128, 40, 38]}, ...]}

``port`` is the trocar the meshes were made for: a run whose trocar is elsewhere (a script's
``port``) moves the patient with it (:meth:`Anatomy.placed_at`), as the scene always has. Per mesh:
``name`` (an identifier, unique), ``file``, and optionally ``label`` (for people: "10 mm to the
liver"; the name with spaces by default), ``color`` (sRGB 0-255) or ``texture`` (an image, with the
mesh's texture coordinates), ``opacity`` (1 by default; a translucent mesh is drawn in the overview
only, the scope sees the opaque ones), ``tissue`` (true by default: the tissue clearance keeps the
scope from it) and ``shaft`` (true by default; false for a mesh the scope passes through at the port,
the abdominal wall: only the lens keeps the clearance from it). The scene, the scope monitor and the
controller's clearance (hisar.control.clearance) all read the anatomy from here. docs/anatomy.md
says more.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from hisar.assets import assets_dir

FORMAT = "hisar-anatomy"
VERSION = 1
MANIFEST = "anatomy.json"
MESH_SUFFIXES = (".ply", ".stl", ".obj", ".off")
REACH = 10.0  # m: a vertex further than this from {b} is not a patient under this robot
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")

Color = tuple[int, int, int]


class AnatomyError(ValueError):
    """An anatomy folder that cannot be read; the message names the file and what is wrong."""


@dataclass(frozen=True, eq=False)
class AnatomyPart:
    """One mesh of the patient, in {b} (m). Treat ``mesh`` as read-only: it is shared."""

    name: str  # an identifier: scene node names, tests
    label: str  # for people: "10 mm to the liver"
    mesh: trimesh.Trimesh
    color: Color | None  # sRGB; None when textured
    opacity: float = 1.0
    tissue: bool = True  # the clearance keeps the scope from it
    shaft: bool = True  # ... the shaft too, not only the lens

    @property
    def textured(self) -> bool:
        return self.color is None


@dataclass(frozen=True, eq=False)
class Anatomy:
    """A patient: its parts, and the trocar they were made for (m, in {b})."""

    source: Path  # the folder it was read from
    port: NDArray[np.float64]
    parts: tuple[AnatomyPart, ...]

    def part(self, name: str) -> AnatomyPart:
        for part in self.parts:
            if part.name == name:
                return part
        raise KeyError(f"no part {name!r} in the anatomy of {self.source}")

    @property
    def tissue(self) -> tuple[AnatomyPart, ...]:
        """The parts the clearance keeps the scope from."""
        return tuple(p for p in self.parts if p.tissue)

    def placed_at(self, port: ArrayLike) -> Anatomy:
        """The patient moved with the trocar: every mesh translated by (port − self.port); new meshes."""
        port = np.asarray(port, dtype=float)
        shift = port - self.port
        parts = tuple(_moved(p, shift) for p in self.parts)
        return Anatomy(self.source, port, parts)


def _moved(part: AnatomyPart, shift: NDArray[np.float64]) -> AnatomyPart:
    mesh = part.mesh.copy()
    mesh.apply_translation(shift)
    return AnatomyPart(part.name, part.label, mesh, part.color, part.opacity, part.tissue, part.shaft)


def default_anatomy_dir() -> Path:
    return assets_dir() / "anatomy"


def load_anatomy(directory: Path | str | None = None) -> Anatomy:
    """The anatomy in ``directory`` (the default patient if None), read once per folder.

    Raises :class:`AnatomyError` naming the file for anything missing or malformed.
    """
    path = (Path(directory) if directory is not None else default_anatomy_dir()).resolve()
    try:
        stamp = (path / MANIFEST).stat().st_mtime_ns  # an edited manifest is read again
    except OSError:
        stamp = 0
    return _load(path, stamp)


@functools.lru_cache(maxsize=8)
def _load(directory: Path, _stamp: int) -> Anatomy:
    manifest_path = directory / MANIFEST
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AnatomyError(f"{manifest_path}: no anatomy manifest there") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise AnatomyError(f"{manifest_path}: cannot read: {error}") from None
    try:
        return _parse(directory, manifest)
    except (KeyError, TypeError, ValueError) as error:
        raise AnatomyError(f"{manifest_path}: {error}") from None


def _parse(directory: Path, manifest: Any) -> Anatomy:
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"not a {FORMAT} manifest")
    if manifest.get("version") != VERSION:
        raise ValueError(f"version {manifest.get('version')!r}; this software reads version {VERSION}")
    if manifest.get("frame", "b") != "b" or manifest.get("units", "m") != "m":
        raise ValueError('the meshes must be in the base frame {b} ("frame": "b"), in metres ("units": "m")')
    port = np.array(manifest["port"], dtype=float)
    if port.shape != (3,) or not np.all(np.isfinite(port)):
        raise ValueError(f"port must be three finite numbers (m), got {manifest['port']!r}")
    entries = manifest["meshes"]
    if not isinstance(entries, list) or not entries:
        raise ValueError("meshes must be a non-empty list")
    parts = tuple(_part(directory, entry) for entry in entries)
    names = [p.name for p in parts]
    if len(set(names)) != len(names):
        raise ValueError(f"mesh names must be unique, got {names}")
    return Anatomy(directory, port, parts)


def _part(directory: Path, entry: Any) -> AnatomyPart:
    if not isinstance(entry, dict):
        raise ValueError(f"a mesh entry must be an object, got {entry!r}")
    known = {"name", "file", "label", "color", "texture", "opacity", "tissue", "shaft"}
    if unknown := set(entry) - known:
        raise ValueError(f"mesh entry {entry.get('name')!r}: unknown field(s) {sorted(unknown)}")
    name = entry["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"mesh name {name!r} must be an identifier (letters, digits, _ or -)")
    where = f"mesh {name!r}"
    if ("color" in entry) == ("texture" in entry):
        raise ValueError(f"{where}: give a color or a texture (one of them)")
    mesh = _mesh(directory / str(entry["file"]), where)
    color = None
    if "color" in entry:
        color = tuple(int(c) for c in entry["color"])
        if len(color) != 3 or not all(0 <= c <= 255 for c in color) or color != tuple(entry["color"]):
            raise ValueError(f"{where}: color must be three integers 0-255, got {entry['color']!r}")
    else:
        _texture(mesh, directory / str(entry["texture"]), where)
    opacity = float(entry.get("opacity", 1.0))
    if not 0 < opacity <= 1:
        raise ValueError(f"{where}: opacity must be in (0, 1], got {opacity}")
    flags = {key: entry.get(key, True) for key in ("tissue", "shaft")}
    for key, value in flags.items():
        if not isinstance(value, bool):
            raise ValueError(f"{where}: {key} must be true or false, got {value!r}")
    label = entry.get("label", name.replace("_", " "))
    if not isinstance(label, str) or not label.strip():
        raise ValueError(f"{where}: label must be a non-empty string")
    return AnatomyPart(name, label, mesh, color, opacity, flags["tissue"], flags["shaft"])  # type: ignore[arg-type]


def _mesh(path: Path, where: str) -> trimesh.Trimesh:
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"{where}: {path.name}: a mesh file is one of {', '.join(MESH_SUFFIXES)}")
    if not path.is_file():
        raise ValueError(f"{where}: {path} not found")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as error:  # trimesh raises many kinds for a bad file
        raise ValueError(f"{where}: {path.name}: not a mesh trimesh reads ({type(error).__name__}: {error})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{where}: {path.name} has no triangles")
    vertices = np.asarray(mesh.vertices, dtype=float)
    if not np.all(np.isfinite(vertices)) or np.max(np.abs(vertices)) > REACH:
        raise ValueError(f"{where}: {path.name}: vertices must be finite and within {REACH:.0f} m of {{b}} (metres)")
    return mesh


def _texture(mesh: trimesh.Trimesh, path: Path, where: str) -> None:
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != len(mesh.vertices):
        raise ValueError(f"{where}: a textured mesh needs texture coordinates (PLY s, t or OBJ vt)")
    try:
        image = Image.open(path)
        image.load()
    except (OSError, ValueError) as error:
        raise ValueError(f"{where}: texture {path}: {error}") from None
    material = trimesh.visual.material.SimpleMaterial(image=image.convert("RGB"))
    mesh.visual = trimesh.visual.TextureVisuals(uv=np.asarray(uv, dtype=float), material=material)
