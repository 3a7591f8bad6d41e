"""The real demo server without a browser: commands go through the path the GUI uses.

The server runs its control process at its real rate on a free port; each test drives it like a
browser would (hold messages at the GUI's rate, then a release) and checks, from the reports the
server receives, that the arm moved the right way, and from the control process's own watchdog
that the invariants held in every cycle.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.loop.control_process import ControlProcess
from app.loop.served import ServedLoop
from app.server import DemoConfig, DemoServer
from hisar import commands as cmd
from hisar.hold import BUTTON_HOLD_HZ, LOST_GRACE_S
from hisar.tasks import Mode
from hisar.teleop import HOLD_LOST, TeleopReport
from hisar.transforms import pose_displacement
from tests.waiting import SETTLE_S, eventually, until

HOLD_PERIOD = 1 / BUTTON_HOLD_HZ  # s, as the browser's on_hold


@pytest.fixture(scope="module")
def demo() -> Iterator[DemoServer]:
    server = DemoServer(DemoConfig(port=0))
    assert isinstance(server.loop, ControlProcess)  # the default
    server.start()
    try:
        yield server
    finally:
        server.stop()


def wait_idle(loop: ServedLoop, timeout: float = SETTLE_S) -> TeleopReport:
    until(lambda: loop.latest is not None and loop.latest.motion == "idle", "still moving", timeout)
    time.sleep(0.02)  # a few cycles at rest
    return loop.latest


def holding(loop: ServedLoop, direction: tuple[float, ...]) -> bool:
    """One hold message, as the browser's on_hold sends them; whether the loop reports the jog."""
    loop.submit(cmd.Jog(direction, "hold"))
    time.sleep(HOLD_PERIOD)
    return loop.latest.motion == "jog"


def hold(loop: ServedLoop, direction: tuple[float, ...], seconds: float) -> None:
    """Hold a jog for ``seconds`` of the loop's time (its cycles), whatever the wall clock: a loaded
    machine runs the loop late, and the same wall time would be fewer cycles of motion."""
    until(lambda: holding(loop, direction), "a held jog never moved the arm")
    end = loop.latest.cycle + round(seconds / loop.period)
    until(lambda: holding(loop, direction) and loop.latest.cycle >= end, "the jog ended while held", step=0)
    loop.submit(cmd.Jog(direction, "release"))


def jog_and_measure(demo: DemoServer, mode: Mode, direction: tuple[float, ...], seconds: float = 0.5):
    """Gaze displacement (in the gaze frame before the jog) and camera motion from one held jog."""
    loop = demo.loop
    loop.submit(cmd.SetMode(mode))
    before = wait_idle(loop).cycle_report.kinematics_after.poses
    hold(loop, direction, seconds)
    after = wait_idle(loop).cycle_report.kinematics_after.poses
    assert Mode(loop.settings()["mode"]) is mode
    gaze = pose_displacement(before["g"], after["g"])
    camera_move = before["c"][:3, :3].T @ (after["c"][:3, 3] - before["c"][:3, 3])  # in {c} before
    return gaze, camera_move


def test_pan_moves_the_gaze_across_the_image(demo: DemoServer) -> None:
    right, _ = jog_and_measure(demo, Mode.TRANSLATE_GAZE, (1, 0))
    up, _ = jog_and_measure(demo, Mode.TRANSLATE_GAZE, (0, 1))
    left, _ = jog_and_measure(demo, Mode.TRANSLATE_GAZE, (-1, 0))
    # Gaze x is image right, y image up; a 0.5 s hold at half speed moves about 10 mm.
    assert right[0] > 0.004 and abs(right[1]) < 0.2 * right[0]
    assert up[1] > 0.004 and abs(up[0]) < 0.2 * up[1]
    assert left[0] < -0.004
    for d in (right, up, left):
        assert abs(d[2]) < 0.25 * np.linalg.norm(d[:2])  # pan stays (mostly) in the image plane


