"""The real server with a real browser: Debian's chromium driven by playwright.

Each test clicks what a person would click and checks the effect where it happens: the arm's motion
in the server's loop, the text in the page. Under CI a missing browser fails the run (CI installs
it); on a developer's machine without chromium these tests are skipped.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.scene.camera_pin import CameraPin
from app.server import DemoConfig, DemoServer
from hisar import commands as cmd
from hisar.tasks import Mode
from hisar.transforms import pose_displacement
from tests.waiting import FIRST_CONTENT_S, SETTLE_S

pytestmark = pytest.mark.browser

ARTIFACTS = Path(os.environ.get("HISAR_TEST_ARTIFACTS", "out/test-artifacts"))
SURGEON = "Surgeon's view (through the scope)"

# A new page shows our panel only after viser's first camera message, which a page rendering in
# software sends after its first frame (shadow maps and shaders compiled in SwiftShader). With another
# page open on this 2-core VM, that took 3-27 s between "connected" and the panel (measured); a
# change in a page already shown, or a motion coming to rest, took over 15 s on the loaded VM. Waits end
# as soon as the text appears: the limits (tests/waiting.py) only decide when a test gives up.
FIRST_CONTENT_MS = int(FIRST_CONTENT_S * 1000)
CHANGE_S = SETTLE_S  # what a page sends the server (a click, its camera), and a motion to come to rest
CHANGE_MS = int(CHANGE_S * 1000)  # the same for a change in the page


# These tests are about the page. With two software-rendering pages on this 2-core VM (and other
# test runs beside them) the control loop has gone 110-220 ms without a cycle now and then (the
# watchdog's log), which latches the watchdog's protective stop (100 ms, the figure) and
# would fail a test for a reason it is not about. The watchdog itself is tested, at 100 ms, against
# a SIGSTOPped control process in tests/test_hardening.py; here it stops after a second.
PAGE_TEST_WATCHDOG_S = 1.0

# The tests' pages draw at full resolution, by choice: a page in software WebGL (as here) would
# otherwise reload itself at half (app/panel/resolution.py), which its own test walks.
PAGE_QUERY = "?resolution=full"


@pytest.fixture(scope="module")
def demo() -> Iterator[DemoServer]:
    server = DemoServer(DemoConfig(port=0, watchdog_stop_s=PAGE_TEST_WATCHDOG_S))
    server.start()
    yield server
    server.stop()


def open_page(browser, demo: DemoServer, status: str = "motion idle"):  # type: ignore[no-untyped-def]
    """A page on the demo, connected, its status panel live (showing ``status``), the toast closed."""
    page = browser.new_page(viewport={"width": 1400, "height": 850})
    page.goto(f"http://127.0.0.1:{demo.port}/{PAGE_QUERY}")
    page.wait_for_selector("svg.tabler-icon-cloud-check", timeout=FIRST_CONTENT_MS)  # connected
    page.get_by_text(status).first.wait_for(timeout=FIRST_CONTENT_MS)  # the status panel is live
    toast = page.locator(".mantine-Notification-closeButton")  # "software WebGL" warning
    if toast.count():
        toast.first.dispatch_event("click")
    return page


@pytest.fixture(scope="module")
def page(browser, demo: DemoServer):  # type: ignore[no-untyped-def]
    page = open_page(browser, demo)
    yield page
    page.close()


def gaze(demo: DemoServer) -> np.ndarray:
    return demo.loop.latest.cycle_report.kinematics_after.poses["g"]


WATCHDOG_STOPS: list[str] = []  # protective stops of the loop's watchdog met here (a loaded machine)


def protective_stop(demo: DemoServer) -> bool:
    latest = demo.loop.latest
    return latest.motion == "stopped" and "protective stop" in (latest.stopped or "")


def wait_idle(demo: DemoServer, timeout: float = CHANGE_S) -> None:
    """Until the arm rests. A watchdog's protective stop (the loop starved for PAGE_TEST_WATCHDOG_S by
    a loaded machine: 1003 ms in a CI run) is counted and resumed: it is not what these tests are about
    (a test whose motion it cut short sees WATCHDOG_STOPS grow and tries again)."""
    deadline = time.monotonic() + timeout
    while (latest := demo.loop.latest).motion != "idle":
        if protective_stop(demo):
            WATCHDOG_STOPS.append(latest.stopped)
            demo.seam.submit(demo.ownership.driver, cmd.Resume())  # (the page's button lags a slow page)
            time.sleep(0.3)
        assert time.monotonic() < deadline, f"the arm did not come to rest: {latest.motion} ({latest.stopped})"
        time.sleep(0.02)


def wait_page_on_scope(pin: CameraPin, reports: int) -> None:
    """Until the page has reported its camera since ``reports``, its last report on the scope, and no
    other report follows within half a second. The person clicks on what the page shows: a page in
    software WebGL applies the server's camera late, and a click before picks another point (a CI
    run's second click, after a watchdog stop, centred a point 5.7 mm from the one aimed at). A
    single report on the pin is not enough: it may be one sent before the pin's last move."""
    deadline = time.monotonic() + 2 * CHANGE_S
    settled = -1  # the count of reports when the last one was on the scope
    while not (settled == pin.reports and pin.back_on_pin):
        assert time.monotonic() < deadline, (
            f"the page reported {pin.reports - reports} cameras, the last on the scope: {pin.back_on_pin}"
        )
        settled = pin.reports if pin.reports > reports and pin.back_on_pin else -1
        time.sleep(0.5 if settled >= 0 else 0.02)


