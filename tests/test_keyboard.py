"""The keyboard over the raw protocol: the messages a browser sends for a tap, a held key, its release,
Space from a watcher, and a mouse hold really lost (app/input/keyboard.py; issue 12, items 3 and 4).
"""

from __future__ import annotations

import asyncio
import time

import pytest
from test_hardening import connected, demo, eventually

from app.server import DemoServer
from bench.wsclient import run
from hisar.hold import KEY_REPEAT_DELAY_S, KEY_UP_S
from hisar.modes import Mode
from hisar.teleop import HOLD_LOST
from hisar.transforms import pose_displacement

pytestmark = pytest.mark.slow
__all__ = ["demo"]  # the fixture of tests/test_hardening.py: a server of our own

REPEAT_S = 1 / 30  # a system's key auto-repeat


def gaze(demo: DemoServer):  # type: ignore[no-untyped-def]
    return demo.loop.latest.cycle_report.kinematics_after.poses["g"]


def idle(demo: DemoServer) -> bool:
    return demo.loop.latest is not None and demo.loop.latest.motion == "idle"


def test_a_key_tap_steps_a_held_key_moves_and_its_release_stops_without_a_warning(demo: DemoServer) -> None:
    step = Mode.TRANSLATE_GAZE.spec.click_step

    async def scenario() -> dict[str, float]:
        client, receiver = await connected(demo, "keys")
        await eventually(lambda: demo.ownership.driver is not None, 5.0)
        await client.key("Mode: zoom-gaze")  # the key 2
        await eventually(lambda: Mode(demo.loop.settings()["mode"]) is Mode.ZOOM_GAZE, 5.0)
        await eventually(lambda: idle(demo), 5.0)
        before = gaze(demo)
        await client.key("Jog: →")  # a tap: one keydown, no repeat
        await eventually(lambda: Mode(demo.loop.settings()["mode"]) is Mode.TRANSLATE_GAZE, 5.0)  # arrows pan
        await asyncio.sleep(KEY_REPEAT_DELAY_S + 0.1)
        await eventually(lambda: idle(demo), 5.0)
        tap = float(pose_displacement(before, gaze(demo))[0])
        before = gaze(demo)
        await client.key("Jog: →")
        await asyncio.sleep(0.3)  # the system's repeat delay
        for _ in range(30):  # 1 s of auto-repeat
            await client.key("Jog: →")
            await asyncio.sleep(REPEAT_S)
        moving = demo.loop.latest.motion
        up = time.perf_counter()
        await eventually(lambda: idle(demo), 5.0)
        stopped_after = time.perf_counter() - up
        held = float(pose_displacement(before, gaze(demo))[0])
        await asyncio.sleep(1.0)  # a dead-man warning would have come by now
        receiver.cancel()
        await client.close()
        assert moving == "jog"
        assert not client.notified("Motion stopped"), client.notifications
        assert not client.notified("Motion refused"), client.notifications
        return {"tap": tap, "held": held, "stopped_after": stopped_after}

    result = run(scenario())
    print(
        f"\nkeyboard: tap {result['tap'] * 1e3:.2f} mm, 1.3 s hold {result['held'] * 1e3:.1f} mm, "
        f"idle {result['stopped_after']:.2f} s after the last repeat"
    )
    assert 0.9 * step < result["tap"] < 2.5 * step
    assert result["held"] > 10 * step
    # The key is up KEY_UP_S after its last repeat, then the jog ramps down (0.15 s): inside a second.
    assert KEY_UP_S < result["stopped_after"] < 1.0


def test_space_stops_from_any_browser_and_latches(demo: DemoServer) -> None:
    async def scenario() -> None:
        driver, driver_rx = await connected(demo, "driver")
        watcher, watcher_rx = await connected(demo, "watcher")
        await eventually(lambda: len(demo.clients) == 2 and demo.ownership.driver is not None, 10.0)
        assert demo.ownership.driver != max(demo.clients)  # the second browser watches
        await eventually(lambda: idle(demo), 5.0)
        await watcher.key("Jog: →")  # a watcher's jog key is dropped
        await asyncio.sleep(0.3)
        assert demo.loop.latest.motion == "idle"
        await watcher.key("Stop the arm")  # Space: from anyone, as the Stop button
        await eventually(lambda: demo.loop.latest.motion == "stopped", 2.0)
        await driver.key("Jog: →")
        await asyncio.sleep(0.3)
        assert demo.loop.latest.motion == "stopped"  # latched: a key does not move until Resume
        for client, receiver in ((driver, driver_rx), (watcher, watcher_rx)):
            receiver.cancel()
            await client.close()

    run(scenario())
    assert "Space" in (demo.loop.latest.stopped or "")


def test_a_lost_mouse_hold_warns_in_plain_words(demo: DemoServer) -> None:
    async def scenario() -> tuple[float, list[tuple[str, str]]]:
        client, receiver = await connected(demo, "holder")
        await eventually(lambda: demo.ownership.driver is not None and idle(demo), 5.0)
        before = gaze(demo)
        for _ in range(4):  # held 0.3 s (a lone hold is a click: a step, nothing to lose)
            await client.hold("→ Right")
            await asyncio.sleep(0.1)
        # and then nothing: the tab froze, the network went
        await eventually(lambda: client.notified("Motion stopped"), 5.0)
        receiver.cancel()
        await client.close()
        return float(pose_displacement(before, gaze(demo))[0]), client.notifications

    moved, notifications = run(scenario())
    assert moved > 0  # it jogged, then the dead-man stopped it
    assert ("Motion stopped", HOLD_LOST) in notifications