def test_zoom_in_moves_the_camera_forward_along_its_line_of_sight(demo: DemoServer) -> None:
    _, forward = jog_and_measure(demo, Mode.ZOOM_GAZE, (1,))
    _, back = jog_and_measure(demo, Mode.ZOOM_GAZE, (-1,))
    assert forward[2] > 0.004 and np.linalg.norm(forward[:2]) < 0.2 * forward[2]  # {c} z is the line of sight
    assert back[2] < -0.004


def test_rotate_view_turns_the_image_about_the_line_of_sight(demo: DemoServer) -> None:
    left, _ = jog_and_measure(demo, Mode.ROTATE_VIEW, (1,))
    right, _ = jog_and_measure(demo, Mode.ROTATE_VIEW, (-1,))
    # The gaze position is L-weighted in rotate-view: held loosely, but it must not wander visibly.
    assert left[5] > np.deg2rad(5) and np.linalg.norm(left[:3]) < 2e-3
    assert right[5] < -np.deg2rad(5)


def test_pivot_swings_the_camera_about_the_gaze_point(demo: DemoServer) -> None:
    up, _ = jog_and_measure(demo, Mode.PIVOT_GAZE, (-1, 0), seconds=1.0)
    rightwards, _ = jog_and_measure(demo, Mode.PIVOT_GAZE, (0, 1), seconds=1.0)
    # Pivot-gaze is tracked least well (Section 4): the weights of Appendix I trade the rotation
    # against the L-weighted gaze position, so expect about a quarter of the commanded ~9°.
    assert up[3] < -np.deg2rad(1) and abs(up[4]) < 0.2 * abs(up[3])
    assert rightwards[4] > np.deg2rad(1) and abs(rightwards[3]) < 0.2 * abs(rightwards[4])
    # The gaze point gives way (it is L-weighted), no more than tilting the scope about the port by the
    # same angle would move it (the gaze point is ~170 mm from the port).
    for d in (up, rightwards):
        assert np.linalg.norm(d[:3]) < 0.2 * np.linalg.norm(d[3:])


def test_stop_halts_within_a_cycle(demo: DemoServer) -> None:
    loop = demo.loop
    loop.submit(cmd.SetMode(Mode.TRANSLATE_GAZE))
    wait_idle(loop)
    until(lambda: holding(loop, (0, -1)), "a held jog never moved the arm")
    loop.submit(cmd.Stop())
    until(lambda: loop.latest.motion == "stopped", "Stop did not stop", step=0.005)  # a report every 33 ms
    first = loop.latest
    assert np.all(first.cycle_report.qp.dq == 0)  # the first stopped cycle commands no motion
    until(lambda: loop.latest.cycle >= first.cycle + 50, "the loop did not run on")  # 0.1 s of its time
    later = loop.latest
    np.testing.assert_array_equal(later.cycle_report.q, first.cycle_report.q)  # not a nanoradian of creep
    # The stop is latched: holding a jog button again does nothing until Resume (the hold reached
    # the loop 50 cycles before the report looked at).
    loop.submit(cmd.Jog((0, -1), "hold"))
    held_at = loop.latest.cycle
    until(lambda: loop.latest.cycle >= held_at + 100, "the loop did not run on")
    assert loop.latest.motion == "stopped" and loop.latest.stopped
    loop.submit(cmd.Resume())
    wait_idle(loop)


def stopped_for(loop: ServedLoop, why: str) -> bool:
    """The arm's latched stop gives ``why``, or a protective stop of the watchdog latched before it
    (a loaded machine stalled the loop for its 0.1 s) and keeps its reason: a latched stop keeps the
    first (hisar.teleop_commands), and the arm is stopped either way."""
    latest = loop.latest
    return why in (latest.stopped or "") or (latest.motion == "stopped" and "protective stop" in (latest.stopped or ""))


