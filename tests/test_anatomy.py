"""The anatomy as data (issue 22): the files under assets/anatomy/, their manifest, and another patient."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from hisar.anatomy import MANIFEST, AnatomyError, default_anatomy_dir, load_anatomy
from hisar.geometry import Geometry
from hisar.proximity import MeshObstacle, mesh_bvh
from hisar.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_patient_lies_under_the_port_in_the_base_frame() -> None:
    anatomy = load_anatomy()
    port = Geometry().port
    assert np.allclose(anatomy.port, port)
    names = [p.name for p in anatomy.parts]
    assert names == ["abdominal_wall", "cavity_floor", "liver", "stomach", "gallbladder", "bowel", "vessel"]
    for part in anatomy.parts:
        lo, hi = part.mesh.bounds
        assert lo[2] > -1.06 and hi[2] <= port[2] + 1e-6, part.name  # between the table and the port, metres
    wall = anatomy.part("abdominal_wall")
    assert wall.opacity < 1 and wall.tissue and not wall.shaft  # the scope passes through it at the port
    assert np.isclose(wall.mesh.vertices[:, 2].max(), port[2], atol=1e-6)  # its apex is the port
    floor = anatomy.part("cavity_floor")
    assert floor.textured and floor.mesh.visual.uv.shape == (len(floor.mesh.vertices), 2)
    assert floor.mesh.visual.material.image.size == (512, 512)
    assert all(p.tissue for p in anatomy.parts)


def test_the_files_are_small() -> None:
    total = sum(f.stat().st_size for f in default_anatomy_dir().iterdir())
    assert total < 400_000, f"{total / 1024:.0f} KiB"


def test_the_tool_makes_the_committed_files_again(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import make_anatomy
    finally:
        sys.path.remove(str(ROOT / "tools"))
    make_anatomy.write(tmp_path, np.asarray(Geometry().port, dtype=float))
    made, committed = load_anatomy(tmp_path), load_anatomy()
    assert json.loads((tmp_path / MANIFEST).read_text()) == json.loads((default_anatomy_dir() / MANIFEST).read_text())
    for a, b in zip(made.parts, committed.parts, strict=True):
        np.testing.assert_allclose(a.mesh.vertices, b.mesh.vertices, atol=1e-7)  # (float32 in the files)
        np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)


def test_placed_at_another_port_moves_the_patient_with_it() -> None:
    anatomy = load_anatomy()
    moved = anatomy.placed_at(anatomy.port + np.array([0.0, 0.095, 0.0]))
    for a, b in zip(anatomy.parts, moved.parts, strict=True):
        np.testing.assert_allclose(
            b.mesh.vertices - a.mesh.vertices, np.tile([0.0, 0.095, 0.0], (len(a.mesh.vertices), 1))
        )
    assert moved.parts[0].mesh is not anatomy.parts[0].mesh  # copies: the cached anatomy is untouched


def one_sphere(directory: Path, centre: tuple[float, float, float], radius: float, **fields: object) -> Path:
    """A patient of one sphere (an STL), with the default port."""
    directory.mkdir(parents=True, exist_ok=True)
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=radius).apply_translation(centre)
    (directory / "ball.stl").write_bytes(sphere.export(file_type="stl"))
    entry = {"name": "ball", "file": "ball.stl", "color": [200, 100, 90], **fields}
    manifest = {"format": "hisar-anatomy", "version": 1, "port": list(Geometry().port), "meshes": [entry]}
    (directory / MANIFEST).write_text(json.dumps(manifest))
    return directory


def test_another_patient_in_a_folder_is_kept_clear_of(tmp_path: Path) -> None:
    """A user's anatomy: one sphere 40 mm in front of the lens; a zoom-in stops 10 mm from it."""
    from hisar import commands as cmd
    from hisar.modes import Mode
    from hisar.teleop import Teleoperator

    home = Simulation(dt=0.002, tissue_clearance=None).kinematics().poses["c"]
    centre = home[:3, 3] + 0.055 * home[:3, 2]  # on the line of sight, 55 mm away: 40 mm to its surface
    folder = one_sphere(tmp_path / "patient", tuple(centre), 0.015)
    teleop = Teleoperator(Simulation(dt=0.002, anatomy=str(folder)))
    assert [o.label for o in teleop.sim.keep_clear.clearance.obstacles] == ["ball"]
    teleop.submit(cmd.SetMode(Mode.ZOOM_GAZE))
    teleop.submit(cmd.SetSpeed(1.0))
    obstacle = MeshObstacle("ball", mesh_bvh(load_anatomy(folder).parts[0].mesh), 0.01)
    for i in range(2500):
        if i % 50 == 0:
            teleop.submit(cmd.Jog((1.0,)))
        report = teleop.cycle()
        c = report.cycle_report.kinematics_after.poses
        lens = tuple(c["c"][:3, 3].tolist())
        assert obstacle.nearest(lens, lens).distance >= 0.01
    assert report.tissue is not None and report.tissue.tissue == "ball"
    assert report.tissue.distance == pytest.approx(0.0105, abs=5e-4)
    assert report.tissue.status == "holding: clearance reached (10 mm to the ball)"


