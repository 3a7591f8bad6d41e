"""A new input device is one class and one registry line (app/input/devices.py): nothing else changes.

The device here is a small real one: a command of the page's palette that nudges the gaze one
click step to the right, a held control's click (app/input/held.py). Registered by one line, it is
made for each browser that connects, and its nudge reaches the loop through the seam: the driver's
moves the arm, a watcher's is refused like any other control of a watcher.
"""

from __future__ import annotations

import asyncio

import pytest
import viser
from test_hardening import connected, demo, eventually

from app.input.device import BrowserDevice, BrowserInputs
from app.input.devices import BROWSER_DEVICES
from app.input.held import HeldControl
from app.server import DemoServer
from bench.wsclient import run
from hisar import commands as cmd
from hisar.hold import KEY_CLICK_REPEATS
from hisar.modes import Mode
from hisar.transforms import pose_displacement

pytestmark = pytest.mark.slow
__all__ = ["demo"]  # the fixture of tests/test_hardening.py: a server of our own

RIGHT = Mode.TRANSLATE_GAZE.spec.jog["right"]


class NudgeRight(BrowserDevice, HeldControl):
    """ "Nudge right" in the command palette: one click step of Pan to the right."""

    click_repeats = KEY_CLICK_REPEATS  # a click: the step and its release at once

    def __init__(self, given: BrowserInputs) -> None:
        BrowserDevice.__init__(self, given)
        HeldControl.__init__(self, given.submit)
        given.client.gui.add_command("Nudge right").on_trigger(self._nudged)

    def hold_command(self) -> cmd.Command:
        return cmd.Jog(RIGHT, "hold")

    def release_command(self) -> cmd.Command:
        return cmd.Jog(RIGHT, "release")

    async def _nudged(self, _: viser.CommandEvent) -> None:
        self.hold()
        self.release()


def gaze(demo: DemoServer):  # type: ignore[no-untyped-def]
    return demo.loop.latest.cycle_report.kinematics_after.poses["g"]


def idle(demo: DemoServer) -> bool:
    return demo.loop.latest is not None and demo.loop.latest.motion == "idle"


def test_a_device_registered_by_one_line_is_made_for_each_browser_and_drives(
    demo: DemoServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(BROWSER_DEVICES, "nudge", NudgeRight)  # the one line
    step = Mode.TRANSLATE_GAZE.spec.click_step

    async def scenario() -> tuple[float, float]:
        driver, driver_rx = await connected(demo, "driver")
        watcher, watcher_rx = await connected(demo, "watcher")
        await eventually(lambda: len(demo.clients) == 2 and demo.ownership.driver is not None, 10.0)
        assert all(isinstance(c.devices["nudge"], NudgeRight) for c in demo.clients.values())
        await eventually(lambda: idle(demo), 5.0)
        before = gaze(demo)
        await watcher.key("Nudge right")  # a watcher's command: the gate drops it
        await asyncio.sleep(0.5)
        watched = float(pose_displacement(before, gaze(demo))[0])
        await driver.key("Nudge right")
        await eventually(lambda: demo.loop.latest.motion == "jog", 5.0)
        await eventually(lambda: idle(demo), 5.0)
        nudged = float(pose_displacement(before, gaze(demo))[0])
        for client, receiver in ((driver, driver_rx), (watcher, watcher_rx)):
            receiver.cancel()
            await client.close()
        return watched, nudged

    watched, nudged = run(scenario())
    assert watched == 0.0
    assert 0.9 * step < nudged < 2.5 * step  # one click step, as a key's tap