def test_a_driver_leaving_stops_the_arm_unless_it_sent_nothing_and_the_arm_rests(demo: DemoServer) -> None:
    """A page that reloads itself at its start (at half resolution: app/panel/resolution.py) leaves as
    a driver; nothing of its moves, and the person must not find a latched stop at their first jog. A
    driver that sent a command, or that leaves the arm moving, stops it by leaving (docs/safety.md)."""
    loop = demo.loop
    wait_idle(loop)
    demo.ownership.connected(9001)  # (browsers as the ownership sees them: the server's callbacks run)
    assert demo.ownership.driver == 9001
    demo.ownership.disconnected(9001)
    seen = loop.latest.cycle
    until(lambda: loop.latest.cycle >= seen + 100, "the loop did not run on")
    assert loop.latest.motion == "idle" and loop.latest.stopped is None

    demo.ownership.connected(9002)
    assert demo.seam.submit(9002, cmd.SetMode(Mode.TRANSLATE_GAZE))  # it sent a command
    demo.ownership.disconnected(9002)
    until(lambda: stopped_for(loop, "left"), "the driver that commanded left without a stop")
    loop.submit(cmd.Resume())
    wait_idle(loop)

    demo.ownership.connected(9003)
    until(lambda: holding(loop, (0, -1)), "a held jog never moved the arm")  # not its own (a device's)
    demo.ownership.disconnected(9003)
    until(lambda: stopped_for(loop, "left"), "the driver left the arm moving without a stop")
    loop.submit(cmd.Jog((0, -1), "release"))
    loop.submit(cmd.Resume())
    wait_idle(loop)
    assert loop.latest.stopped is None


def test_a_frame_that_raises_leaves_the_publisher_running_and_the_reports_flowing(demo: DemoServer) -> None:
    """The publisher also refreshes the loop's reports that the rest of the server reads: a frame that
    raises (a CI run: viser's "deque mutated during iteration") must not end it, or the server's copy
    of the arm freezes while the arm goes on."""
    publisher = demo.publisher
    assert publisher is not None
    failures, frames = publisher.failed_frames, publisher.published_frames
    raised = []

    def raises_once(*args: object) -> None:
        raised.append(True)
        del publisher._show_frame  # the class's own from now on
        raise RuntimeError("deque mutated during iteration")

    publisher._show_frame = raises_once  # type: ignore[method-assign]
    until(lambda: raised, "the publisher never published")
    cycle = demo.loop.latest.cycle
    until(lambda: demo.loop.latest.cycle > cycle + 100, "the reports stopped after a frame raised")
    until(lambda: publisher.published_frames > frames + 10, "no frame was published after one raised")
    assert publisher.failed_frames == failures + 1


def test_home_returns_to_the_home_pose(demo: DemoServer) -> None:
    loop = demo.loop
    home_q = loop.settings()["home_q"]
    loop.submit(cmd.Home())

    def home() -> bool:
        report = loop.latest
        return (
            report is not None
            and report.motion == "idle"
            and np.allclose(report.cycle_report.q, home_q, rtol=0, atol=2e-4)
        )

    until(home, "the arm did not come to rest at home")
    assert loop.latest.refusal is None or "home" not in loop.latest.refusal


def test_a_jog_without_holds_stops_by_itself(demo: DemoServer) -> None:
    loop = demo.loop
    loop.submit(cmd.SetMode(Mode.TRANSLATE_GAZE))
    wait_idle(loop)
    loop.submit(cmd.Jog((1, 0), "hold"))  # and then silence: the browser went away mid-hold
    until(lambda: loop.latest.motion == "jog", "the hold did not start a jog", step=0.002)
    started = loop.latest.cycle
    stopped_after = (wait_idle(loop).cycle - started) * loop.period  # the loop's time, whatever its rate
    assert stopped_after < 1.0
    # Why it stopped is in the status panel (and was a notification) once the page has stayed silent
    # for the lost-hold grace: nothing came, so the signal is really lost.
    until(lambda: HOLD_LOST in demo.status.refusal.content, f"no reason shown: {demo.status.refusal.content!r}")


