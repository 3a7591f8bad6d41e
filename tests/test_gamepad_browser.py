"""A simulated gamepad on the real server, watched in a real browser (issue 12, item 5).

The gamepad is a FIFO given as ``--input-device`` (DemoConfig.input_devices), into which the test
writes the kernel's ``struct input_event`` bytes: what /dev/input/event* would deliver. The gaze speed
is read from the loop's reports (its cycle count is the clock); the readout and the Stop from the page.
Same browser, server options and waits as tests/test_browser.py.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from test_browser import ARTIFACTS, CHANGE_MS, CHANGE_S, FIRST_CONTENT_MS, PAGE_TEST_WATCHDOG_S, gaze, open_page
from test_browser_console import WATCHDOG_STOPS, protective_stop, wait_home, wait_idle

from app.input import evdev
from app.server import DemoConfig, DemoServer
from hisar import commands as cmd
from hisar.modes import Mode
from hisar.transforms import pose_displacement
from tests.waiting import until

pytestmark = pytest.mark.browser

FULL = evdev.DEFAULT_ABS[1]  # a FIFO cannot be asked its range: the documented default stands
DEVICE_NAME = "sim-gamepad"
RAMP_S = 0.5  # the jog's ramp (0.15 s) and a hold or two of the source's, before measuring
WINDOW_S = 1.5


def stick(x: float, y: float = 0.0) -> bytes:
    return evdev.encode(
        [(evdev.EV_ABS, evdev.ABS_X, round(x * FULL)), (evdev.EV_ABS, evdev.ABS_Y, round(y * FULL)), (0, 0, 0)]
    )


def button(down: bool) -> bytes:
    return evdev.encode([(evdev.EV_KEY, evdev.BTN_SOUTH, int(down)), (evdev.EV_SYN, evdev.SYN_REPORT, 0)])


class SimulatedPad:
    """The writing end of the FIFO (opened read-write: it does not wait for the server's open)."""

    def __init__(self, path: Path) -> None:
        os.mkfifo(path)
        self.path = path
        self.fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)

    def write(self, data: bytes) -> None:
        os.write(self.fd, data)

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture(scope="module")
def pad(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimulatedPad]:
    pad = SimulatedPad(tmp_path_factory.mktemp("input") / DEVICE_NAME)
    yield pad
    pad.close()


@pytest.fixture(scope="module")
def demo(pad: SimulatedPad) -> Iterator[DemoServer]:
    config = DemoConfig(port=0, watchdog_stop_s=PAGE_TEST_WATCHDOG_S, input_devices=(str(pad.path),))
    server = DemoServer(config)
    server.start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def page(browser, demo: DemoServer):  # type: ignore[no-untyped-def]
    page = open_page(browser, demo, status="· motion")
    page.get_by_text("You drive.").first.wait_for(timeout=CHANGE_MS)
    wait_idle(demo)
    yield page
    page.close()


def readout(page):  # type: ignore[no-untyped-def]
    """The device folder in the page (the innermost panel with its title and its text)."""
    papers = page.locator(".mantine-Paper-root").filter(has_text="Gamepad / 3D mouse")
    return papers.filter(has_text="any button is").last