def press(page, name: str, seconds: float) -> None:  # type: ignore[no-untyped-def]
    """Hold a button down with the mouse, like a person: on_hold fires while it is down."""
    button = page.get_by_role("button", name=name, exact=True)
    button.hover()
    page.mouse.down()
    time.sleep(seconds)
    page.mouse.up()


def pressed_motion(demo: DemoServer, page, name: str, seconds: float = 0.8) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The gaze's displacement (its frame before) from a button held for ``seconds``, held again if a
    watchdog's protective stop (a loaded machine) cut the motion short."""
    for _attempt in range(3):
        wait_idle(demo)
        before, stops = gaze(demo), len(WATCHDOG_STOPS)
        press(page, name, seconds)
        wait_idle(demo)
        if len(WATCHDOG_STOPS) == stops:
            break
    return pose_displacement(before, gaze(demo))


# One jog button per mode and the DOF it must move, with the sign (gaze frame, before the jog).
JOGS = [
    ("Pan", Mode.TRANSLATE_GAZE, "→ Right", 0, +1),
    ("Zoom", Mode.ZOOM_GAZE, "Zoom in", 2, -1),  # the gaze frame's z points back at the camera
    ("Rotate", Mode.ROTATE_VIEW, "↺ Rotate left", 5, +1),
    ("Pivot", Mode.PIVOT_GAZE, "Pivot →", 4, +1),
]


@pytest.mark.parametrize(("label", "mode", "button", "dof", "sign"), JOGS, ids=[j[0] for j in JOGS])
def test_mode_and_jog_move_the_arm_and_update_the_status(page, demo, label, mode, button, dof, sign) -> None:  # type: ignore[no-untyped-def]
    page.get_by_role("button", name=label, exact=True).click()
    deadline = time.monotonic() + CHANGE_S
    while Mode(demo.loop.settings()["mode"]) is not mode:
        assert time.monotonic() < deadline, f"mode {label} never reached the loop"
        time.sleep(0.02)
    page.get_by_text(f"Mode {label}").first.wait_for(timeout=CHANGE_MS)  # the page's status changed
    moved = pressed_motion(demo, page, button)
    threshold = 0.002 if dof < 3 else np.deg2rad(0.5)
    assert sign * moved[dof] > threshold, f"{button} moved the gaze by {moved}"


