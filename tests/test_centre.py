"""Click to centre: the clicked point comes to the image centre at the viewing distance, through the
same QP, limits and fulcrum constraint; a point the arm cannot bring there is refused with the reason."""

from __future__ import annotations

import numpy as np

from hisar import commands as cmd
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator

DT = 0.002


def drive_until_done(teleop: Teleoperator, seconds: float = 10.0) -> list[str]:
    refusals = []
    g = teleop.sim.geometry
    for _ in range(int(seconds / DT)):
        report = teleop.cycle()
        q = report.cycle_report.q
        assert report.cycle_report.plant.port_distance <= 1e-9  # the instrument axis through the port
        assert np.all(q >= g.q_min - 1e-12) and np.all(q <= g.q_max + 1e-12)
        if report.refusal:
            refusals.append(report.refusal)
        if report.motion != "centre":
            break
    return refusals


def test_a_clicked_point_comes_to_the_image_centre_at_the_viewing_distance() -> None:
    teleop = Teleoperator(Simulation(dt=DT))
    poses = teleop.sim.kinematics().poses
    point = poses["g"][:3, 3] + np.array([0.015, -0.010, 0.004])  # beside the gaze point, on the tissue
    assert teleop.submit(cmd.CentreOn(tuple(point))) is None
    assert not drive_until_done(teleop)
    poses = teleop.sim.kinematics().poses
    in_camera = np.linalg.inv(poses["c"]) @ np.append(point, 1.0)
    assert np.hypot(in_camera[0], in_camera[1]) < 1e-3  # on the optical axis: the image centre
    assert abs(in_camera[2] - teleop.sim.geometry.gaze_distance) < 1e-3  # at the viewing distance


def test_a_point_the_arm_cannot_centre_is_refused_with_the_reason() -> None:
    teleop = Teleoperator(Simulation(dt=DT))
    far = teleop.sim.plant.port + np.array([0.0, 0.0, -0.5])  # half a metre below the port: past the scope's reach
    assert teleop.submit(cmd.CentreOn(tuple(far))) is None
    refusals = drive_until_done(teleop, seconds=20.0)
    assert teleop.motion == "idle"
    assert refusals and refusals[-1].startswith("cannot centre on that point"), refusals


def test_garbage_is_refused_and_changes_nothing() -> None:
    teleop = Teleoperator(Simulation(dt=DT))
    for point in ((np.nan, 0, 0), (1e9, 0, 0), (0.0, 0.0)):
        assert teleop.submit(cmd.CentreOn(point)).startswith("cannot centre")  # type: ignore[arg-type, union-attr]
    assert teleop.motion == "idle"


def test_a_click_on_the_gallbladder_over_the_protocol_centres_it() -> None:
    """As a browser sends a click on a scene node: its ray; the server finds where it meets the tissue."""
    import asyncio

    import pytest

    from app.server import DemoConfig, DemoServer
    from bench.wsclient import RawClient, run

    server = DemoServer(DemoConfig(port=0))
    server.start()
    try:
        gallbladder = next(mesh for handle, mesh in server.scene._tissue if handle.name == "/patient/gallbladder")
        top = gallbladder.vertices[np.argmax(gallbladder.vertices[:, 2])]

        async def click() -> None:
            client = RawClient(f"ws://127.0.0.1:{server.port}", "surgeon")
            await client.connect()
            receiver = asyncio.create_task(client.receive())
            await client.wait_for_element("Stop", timeout=30.0)
            await client.send(
                {
                    "type": "SceneNodeClickMessage",
                    "name": "/patient/gallbladder",
                    "instance_index": None,
                    "ray_origin": tuple(float(v) for v in top + np.array([0.0, 0.0, 0.2])),
                    "ray_direction": (0.0, 0.0, -1.0),
                    "screen_pos": (0.5, 0.5),
                    "modifier": None,
                    "owner": client.owners["/patient/gallbladder"],  # (viser routes a click by it)
                }
            )
            deadline = asyncio.get_running_loop().time() + 20.0
            await asyncio.sleep(0.5)
            while server.loop.latest.motion == "centre" and asyncio.get_running_loop().time() < deadline:
                await asyncio.sleep(0.05)
            receiver.cancel()
            await client.close()

        run(click())
        poses = server.loop.latest.cycle_report.kinematics_after.poses
        in_camera = np.linalg.inv(poses["c"]) @ np.append(top, 1.0)
        assert np.hypot(in_camera[0], in_camera[1]) < 3e-3  # within a few mm of the image centre
        assert in_camera[2] == pytest.approx(server.loop.geometry.gaze_distance, abs=3e-3)
        assert server.loop.monitor is not None and not server.loop.monitor.broken
    finally:
        server.stop()
