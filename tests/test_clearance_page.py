"""What the page makes of the clearance's reading (issue 22), without a browser: the status rows, the
no-go regions' scene nodes and their picture through the scope, the patient drawn."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import viser

from app.panel.clearance_rows import clearance_rows, tissue_distance_text
from app.scene.nogo_view import NoGoView
from app.scene.overview import drawn_anatomy
from hisar import commands as cmd
from hisar.anatomy import default_anatomy_dir
from hisar.control.clearance import ClearanceReading
from hisar.nogo import NoGoRegion
from hisar.simulation import Simulation
from hisar.tasks import Mode
from hisar.teleop import Teleoperator


def test_the_status_rows_say_the_distance_the_status_and_the_regions() -> None:
    t = Teleoperator(Simulation())
    t.submit(cmd.AddNoGo("sphere", (0.0, 0.43, -0.99), (0.02,)))
    report = t.cycle()
    rows = "\n".join(clearance_rows(report.tissue))
    d = report.tissue.distance
    assert f"| tissue | {d * 1e3:.1f} mm to the {report.tissue.tissue} (the lens, keeps 10 mm) |" in rows
    assert "| no-go regions | sphere 1: 20 mm about (0, 430, -990) mm |" in rows
    assert "clearance |" not in rows  # at home nothing slows
    holding = report.tissue._replace(status="holding: clearance reached (10 mm to the bowel)")
    assert "| clearance | **holding: clearance reached (10 mm to the bowel)** |" in clearance_rows(holding)
    assert clearance_rows(None) == [] and tissue_distance_text(ClearanceReading(None, None, None)) == ""


def test_the_regions_nodes_follow_the_regions() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        view = NoGoView(server)
        sphere = NoGoRegion("sphere", (0.0, 0.4, -0.95), (0.02,))
        box = NoGoRegion("box", (0.05, 0.4, -0.95), (0.01, 0.02, 0.03))
        view.show((sphere, box))
        nodes = server.scene._handle_from_node_name
        assert {"/nogo/sphere_1", "/nogo/box_2"} <= set(nodes)
        np.testing.assert_allclose(nodes["/nogo/box_2"].position, box.centre)
        view.show((box,))  # the first cleared: the box is number 1 now, as the status names it
        assert "/nogo/sphere_1" not in nodes and "/nogo/box_2" not in nodes and "/nogo/box_1" in nodes
        view.show(())
        assert not [name for name in nodes if name.startswith("/nogo/")]
    finally:
        server.stop()


@pytest.mark.usefixtures("server_gl")
def test_the_scope_picture_shows_a_region_in_front_of_the_lens_and_nothing_else() -> None:
    from hisar.render import CavityRenderer, cavity

    sim = Simulation()
    c = sim.kinematics().poses["c"]
    renderer = CavityRenderer(cavity(sim.plant.port), 160, 120)
    try:
        fov = sim.geometry.angle_of_view
        plain = renderer.render(c, fov).astype(int)
        ahead = NoGoRegion("sphere", tuple(c[:3, 3] + 0.05 * c[:3, 2]), (0.01,))
        behind = NoGoRegion("sphere", tuple(c[:3, 3] - 0.05 * c[:3, 2]), (0.01,))
        shown = renderer.render(c, fov, None, (ahead,)).astype(int)
        assert np.array_equal(renderer.render(c, fov, None, (behind,)).astype(int), plain)
    finally:
        renderer.release()
    centre, corner = shown[60, 80] - plain[60, 80], shown[5, 5] - plain[5, 5]
    assert centre[2] > 30 and not corner.any(), f"the sphere's centre changed by {centre}, a corner by {corner}"
    assert shown[60, 80, 2] < 250, "translucent: the tissue behind still shows"


def test_the_scene_draws_the_patient_the_loop_keeps_clear_of(tmp_path: Path) -> None:
    folder = tmp_path / "patient"
    shutil.copytree(default_anatomy_dir(), folder)
    sim = Simulation(anatomy=str(folder))
    drawn = drawn_anatomy(Teleoperator(sim).settings())
    assert drawn is not None and drawn.source == folder.resolve()
    assert drawn_anatomy(Teleoperator(Simulation()).settings()) is None  # the default patient
    assert drawn_anatomy({"mode": Mode.ZOOM_GAZE.value}) is None  # a session from before the anatomy