def test_surgeons_view_follows_the_scope_and_restores_the_camera(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    session = next(iter(demo.clients.values()))
    client = session.client
    overview = np.array(client.camera.position)
    page.get_by_role("checkbox", name=SURGEON).check()
    deadline = time.monotonic() + CHANGE_S
    c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    while np.linalg.norm(np.array(client.camera.position) - c[:3, 3]) > 1e-3:
        assert time.monotonic() < deadline, "the browser's camera never reached the laparoscope"
        time.sleep(0.05)
        c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    assert session.surgeon_view
    np.testing.assert_allclose(client.camera.fov, demo.loop.geometry.angle_of_view, rtol=1e-6)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    time.sleep(1.0)
    page.screenshot(path=str(ARTIFACTS / "surgeons-view.png"))
    page.get_by_role("checkbox", name=SURGEON).uncheck()
    deadline = time.monotonic() + CHANGE_S
    while np.linalg.norm(np.array(client.camera.position) - overview) > 1e-3:
        assert time.monotonic() < deadline, "the overview camera was not restored"
        time.sleep(0.05)
    assert not session.surgeon_view


def test_the_page_renders_the_scene(page) -> None:  # type: ignore[no-untyped-def]
    from PIL import Image

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    time.sleep(1.5)
    path = ARTIFACTS / "overview.png"
    page.screenshot(path=str(path))
    image = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    scene = image[:, : int(image.shape[1] * 0.65)]  # left of the control panel
    assert scene.std() > 20, "the 3D view looks blank"
    assert len(np.unique(scene.reshape(-1, 3) // 16, axis=0)) > 50, "the 3D view has almost no colours"


def test_a_session_recorded_in_the_browser_replays_identically(page, demo: DemoServer, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from hisar.replay import replay_headless
    from hisar.session import read_session

    demo.recording_panel.record_dir = tmp_path
    page.get_by_text("Session").first.click()  # the folder starts collapsed
    page.get_by_role("button", name="Record", exact=True).click()
    deadline = time.monotonic() + CHANGE_S
    while demo.loop.recording is None:
        assert time.monotonic() < deadline, "Record did not start a recording"
        time.sleep(0.05)
    page.get_by_role("button", name="Pan", exact=True).click()
    press(page, "↑ Up", 0.8)
    wait_idle(demo)
    time.sleep(1.2)  # at least one checkpoint after the motion
    page.get_by_role("button", name="Stop recording", exact=True).click()
    deadline = time.monotonic() + CHANGE_S
    while demo.loop.recording is not None:
        assert time.monotonic() < deadline, "Stop recording did not close the file"
        time.sleep(0.05)
    (path,) = tmp_path.glob("session-*.jsonl")
    session = read_session(path)
    assert session.end_cycle is not None and any(type(c).__name__ == "Jog" for _, c in session.commands)
    result = replay_headless(session)
    assert result.identical and result.checkpoints_compared >= 2, result.mismatches


def test_one_browser_drives_the_others_watch_and_may_take_control(browser, page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    """Runs last: a second browser joins, is refused, takes control, resumes, drives, hands back."""
    page.get_by_text("You drive.").first.wait_for(timeout=CHANGE_MS)
    other = browser.new_context(viewport={"width": 1400, "height": 850}).new_page()
    try:
        other.goto(f"http://127.0.0.1:{demo.port}/{PAGE_QUERY}")
        other.wait_for_selector("svg.tabler-icon-cloud-check", timeout=FIRST_CONTENT_MS)
        other.get_by_text("drives.").first.wait_for(timeout=FIRST_CONTENT_MS)
        assert other.get_by_text("Watching:").count() >= 1
        page.get_by_role("button", name="Pan", exact=True).click()
        wait_idle(demo)
        before = gaze(demo)
        right = other.get_by_role("button", name="→ Right", exact=True)
        right.wait_for(timeout=FIRST_CONTENT_MS)
        assert right.is_disabled()  # read-only controls
        other.get_by_role("button", name="Take control", exact=True).click()
        other.get_by_text("You drive.").first.wait_for(timeout=CHANGE_MS)
        page.get_by_text("Watching:").first.wait_for(timeout=CHANGE_MS)
        deadline = time.monotonic() + CHANGE_S
        while demo.loop.latest.motion != "stopped":  # a handover stops the robot
            assert time.monotonic() < deadline, "taking control did not stop the robot"
            time.sleep(0.02)
        np.testing.assert_allclose(gaze(demo), before, atol=1e-9)
        other.get_by_role("button", name="Resume", exact=True).click()
        assert pressed_motion(demo, other, "→ Right")[0] > 0.002  # the new driver drives
    finally:
        other.context.close()
    deadline = time.monotonic() + CHANGE_S
    # The driver's disconnect stops the robot (or a watchdog's protective stop had, and keeps its reason).
    while "left" not in (demo.loop.latest.stopped or "") and not protective_stop(demo):
        assert time.monotonic() < deadline, f"no stop when the driver left: {demo.loop.latest.stopped}"
        time.sleep(0.05)
    page.get_by_text("Nobody drives.").first.wait_for(timeout=CHANGE_MS)
    page.get_by_role("button", name="Take control", exact=True).click()
    page.get_by_text("You drive.").first.wait_for(timeout=CHANGE_MS)
