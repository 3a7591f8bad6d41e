"""The server under attack: hostile or clumsy browsers, on loopback, over viser's own protocol.

Each test runs the real server (its control process at its real rate) and talks to it as a browser
would, with ``bench.wsclient.RawClient``: GUI clicks, hold messages, property updates, uploads and
floods that a page could send. Floods are bounded in count and time.
"""

from __future__ import annotations

import asyncio
import gc
import os
import signal
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import websockets

from app.loop.control_process import ControlProcess
from app.panel.publisher import TRIM_INTERVAL_S
from app.server import DemoConfig, DemoServer
from bench.wsclient import RawClient, run
from hisar.tasks import Mode
from tests import waiting
from tests.waiting import SETTLE_S

pytestmark = pytest.mark.slow


def start(**options: object) -> DemoServer:
    server = DemoServer(DemoConfig(port=0, **options))  # type: ignore[arg-type]
    server.start()
    return server


@pytest.fixture
def demo(tmp_path: Path) -> Iterator[DemoServer]:
    server = start(record_dir=tmp_path / "recordings")
    try:
        yield server
    finally:
        server.stop()


async def connected(server: DemoServer, name: str) -> tuple[RawClient, asyncio.Task]:
    """A raw client that has its panel (its own Stop button is the last of the Motion folder)."""
    client = RawClient(f"ws://127.0.0.1:{server.port}", name)
    await client.connect()
    receiver = asyncio.create_task(client.receive())
    await client.wait_for_element("Stop", timeout=30.0)
    await client.wait_for_element("Resume", timeout=30.0)
    return client, receiver


async def eventually(condition, timeout: float = SETTLE_S, step: float = 0.005) -> float:  # type: ignore[no-untyped-def]
    """Seconds until ``condition()`` held (fails after ``timeout``: generous, the verdict is not a time)."""
    return await waiting.eventually(condition, "not within the time allowed", timeout, step)


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


# -- Stop first ------------------------------------------------------------------------------------


def test_stop_from_a_watcher_under_a_flood_is_as_quick_as_without(demo: DemoServer) -> None:
    """What is promised: a watcher's Stop is acted on at once, not behind another client's flood (the
    gate acts on a Stop press on the event loop, before any queue). Measured as the same Stop without
    the flood, in the same test: on an idle machine both are a few ms to tens of ms; a Stop queued
    behind the flood's backlog would take seconds (the gate reads a flooder at 800 messages/s)."""
    from bench.flood import start_flood

    async def stop_and_resume(stopper: RawClient) -> float:
        """Seconds from a Stop press to the loop's report of it; then Resume."""
        stops = demo.loop.signals.stops
        await stopper.click("Stop")
        raised = await eventually(lambda: demo.loop.signals.stops > stops, step=0.001)
        return raised + await eventually(lambda: demo.loop.latest.motion == "stopped")

    async def scenario() -> tuple[float, float]:
        driver, r1 = await connected(demo, "driver")
        stopper, r2 = await connected(demo, "stopper")
        await eventually(lambda: demo.loop.latest is not None)
        quiet = await stop_and_resume(stopper)
        await driver.click("Resume")
        await eventually(lambda: not demo.loop.latest.stopped)
        flood = start_flood(f"ws://127.0.0.1:{demo.port}", seconds=30.0)  # a watcher, in its own process
        holding = True

        async def hold_up() -> None:  # the driver holds "↑ Up" (hold messages at 10 Hz)
            while holding:
                await driver.hold("↑ Up")
                await asyncio.sleep(0.1)

        holder = asyncio.create_task(hold_up())
        await eventually(lambda: demo.loop.latest is not None and demo.loop.latest.motion == "jog")
        await eventually(lambda: len(demo.clients) == 3)
        await eventually(lambda: demo.gate.counts.get("over budget", 0) > 2000)  # a sustained flood
        assert demo.loop.latest.motion == "jog"
        flooded = await stop_and_resume(stopper)
        q = demo.loop.latest.cycle_report.q.copy()
        await asyncio.sleep(0.3)
        np.testing.assert_array_equal(demo.loop.latest.cycle_report.q, q)  # it stays stopped, flood or not
        holding = False
        await holder
        flood.terminate()  # (closing politely would wait for the server to read through its backlog)
        flood.join(10)
        for client, receiver in ((driver, r1), (stopper, r2)):
            receiver.cancel()
            await client.close()
        assert not driver.notified("Too many messages") and not stopper.notified("Too many messages")
        return quiet, flooded

    quiet, flooded = run(scenario())
    counts = demo.gate.counts
    print(f"flood: {counts}; Stop to stopped: {quiet * 1e3:.0f} ms without the flood, {flooded * 1e3:.0f} ms in it")
    assert counts["told: Too many messages"] >= 1  # the flooder was told, and nobody else (above)
    # Seconds behind a backlog, not a slower machine's milliseconds: as quick as without, give or take
    # the machine's own jitter (a loaded 2-core VM stalls a process for 100-200 ms now and then).
    assert flooded < 4 * quiet + 0.5, f"{flooded:.3f} s in the flood, {quiet:.3f} s without"


