"""The scene's arm meshes: pinocchio's visual model of the URDF, placed as the URDF text says."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import trimesh

from app.scene.meshes import link_meshes


def _urdf_visuals(urdf: str) -> dict[str, list[tuple[np.ndarray, trimesh.Trimesh, np.ndarray]]]:
    """Per link, each visual's pose in the link frame, its primitive and its rgba, read from the text
    itself (xml and the URDF's rpy convention, R = Rz(yaw) Ry(pitch) Rx(roll)): the scene's former
    hand-written parse, kept as the reference."""
    root = ET.fromstring(urdf)
    colors = {
        m.get("name"): np.array(m.find("color").get("rgba").split(), dtype=float) for m in root.findall("material")
    }
    out: dict[str, list] = {}
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            origin = visual.find("origin")
            T = np.eye(4)
            T[:3, :3] = pin.rpy.rpyToMatrix(*np.array(origin.get("rpy").split(), dtype=float))
            T[:3, 3] = np.array(origin.get("xyz").split(), dtype=float)
            box, cylinder = visual.find("geometry/box"), visual.find("geometry/cylinder")
            if box is not None:
                mesh = trimesh.creation.box(extents=np.array(box.get("size").split(), dtype=float))
            else:
                mesh = trimesh.creation.cylinder(
                    radius=float(cylinder.get("radius")), height=float(cylinder.get("length")), sections=28
                )
            out.setdefault(link.get("name"), []).append((T, mesh, colors[visual.find("material").get("name")]))
    return out


def test_link_meshes_are_the_urdf_visuals_in_place(robot, rng):
    meshes = link_meshes(robot.model, robot.urdf)
    reference = _urdf_visuals(robot.urdf)
    assert meshes.keys() == reference.keys()
    model, data = robot.model, robot.model.createData()
    for _ in range(5):
        q = rng.uniform(robot.geometry.q_min, robot.geometry.q_max)
        pin.framesForwardKinematics(model, data, q)
        for link, visuals in reference.items():
            oTl = data.oMf[model.getFrameId(link)].homogeneous
            expected = np.vstack(
                [(oTl @ T @ np.c_[m.vertices, np.ones(len(m.vertices))].T).T[:, :3] for T, m, _ in visuals]
            )
            actual = meshes[link].vertices @ oTl[:3, :3].T + oTl[:3, 3]
            np.testing.assert_allclose(actual, expected, atol=1e-12)
    for link, visuals in reference.items():
        rgba = np.vstack([np.tile((rgba * 255).astype(np.uint8), (len(m.faces), 1)) for _, m, rgba in visuals])
        np.testing.assert_array_equal(meshes[link].visual.face_colors, rgba)


def test_link_meshes_follow_a_non_default_geometry():
    from hisar.geometry import Geometry
    from hisar.robot import Robot

    robot = Robot(Geometry(a=0.5, b=0.3))
    forearm = link_meshes(robot.model, robot.urdf)["forearm"]
    assert np.isclose(forearm.vertices[:, 2].min(), -0.3 - 0.03, atol=1e-9)  # the 0.3 m link, its 30 mm radius


def test_a_ray_meets_a_sphere_where_the_geometry_says() -> None:
    import trimesh

    from app.scene.meshes import ray_hit

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    hit = ray_hit(sphere, (0.01, 0.0, 1.0), (0.0, 0.0, -1.0))
    assert hit is not None and abs(hit[0] - 0.01) < 1e-12 and abs(hit[1]) < 1e-12
    assert abs(hit[2] - np.sqrt(0.05**2 - 0.01**2)) < 2e-4  # the near side, to the tessellation's error
    assert ray_hit(sphere, (0.2, 0.0, 1.0), (0.0, 0.0, -1.0)) is None  # a miss
    assert ray_hit(sphere, (0.0, 0.0, 1.0), (0.0, 0.0, 1.0)) is None  # pointing away