def test_a_late_hold_stops_the_arm_but_warns_nothing(demo: DemoServer) -> None:
    """A page that stalls past the dead-man: the arm stops at it, and the page's next hold (it was late,
    not gone) takes the warning back before it is shown."""
    loop = demo.loop
    demo.status.show_refusal("")
    wait_idle(loop)
    loop.submit(cmd.Jog((1, 0), "hold"))
    until(lambda: loop.latest.motion == "jog", "the hold did not start a jog", step=0.002)
    wait_idle(loop)  # the dead-man stopped it
    demo.seam.held_at = time.monotonic()  # what the seam notes when the driver's late hold comes in
    time.sleep(LOST_GRACE_S + 0.5)
    assert HOLD_LOST not in demo.status.refusal.content


def test_invariants_held_in_every_cycle(demo: DemoServer) -> None:
    """Runs last in this module: every cycle of all the motions above, checked in the control process."""
    demo.loop.refresh()
    monitor = demo.loop.monitor
    assert monitor is not None and monitor.steps == demo.loop.latest.cycle + 1  # every cycle, none skipped
    assert monitor.steps > 3000
    assert monitor.broken == []  # joint limits, velocity limits, port on the axis, Eq. 6, all finite
    assert monitor.qp_failures == 0
    assert 0 < monitor.max_port_distance_m <= 1e-9
    assert 0 < monitor.max_fulcrum_xy_commanded_m <= 1e-7
    assert demo.published_frames > 30  # the scene was published alongside
    assert "all held" in demo.status.text.content


def test_the_status_panel_gives_overruns_as_a_share_of_all_cycles(demo: DemoServer) -> None:
    import re

    pattern = r"(\d+) overruns \(([\d.e+-]+) % of (\d+) cycles\)"
    until(lambda: re.search(pattern, demo.status.text.content), f"no overruns shown: {demo.status.text.content}")
    found = re.search(pattern, demo.status.text.content)
    overruns, share, cycles = int(found[1]), float(found[2]), int(found[3])
    assert 0 < cycles <= demo.loop.cycles and overruns <= demo.loop.overruns
    assert share == pytest.approx(100 * overruns / cycles, rel=0.05, abs=1e-9)


def test_the_control_process_runs_at_the_priority_the_status_panel_shows(demo: DemoServer) -> None:
    import os

    from app.loop.child import CONTROL_NICENESS

    assert isinstance(demo.loop, ControlProcess) and demo.loop.pid is not None
    assert os.sched_getscheduler(demo.loop.pid) == os.SCHED_OTHER
    niceness = os.getpriority(os.PRIO_PROCESS, demo.loop.pid)
    if f"nice {CONTROL_NICENESS}" in demo.loop.priority:
        assert niceness == CONTROL_NICENESS
        if demo.loop.priority.endswith("its own scheduling group"):  # its own session, whose autogroup is reniced
            assert os.getsid(demo.loop.pid) == demo.loop.pid != os.getsid(0)
            autogroup = Path(f"/proc/{demo.loop.pid}/autogroup").read_text()
            assert autogroup.split()[-1] == str(CONTROL_NICENESS), autogroup
    else:  # not permitted here (an unprivileged user): as the server
        assert "not permitted" in demo.loop.priority and niceness == os.getpriority(os.PRIO_PROCESS, 0)
    shown = f"| scheduling | {demo.loop.priority} |"
    until(lambda: shown in demo.status.text.content, f"not shown: {shown}")  # a status frame comes at 8 Hz


def test_the_server_listens_on_localhost_only_by_default(caplog) -> None:  # type: ignore[no-untyped-def]
    assert DemoConfig().host == "127.0.0.1"
    exposed = DemoServer(DemoConfig(host="0.0.0.0", port=0))
    with caplog.at_level(logging.WARNING, logger="hisar.demo"):
        exposed.start()
    exposed.stop()
    assert any("0.0.0.0" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)