# -- same origin ---------------------------------------------------------------------------------------


def test_another_page_cannot_connect_and_another_host_name_is_refused(demo: DemoServer) -> None:
    url = f"ws://127.0.0.1:{demo.port}"

    async def foreign() -> int:
        with pytest.raises(websockets.InvalidStatus) as refused:
            await RawClient(url, "evil").connect(origin="http://evil.example")
        return refused.value.response.status_code

    assert run(foreign()) == 403

    async def own_page() -> bool:
        client = RawClient(url, "own")
        await client.connect(origin=f"http://127.0.0.1:{demo.port}")  # the page as the browser loaded it
        receiver = asyncio.create_task(client.receive())
        await client.wait_for_element("Stop", timeout=30.0)
        receiver.cancel()
        await client.close()
        return True

    assert run(own_page())
    page = urllib.request.Request(f"http://127.0.0.1:{demo.port}/", headers={"Host": "evil.example"})
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(page, timeout=10)
    assert refused.value.code == 403  # DNS rebinding: the page is not served under another name
    assert urllib.request.urlopen(f"http://localhost:{demo.port}/", timeout=10).status == 200


def test_a_name_given_for_a_proxy_is_served() -> None:
    server = start(allowed_hosts=("hisar.example",))
    try:
        page = urllib.request.Request(f"http://127.0.0.1:{server.port}/", headers={"Host": "hisar.example"})
        assert urllib.request.urlopen(page, timeout=10).status == 200
    finally:
        server.stop()


# -- tokens ----------------------------------------------------------------------------------------------


def test_a_non_ascii_token_works_and_wrong_ones_are_throttled_in_the_page() -> None:
    token = "pässwört-手術-🔑"
    server = start(control_token=token)
    try:

        async def scenario() -> tuple[list[str], RawClient]:
            client, receiver = await connected(server, "guesser")
            for guess in ("a", "b", "c", "d"):
                await client.set_value("Control token", guess)
                await client.click("Take control")
                await asyncio.sleep(0.3)
            refusals = [body for title, body in client.notifications if title == "Control refused"]
            assert server.ownership.driver is None
            field = client.elements["Control token"]
            await asyncio.sleep(server.ownership.throttle.wait(0) + 0.1)
            await client.set_value("Control token", token)
            await eventually(lambda: client.values.get(field) == "•" * len(token))  # masked on screen
            await client.click("Take control")
            await eventually(lambda: server.ownership.driver is not None)
            receiver.cancel()
            await client.close()
            return refusals, client

        refusals, _ = run(scenario())
        assert refusals[:3] == ["wrong control token"] * 3
        assert refusals[3].startswith("too many wrong tokens")
    finally:
        server.stop()


