"""Click to centre: the clicked point comes to the image centre at the viewing distance, through the
same QP, limits and fulcrum constraint; a point the arm cannot bring there is refused with the reason."""

from __future__ import annotations

import numpy as np
import pytest

from hisar import commands as cmd
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator
from tests.waiting import SETTLE_S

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
            clock = asyncio.get_running_loop().time
            deadline = clock() + SETTLE_S  # generous: the verdict must not depend on the machine's speed
            while server.loop.latest.motion != "centre":  # the click has reached the loop
                assert clock() < deadline, "the click never started a centring"
                await asyncio.sleep(0.02)
            while server.loop.latest.motion == "centre" and clock() < deadline:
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


@pytest.mark.usefixtures("server_gl")  # (the monitor's picture of the scope, rendered on the server)
def test_a_click_on_the_monitors_picture_centres_the_driver_s_point_and_nobody_else_s() -> None:
    """The image map's request, as the browser sends it: ``/monitor-click/<token>?x,y``, same origin."""
    import asyncio
    import time
    import urllib.error
    import urllib.request

    from app.monitor.picture import CLICK_PATH, HEIGHT, WIDTH
    from app.server import DemoConfig, DemoServer
    from bench.wsclient import RawClient, run

    server = DemoServer(DemoConfig(port=0))
    server.start()

    def get(token: str, query: str, site: str = "same-origin") -> int:
        url = f"http://127.0.0.1:{server.port}{CLICK_PATH}{token}?{query}"
        request = urllib.request.Request(url, headers={"Sec-Fetch-Site": site})
        try:
            return urllib.request.urlopen(request, timeout=10).status
        except urllib.error.HTTPError as error:
            return error.code

    async def session() -> None:
        driver = RawClient(f"ws://127.0.0.1:{server.port}", "surgeon")
        watcher = RawClient(f"ws://127.0.0.1:{server.port}", "watcher")
        receivers = []
        for client in (driver, watcher):
            await client.connect()
            receivers.append(asyncio.create_task(client.receive()))
            await client.wait_for_element("Stop", timeout=30.0)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + SETTLE_S
        while len(server.clients) < 2 or any(c.monitor.picture_view is None for c in server.clients.values()):
            assert loop.time() < deadline, "no monitor picture"
            await asyncio.sleep(0.05)
        mine, theirs = (c for c in server.clients.values())
        assert server.ownership.may_drive(mine.client.client_id)
        view = mine.monitor.picture_view
        in_c = view.pose[:3, :3].T @ (top - view.pose[:3, 3])
        f = (HEIGHT / 2) / np.tan(view.fov / 2)
        x, y = int(WIDTH / 2 + f * in_c[0] / in_c[2]), int(HEIGHT / 2 + f * in_c[1] / in_c[2])
        assert 0 <= x < WIDTH and 0 <= y < HEIGHT
        q = server.loop.latest.cycle_report.q.copy()
        assert await asyncio.to_thread(get, mine.monitor.token, f"{x},{y}", "cross-site") == 403  # another page
        assert await asyncio.to_thread(get, "not-a-token", f"{x},{y}") == 404
        assert await asyncio.to_thread(get, mine.monitor.token, "x,y") == 400
        assert await asyncio.to_thread(get, theirs.monitor.token, f"{x},{y}") == 204  # a watcher's: refused
        await asyncio.sleep(1.0)
        assert np.array_equal(server.loop.latest.cycle_report.q, q), "a refused click moved the arm"
        assert await asyncio.to_thread(get, mine.monitor.token, f"{x},{y}") == 204
        await asyncio.sleep(0.5)
        deadline = loop.time() + SETTLE_S
        while server.loop.latest.motion == "centre" and loop.time() < deadline:
            await asyncio.sleep(0.05)
        for receiver in receivers:
            receiver.cancel()
        for client in (driver, watcher):
            await client.close()

    try:
        gallbladder = next(mesh for handle, mesh in server.scene._tissue if handle.name == "/patient/gallbladder")
        top = gallbladder.vertices[np.argmax(gallbladder.vertices[:, 2])]
        started = time.monotonic()
        run(session())
        assert time.monotonic() - started < 60
        poses = server.loop.latest.cycle_report.kinematics_after.poses
        in_camera = np.linalg.inv(poses["c"]) @ np.append(top, 1.0)
        assert np.hypot(in_camera[0], in_camera[1]) < 3e-3  # within a few mm of the image centre
        assert server.gate is not None and server.gate.counts.get("cross-site request") == 1
    finally:
        server.stop()