def test_a_gizmo_drag_over_the_websocket_moves_the_gaze_and_the_gizmo_snaps_back() -> None:
    """viser's own transform-controls messages, from a raw client (bench.wsclient): the GUI's path."""
    import asyncio
    import concurrent.futures

    from bench.wsclient import RawClient

    server = DemoServer(DemoConfig(port=0))
    server.start()
    try:

        async def drag() -> tuple[np.ndarray, np.ndarray, RawClient]:
            client = RawClient(f"ws://127.0.0.1:{server.port}", "driver")
            await client.connect()
            receiver = asyncio.create_task(client.receive())
            assert await client.wait_until_still(quiet=0.3, timeout=10.0)
            before = server.loop.latest.cycle_report.kinematics_after.poses["g"]
            await client.drag((0.01, 0.0, 0.0), hold=1.0)  # 10 mm along the gaze x (pan)
            await asyncio.sleep(0.5)
            after = server.loop.latest.cycle_report.kinematics_after.poses["g"]
            receiver.cancel()
            await client.close()
            return before, after, client

        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            before, after, client = pool.submit(asyncio.run, drag()).result()
        moved = pose_displacement(before, after)
        assert 0.008 < moved[0] < 0.0105 and abs(moved[1]) < 0.001  # tracked the target, at its speed limit
        # On release the gizmo returns to the actual gaze pose.
        np.testing.assert_allclose(client.gizmo_position, after[:3, 3], atol=1e-4)
    finally:
        server.stop()


@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGINT"])
def test_hisar_demo_starts_on_its_defaults_and_stops_cleanly(signal_name: str) -> None:
    import signal
    import subprocess
    import sys
    import urllib.request

    started = time.monotonic()
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        for line in process.stdout:  # type: ignore[union-attr]  # (viser prints its own banner first)
            if "ready at" in line:
                break
        assert "ready at http://localhost:" in line, line
        url = line.split("ready at ")[1].strip()
        assert urllib.request.urlopen(url, timeout=SETTLE_S).status == 200
        startup = time.monotonic() - started
        process.send_signal(getattr(signal, signal_name))
        assert process.wait(timeout=SETTLE_S) == 0
    finally:
        process.kill()
        # And close its pipes: a child it was still spawning (the scope render process, started by the
        # feed's thread) holds them until it notices (3 s here, longer on a loaded machine).
        process.communicate(timeout=SETTLE_S)
    print(f"startup to a served page: {startup:.2f} s")


def test_the_control_process_stops_when_the_server_is_killed() -> None:
    """No robot loop outlives its server: a killed server's control process notices and exits."""
    import os
    import signal
    import subprocess
    import sys

    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        for line in process.stdout:  # type: ignore[union-attr]
            if "ready at" in line:
                break
        children = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
        (child,) = [int(c) for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=SETTLE_S)
        until(
            lambda: not os.path.exists(f"/proc/{child}") or "Z" in _state(child),
            "the control process outlived its server",
        )
    finally:
        process.kill()
        process.communicate(timeout=SETTLE_S)  # and close its pipes (see the test above)


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0]
    except OSError:
        return "gone"


def test_a_control_process_that_cannot_start_says_why(tmp_path: Path) -> None:
    from app.loop.control_process import ControlProcess
    from app.loop.recipe import LoopRecipe

    broken = tmp_path / "broken.script"
    broken.write_text("mode pan\njog sideways 1\n")
    loop = ControlProcess(LoopRecipe(500.0, script=str(broken)))
    with pytest.raises(RuntimeError, match=r"could not start.*broken\.script:2"):
        loop.start()
    assert not loop.running


def _sleep_long() -> None:
    time.sleep(100)


def test_a_killed_childs_exit_code_is_found_while_other_threads_ask_whether_it_lives() -> None:
    """Why the test below failed now and then ("exit code None"): the watchdog's ``running`` reaped the
    child between the dying pipe and the join (multiprocessing then says None). Without the look
    again in exit_code about one kill in ten here gave None."""
    import multiprocessing as mp
    import multiprocessing.connection
    import os
    import signal
    import threading

    from app.loop.control_process import exit_code

    for _ in range(30):
        child = mp.get_context("spawn").Process(target=_sleep_long, daemon=True)
        child.start()
        done = threading.Event()

        def ask(child: mp.process.BaseProcess = child, done: threading.Event = done) -> None:
            while not done.is_set():
                child.is_alive()

        askers = [threading.Thread(target=ask) for _ in range(2)]
        for asker in askers:
            asker.start()
        os.kill(child.pid, signal.SIGKILL)
        mp.connection.wait([child.sentinel])  # its end of the pipes closed: what the server notices first
        try:
            assert exit_code(child) == -signal.SIGKILL
        finally:
            done.set()
            for asker in askers:
                asker.join()