@pytest.mark.parametrize(
    "damage,message",
    [
        (lambda m: m.update(version=2), "version 2"),
        (lambda m: m.update(units="mm"), "metres"),
        (lambda m: m["meshes"][0].update(file="nowhere.stl"), "nowhere.stl not found"),
        (lambda m: m["meshes"][0].update(color=[300, 0, 0]), "color must be three integers"),
        (lambda m: m["meshes"][0].update(colour=[1, 2, 3]), "unknown field(s) ['colour']"),
        (lambda m: m["meshes"][0].update(name="a ball"), "must be an identifier"),
        (lambda m: m["meshes"][0].update(texture="ball.png"), "a color or a texture"),
        (lambda m: m["meshes"][0].update(opacity=0), "opacity must be in (0, 1]"),
        (lambda m: m["meshes"][0].update(shaft="no"), "shaft must be true or false"),
        (lambda m: m["meshes"].append(dict(m["meshes"][0])), "mesh names must be unique"),
    ],
)
def test_a_bad_manifest_gets_a_message_naming_the_file(tmp_path: Path, damage, message: str) -> None:  # type: ignore[no-untyped-def]
    folder = one_sphere(tmp_path / "patient", (0.0, 0.4, -0.95), 0.02)
    manifest = json.loads((folder / MANIFEST).read_text())
    damage(manifest)
    (folder / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(AnatomyError) as error:
        load_anatomy(folder)
    assert message in str(error.value) and str(folder / MANIFEST) in str(error.value)


def test_a_mesh_in_millimetres_or_not_a_mesh_is_refused(tmp_path: Path) -> None:
    folder = one_sphere(tmp_path / "mm", (0.0, 400.0, -950.0), 20.0)  # millimetres: 400 m from the robot
    with pytest.raises(AnatomyError, match="within 10 m"):
        load_anatomy(folder)
    folder = one_sphere(tmp_path / "garbage", (0.0, 0.4, -0.95), 0.02)
    (folder / "ball.stl").write_bytes(b"solid nothing\nendsolid\n")
    with pytest.raises(AnatomyError, match=r"ball\.stl"):
        load_anatomy(folder)
    with pytest.raises(AnatomyError, match="no anatomy manifest"):
        load_anatomy(tmp_path / "empty")


def test_the_default_folder_can_be_copied_and_edited(tmp_path: Path) -> None:
    """The format as docs/anatomy.md tells it: copy the folder, drop a part from the manifest."""
    folder = tmp_path / "copy"
    shutil.copytree(default_anatomy_dir(), folder)
    manifest = json.loads((folder / MANIFEST).read_text())
    manifest["meshes"] = [m for m in manifest["meshes"] if m["name"] != "vessel"]
    (folder / MANIFEST).write_text(json.dumps(manifest))
    assert "vessel" not in [p.name for p in load_anatomy(folder).parts]