def wait_readout(page, *texts: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + CHANGE_S
    while not all(t in (shown := readout(page).inner_text()) for t in texts):
        assert time.monotonic() < deadline, f"the readout never showed {texts}: {shown!r}"
        time.sleep(0.1)


def measured_speed(demo: DemoServer, page, pad: SimulatedPad, deflection: float) -> float:  # type: ignore[no-untyped-def]
    """Gaze speed (m/s) along the image's x with the stick held at ``deflection`` (negative: left),
    from the loop's reports; signed, so that a motion the wrong way fails.

    A watchdog protective stop during the window (this loaded machine) is resumed and the window taken
    again, after the stick has come back to centre as the source requires."""

    def jogging_for(seconds: float, since: int) -> Callable[[], bool]:  # (or it stopped: checked below)
        def done() -> bool:
            report = demo.loop.latest
            return report.motion != "jog" or report.cycle >= since + seconds * demo.loop.rate_hz

        return done

    for _ in range(3):
        wait_idle(demo)
        pad.write(stick(deflection))
        # The ramp and the window in the loop's time (its cycles): a loaded machine runs it late.
        until(lambda: demo.loop.latest.motion == "jog" or protective_stop(demo), "the stick never jogged")
        started = demo.loop.latest.cycle
        until(jogging_for(RAMP_S, started), "the jog's ramp never ended")
        first = demo.loop.latest
        until(jogging_for(WINDOW_S, first.cycle), "the window never ended")
        last = demo.loop.latest
        pad.write(stick(0.0))
        if first.motion == last.motion == "jog" and not last.blocked_by:
            moved = pose_displacement(gaze_after(first), gaze_after(last))[0]
            return float(moved) / ((last.cycle - first.cycle) / demo.loop.rate_hz)
        assert protective_stop(demo), f"the stick did not jog freely: {first.motion}, {last.motion} ({last.stopped})"
        time.sleep(0.3)
    raise AssertionError("three protective stops in a row")


def gaze_after(report) -> np.ndarray:  # type: ignore[no-untyped-def]
    return report.cycle_report.kinematics_after.poses["g"]


def test_the_stick_moves_the_gaze_in_proportion_and_the_page_shows_the_device(page, demo, pad) -> None:  # type: ignore[no-untyped-def]
    page.get_by_role("button", name="Pan", exact=True).click()
    deadline = time.monotonic() + CHANGE_S
    while demo.mode is not Mode.TRANSLATE_GAZE or Mode(demo.loop.settings()["mode"]) is not Mode.TRANSLATE_GAZE:
        assert time.monotonic() < deadline, "Pan never reached the loop"
        time.sleep(0.02)
    wait_readout(page, "gamepad", DEVICE_NAME, "open", "Acts for you")
    pad.write(stick(0.5, -0.25))  # the readout, live: half right, a quarter up (evdev's y grows down)
    wait_readout(page, "+0.50", "-0.25", "translate-gaze at 56 %")
    pad.write(stick(0.0))
    wait_readout(page, "Now: centred")
    home(demo, page)
    half = measured_speed(demo, page, pad, 0.5)  # right, then back left: the arm stays near home
    full = -measured_speed(demo, page, pad, -1.0)
    jog = Mode.TRANSLATE_GAZE.spec.max_speed * demo.loop.settings()["speed_fraction"]
    print(
        f"\ngamepad in the browser: half {half * 1e3:.2f} mm/s, full {full * 1e3:.2f} mm/s "
        f"(jog speed {jog * 1e3:.1f} mm/s), ratio {full / half:.3f}; watchdog stops {len(WATCHDOG_STOPS)}"
    )
    assert full / half == pytest.approx(2.0, rel=0.1)
    assert full == pytest.approx(jog, rel=0.1)
    home(demo, page)


def home(demo: DemoServer, page) -> None:  # type: ignore[no-untyped-def]
    demo.seam.submit(demo.ownership.driver, cmd.Home())
    wait_home(demo)


def test_its_button_latches_a_stop_that_the_page_shows(page, demo, pad) -> None:  # type: ignore[no-untyped-def]
    for _attempt in range(3):
        wait_idle(demo)
        pad.write(stick(1.0))
        time.sleep(RAMP_S)
        pad.write(button(True) + button(False))
        deadline = time.monotonic() + CHANGE_S
        while demo.loop.latest.motion != "stopped":
            assert time.monotonic() < deadline, "the button did not stop the arm"
            time.sleep(0.01)
        if not protective_stop(demo):
            break
        # A watchdog's protective stop (a loaded machine) came first and keeps its reason: again.
        WATCHDOG_STOPS.append(demo.loop.latest.stopped)
        pad.write(stick(0.0))
        wait_idle(demo)  # (resumes it)
    assert "Stop pressed on the gamepad" in demo.loop.latest.stopped
    page.get_by_text("Stopped (Stop pressed on the gamepad").first.wait_for(timeout=CHANGE_MS)
    wait_readout(page, "stopped: Resume, then centre the axes", "+1.00")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)  # the readout, the stick held full right, stopped
    readout(page).scroll_into_view_if_needed()
    page.screenshot(path=str(ARTIFACTS / "gamepad-readout.png"), timeout=2 * FIRST_CONTENT_MS)
    held = gaze(demo)
    time.sleep(0.5)  # latched: the stick still deflected moves nothing
    np.testing.assert_array_equal(gaze(demo), held)
    page.get_by_role("button", name="Resume", exact=True).click()
    deadline = time.monotonic() + CHANGE_S
    while demo.loop.latest.motion == "stopped":
        assert time.monotonic() < deadline, "Resume did not reach the loop"
        time.sleep(0.02)
    time.sleep(0.5)
    np.testing.assert_array_equal(gaze(demo), held)  # nor after Resume, until it comes back to centre
    wait_readout(page, "centre the axes to move")
    pad.write(stick(0.0))
    wait_readout(page, "Now: centred")
    home(demo, page)