def test_a_dead_control_process_stops_the_server_with_the_reason() -> None:
    import os
    import signal

    server = DemoServer(DemoConfig(port=0))
    server.start()
    try:
        assert server.loop.pid is not None
        os.kill(server.loop.pid, signal.SIGKILL)
        until(server._stop.is_set, "the server went on without its control loop")  # the publisher shut it down
        assert not server.loop.running
        assert "died" in str(server.loop.error) and "-9" in str(server.loop.error)
    finally:
        server.stop()


def test_a_light_overview_moves_the_arm_once_a_second_and_shows_where_it_stopped() -> None:
    """Two browsers over the protocol; one ticks Light overview (a page without a GPU): while the arm
    moves it receives the arm's poses about once a second, the other at the publisher's rate, and
    both end on the state the arm stopped in."""
    import asyncio

    from app.scene.arm_view import LIGHT_OVERVIEW_HZ
    from bench.wsclient import RawClient, run

    server = DemoServer(DemoConfig(port=0))
    server.start()
    url = f"ws://127.0.0.1:{server.port}"

    async def session() -> tuple[int, int, float]:
        clients, receivers = [RawClient(url, "live"), RawClient(url, "light")], []
        for client in clients:
            await client.connect()
            receivers.append(asyncio.create_task(client.receive()))
            await client.wait_for_element("Light overview", timeout=30.0)
        light = clients[1]
        while len(server.clients) < 2:
            await asyncio.sleep(0.05)
        await light.set_value("Light overview", True)
        mine, theirs = server.clients.values()
        while not theirs.arm.light:
            await asyncio.sleep(0.02)
        driver = mine.client.client_id
        assert server.ownership.may_drive(driver)
        await asyncio.sleep(1.5)
        start = time.perf_counter()
        while time.perf_counter() - start < 3.0:  # a held pan button, right
            server.seam.submit(driver, cmd.Jog((1.0, 0.0), "hold"))
            await asyncio.sleep(0.1)
        server.seam.submit(driver, cmd.Jog((0.0, 0.0), "release"))
        end = time.perf_counter()
        counts = [sum(start + 0.2 < t < end for t in client.motion) for client in clients]
        await eventually(lambda: server.loop.latest.motion == "idle", "the arm did not come to rest")

        def showing_the_end() -> bool:  # at rest: the light one's last update comes (at its rate)
            final = server.scene.frame(server.loop.latest).state
            return mine.arm._shown == final and theirs.arm._shown == final

        await eventually(showing_the_end, "a browser does not show where it stopped")
        last = light.motion[-1] - end
        for receiver in receivers:
            receiver.cancel()
        for client in clients:
            await client.close()
        return counts[0], counts[1], last

    try:
        live_updates, light_updates, last = run(session())
    finally:
        server.stop()
    print(f"\nin 2.8 s of motion: {live_updates} pose updates live, {light_updates} light")
    # The light one is held to its rate; the live one is not (at the publisher's rate: 84 updates on
    # an idle machine, a third of that when loaded, and the light one's at most 3.8 either way).
    light_most = 2.8 * LIGHT_OVERVIEW_HZ + 1
    assert 1 <= light_updates <= light_most, f"the light one had {light_updates}"
    assert live_updates > 2 * light_most, f"the live overview had {live_updates} pose updates in 2.8 s of motion"
    # (where it stopped is checked above, in the session: showing_the_end. When its last update came
    # against the release is not: a loaded machine can end the hold by its dead-man before the release)
    print(f"the light overview's last update {last * 1e3:+.0f} ms from the release")