def test_the_token_can_come_from_a_file_or_the_environment(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from app.cli import control_token

    path = tmp_path / "token"
    path.write_text("from-the-file\n", encoding="utf-8")
    assert control_token(None, str(path)) == "from-the-file"
    monkeypatch.setenv("HISAR_CONTROL_TOKEN", "from-the-environment")
    assert control_token(None, None) == "from-the-environment"
    with pytest.raises(SystemExit):
        control_token(None, str(tmp_path / "missing"))


# -- connection bookkeeping ---------------------------------------------------------------------------------


def test_quick_connects_and_closes_leave_no_ghost_driver_and_no_leak(demo: DemoServer) -> None:
    url = f"ws://127.0.0.1:{demo.port}"

    async def churn(pairs: int) -> None:
        async def one() -> None:
            client = RawClient(url, "churn")
            await client.connect()
            await client.close()

        for _ in range(pairs // 10):
            await asyncio.gather(*(one() for _ in range(10)))

    async def settle() -> None:
        await eventually(lambda: not demo.server.get_clients() and not demo.clients, step=0.05)
        await asyncio.sleep(TRIM_INTERVAL_S + 0.5)  # the server returns freed memory after clients leave

    async def scenario() -> tuple[float, float, int | None, int]:
        await churn(30)  # warm-up: first allocations, caches
        await settle()
        gc.collect()
        before = rss_mb()
        await churn(100)
        await settle()
        gc.collect()
        after = rss_mb()
        client, receiver = await connected(demo, "newcomer")
        # (who drives is decided first, then the newcomer's controls are built and listed)
        await eventually(lambda: demo.ownership.driver is not None and bool(demo.clients))
        driver, sessions = demo.ownership.driver, set(demo.clients)
        await client.click("Resume")  # (the churned drivers' leaving latched a stop, as a driver leaving does)
        await asyncio.sleep(0.2)
        await client.hold("↑ Up")  # it drives
        await eventually(lambda: demo.loop.latest.motion == "jog")
        receiver.cancel()
        await client.close()
        return before, after, driver, sessions

    before, after, driver, sessions = run(scenario())
    print(f"RSS before 100 connect+close pairs {before:.0f} MB, after {after:.0f} MB")
    assert sessions == {driver}  # the newcomer drives, and no ghost of the churn is left
    assert after - before < 20.0


# -- uploads and properties -----------------------------------------------------------------------------------


def test_an_upload_is_refused_at_its_first_message(demo: DemoServer) -> None:
    async def scenario() -> tuple[float, float, RawClient]:
        client, receiver = await connected(demo, "uploader")
        target = await client.wait_for_element("Take control")
        gc.collect()
        before = rss_mb()
        transfer = "t-1"
        part = b"\0" * 1_000_000
        await client.send(
            {
                "type": "FileTransferStartUpload",
                "source_component_uuid": target,
                "transfer_uuid": transfer,
                "filename": "huge.bin",
                "mime_type": "application/octet-stream",
                "part_count": 300,
                "size_bytes": 300_000_000,
            }
        )
        for index in range(60):  # 60 of its 300 MB
            await client.send(
                {
                    "type": "FileTransferPart",
                    "source_component_uuid": target,
                    "transfer_uuid": transfer,
                    "part_index": index,
                    "content": part,
                }
            )
        await eventually(lambda: client.notified("Upload refused"))
        await asyncio.sleep(0.5)
        gc.collect()
        after = rss_mb()
        receiver.cancel()
        await client.close()
        return before, after, client

    before, after, _ = run(scenario())
    assert after - before < 20.0
    assert not demo.server.gui._current_file_upload_states
    assert demo.gate.counts["refused type"] >= 61


def test_a_watchers_property_and_value_messages_change_nothing(demo: DemoServer) -> None:
    async def scenario() -> None:
        driver, r1 = await connected(demo, "driver")
        watcher, r2 = await connected(demo, "watcher")
        record = await watcher.wait_for_element("Record")
        # Empty the shared Record button's callbacks, relabel it, re-enable what is disabled for it.
        await watcher.send({"type": "GuiUpdateMessage", "uuid": record, "updates": {"update_cb": []}})
        await watcher.send({"type": "GuiUpdateMessage", "uuid": record, "updates": {"label": "pwned", "value": True}})
        await watcher.click("Record")  # driver-only: dropped
        await watcher.set_value("Mode", "Zoom")  # its own Mode buttons, driver-only: dropped
        await watcher.set_value("Speed (%)", 100)
        await asyncio.sleep(0.5)
        assert demo.loop.recording is None
        assert demo.loop.settings()["mode"] == "translate-gaze" and demo.loop.settings()["speed_fraction"] == 0.5
        assert watcher.notified("You are watching")
        handle = demo.recording_panel.record
        assert handle.label == "Record" and len(handle._impl.update_cb) == 1
        await driver.set_value("Speed (%)", 1e9)  # the driver's value is checked against the slider's range
        await driver.set_value("Mode", "Warp")
        await asyncio.sleep(0.3)
        assert demo.loop.settings()["speed_fraction"] == 0.5 and demo.loop.settings()["mode"] == "translate-gaze"
        assert driver.notified("Value refused")
        await driver.click("Record")
        await eventually(lambda: demo.loop.recording is not None)
        await driver.click("Record")
        await eventually(lambda: demo.loop.recording is None)
        for client, receiver in ((driver, r1), (watcher, r2)):
            receiver.cancel()
            await client.close()

    run(scenario())
    assert demo.gate.counts["property"] == 2 and demo.gate.counts["watcher"] >= 3 and demo.gate.counts["value"] == 2


# -- a hung control process -----------------------------------------------------------------------------------


def test_a_stopped_control_process_is_shown_while_stopped_and_latches_a_stop(demo: DemoServer) -> None:
    assert isinstance(demo.loop, ControlProcess) and demo.loop.pid is not None

    async def scenario() -> float:
        client, receiver = await connected(demo, "driver")
        os.kill(demo.loop.pid, signal.SIGSTOP)
        try:
            shown = await eventually(lambda: client.notified("Control loop not running"))
            assert "not running" in demo.status.alarm.content
        finally:
            os.kill(demo.loop.pid, signal.SIGCONT)
        await eventually(lambda: demo.watchdog.state == "ok")
        await eventually(lambda: "protective stop" in (demo.loop.latest.stopped or ""))
        await client.hold("→ Right")  # refused while latched: the driver must press Resume
        await asyncio.sleep(0.3)
        assert demo.loop.latest.motion == "stopped"
        await client.click("Resume")
        await eventually(lambda: demo.loop.latest.motion != "stopped")
        receiver.cancel()
        await client.close()
        return shown

    stalls = demo.watchdog.stalls  # (a loaded machine may have stalled the loop before)
    shown = run(scenario())
    print(f"SIGSTOP shown in the page after {shown * 1e3:.0f} ms")
    # What is promised: the page is told by the server's watchdog while the loop is still stopped
    # (above: before SIGCONT), however long the stall, and the stop it latched holds until Resume.
    assert demo.watchdog.stalls > stalls


# -- the order of a button's messages ----------------------------------------------------------------------------


def test_a_click_on_a_jog_button_moves_one_step_and_warns_nothing(demo: DemoServer) -> None:
    """A click is a hold message and, some time later, the click (the release), as a browser sends them.

    The release waits at least viser's 50 ms GUI throttle, and far longer on a page busy rendering in
    software: however late it comes, with no hold repeat before it the press is one step. Only repeats
    (the button held in the page's own time) move on, and a release then stops without a warning.
    """
    from hisar.transforms import pose_displacement

    release_delays = (0.0, 0.0, 0.05, 0.15, 0.35)  # s from the hold to the release

    def gaze_moved_from(before: np.ndarray) -> bool:
        return not np.array_equal(before, demo.loop.latest.cycle_report.kinematics_after.poses["g"])

    async def moved(client: RawClient, holds: int, release_after: float) -> float:
        await eventually(lambda: demo.loop.latest is not None and demo.loop.latest.motion == "idle")
        await asyncio.sleep(0.1)
        before = demo.loop.latest.cycle_report.kinematics_after.poses["g"]
        for k in range(holds):
            if k:
                await asyncio.sleep(0.1)  # the page's 10 Hz repeats
            await client.hold("→ Right")
        await asyncio.sleep(release_after)
        await client.click("→ Right")
        await eventually(lambda: gaze_moved_from(before))  # a click moves one step, however late
        await eventually(lambda: demo.loop.latest.motion == "idle")
        after = demo.loop.latest.cycle_report.kinematics_after.poses["g"]
        return float(pose_displacement(before, after)[0])

    async def scenario() -> tuple[list[float], float, RawClient]:
        client, receiver = await connected(demo, "clicker")
        steps = [await moved(client, 1, delay) for delay in release_delays]
        held = await moved(client, 8, 0.0)  # 0.8 s held
        await asyncio.sleep(1.0)  # a late dead-man warning would have arrived by now
        receiver.cancel()
        await client.close()
        return steps, held, client

    steps, held, client = run(scenario())
    print(f"click steps (m) with the release {release_delays} s late: {steps}; a 0.8 s hold {held:.4f} m")
    click_step = Mode.TRANSLATE_GAZE.spec.click_step
    # A click ramps up until it has gone a click step, then down as fast: under two steps, every time.
    assert all(0.9 * click_step < step < 2 * click_step for step in steps), steps
    assert max(steps) - min(steps) < 0.01 * click_step, f"a late release moved further: {steps}"
    assert held > 3 * max(steps), f"a 0.8 s hold moved {held} m"
    assert not client.notified("Motion refused"), client.notifications


# -- replays ---------------------------------------------------------------------------------------------------


def test_a_replay_belongs_to_its_driver_and_takes_only_its_speeds(tmp_path: Path) -> None:
    import argparse

    from app.loop.recipe import LoopRecipe
    from app.runs import recipe_for
    from app.server import serve_loop

    path, script = tmp_path / "session.jsonl", tmp_path / "pan.script"
    script.write_text("mode pan\njog right 1\nwait 5\n", encoding="utf-8")
    recording = LoopRecipe(500.0, script=str(script), record=str(path)).build()
    recording.run_cycles(3000)
    recording.close_recording()
    args = argparse.Namespace(replay=str(path), script=None, record=None, headless=False, duration=None)
    config = DemoConfig(port=0)
    server = DemoServer(config, loop=serve_loop(recipe_for(args, config), config), replay=True)
    server.start()
    try:

        async def scenario() -> tuple[RawClient, RawClient]:
            driver, r1 = await connected(server, "driver")
            watcher, r2 = await connected(server, "watcher")
            await watcher.click("Play")
            await watcher.set_value("Replay speed", "4×")
            await asyncio.sleep(0.5)
            assert server.loop.paused and server.loop.speed == 1.0  # the watcher changed nothing
            await driver.set_value("Replay speed", "1000×")  # not one of the choices
            await driver.hold("→ Right")  # a replay is watched, not driven
            await asyncio.sleep(0.5)
            assert server.loop.speed == 1.0
            await driver.set_value("Replay speed", "2×")
            await driver.click("Play")
            await eventually(lambda: not server.loop.paused and server.loop.speed == 2.0)
            for client, receiver in ((driver, r1), (watcher, r2)):
                receiver.cancel()
                await client.close()
            return driver, watcher

        driver, watcher = run(scenario())
        assert watcher.notified("You are watching")
        assert driver.notified("Value refused") and driver.notified("This is a replay")
    finally:
        server.stop()
