"""The surgeon's console in a real browser: the surgeon's view stays on the scope, jogs warn nothing,
the keyboard drives (issue 12, items 2-4).

Same server, browser and waits as tests/test_browser.py (its fixtures and helpers are shared).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from test_browser import (
    ARTIFACTS,
    CHANGE_MS,
    CHANGE_S,
    SURGEON,
    WATCHDOG_STOPS,
    demo,
    gaze,
    open_page,
    press,
    protective_stop,
    wait_idle,
)

from app.scene.camera_pin import ANGLE_TOLERANCE_RAD, POSITION_TOLERANCE_M, CameraPin, rotation_angle
from app.server import DemoServer
from hisar.modes import Mode
from hisar.transforms import pose_displacement, quat_wxyz

pytestmark = pytest.mark.browser
__all__ = ["demo"]  # the module's server, as in test_browser.py

KEY_PERIOD_S = 1 / 30  # a system's key auto-repeat


@pytest.fixture(scope="module")
def page(browser, demo: DemoServer):  # type: ignore[no-untyped-def]
    """test_browser.py's page, but a watchdog's protective stop at start (a loaded machine) is resumed."""
    page = open_page(browser, demo, status="· motion")
    wait_idle(demo)
    yield page
    page.close()


def scope_camera(demo: DemoServer) -> tuple[np.ndarray, np.ndarray]:
    c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    return c[:3, 3], quat_wxyz(c[:3, :3])


def camera_error(client, position: np.ndarray, wxyz: np.ndarray) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """How far the camera the page reports is from a pose: (m, rad)."""
    return float(np.linalg.norm(np.array(client.camera.position) - position)), rotation_angle(
        np.array(client.camera.wxyz), wxyz
    )


def wait_camera_on(client, pose, timeout: float = CHANGE_S) -> float:  # type: ignore[no-untyped-def]
    """Seconds until the server's copy of the camera is on ``pose`` (a callable giving the pose now)."""
    start = time.monotonic()
    while True:
        distance, angle = camera_error(client, *pose())
        if distance <= POSITION_TOLERANCE_M and angle <= ANGLE_TOLERANCE_RAD:
            return time.monotonic() - start
        assert time.monotonic() - start < timeout, f"camera {distance * 1e3:.2f} mm, {np.rad2deg(angle):.2f}° off"
        time.sleep(0.01)


def wait_page_back_on_pin(pin: CameraPin, undone: int, timeout: float = 2 * CHANGE_S) -> float:
    """Seconds until the page has moved its camera off the pin and then reported it back on it.

    The server's copy of a camera is what the server last set; only a report from the page says
    where the page's camera is. A page in software WebGL sends its reports seconds apart under load.
    """
    start = time.monotonic()
    while not (pin.undone > undone and pin.back_on_pin):
        assert time.monotonic() - start < timeout, (
            f"undone {pin.undone - undone}, last report on the pin {pin.back_on_pin}"
        )
        time.sleep(0.01)
    return time.monotonic() - start


def page_frame_rate(page) -> float:  # type: ignore[no-untyped-def]
    """Frames per second the page renders (requestAnimationFrame over one second)."""
    return float(
        page.evaluate(
            """() => new Promise((done) => { let n = 0; const t0 = performance.now();
               const tick = () => { n++; if (performance.now() - t0 < 1000) requestAnimationFrame(tick);
               else done(n * 1000 / (performance.now() - t0)); }; requestAnimationFrame(tick); })"""
        )
    )


def wait_home(demo: DemoServer, timeout: float = 3 * CHANGE_S) -> None:
    """Until the arm rests at home, Home pressed: a slow page sends it late (the arm rests before it
    comes), and Home from far takes seconds of the loop's time, longer with the loop run late."""
    home_q = demo.loop.settings()["home_q"]
    deadline = time.monotonic() + timeout
    while True:
        wait_idle(demo, timeout)
        if np.allclose(demo.loop.latest.cycle_report.q, home_q, rtol=0, atol=2e-4):
            return
        assert time.monotonic() < deadline, f"the arm did not come to rest at home ({demo.loop.latest.stopped})"
        time.sleep(0.05)


def wait_still(demo: DemoServer, before: np.ndarray, timeout: float = CHANGE_S) -> None:
    """Until the arm has left ``before`` (a slow page sends its click late) and rests, or a stop holds it."""
    deadline = time.monotonic() + timeout
    while np.array_equal(gaze(demo), before) and demo.loop.latest.motion != "stopped":
        assert time.monotonic() < deadline, "the arm never moved"
        time.sleep(0.02)
    while demo.loop.latest.motion not in ("idle", "stopped"):
        assert time.monotonic() < deadline, f"the arm did not come to rest: {demo.loop.latest.motion}"
        time.sleep(0.02)


def warnings(page) -> list[str]:  # type: ignore[no-untyped-def]
    """The page's notifications, but the watchdog's (and what a jog met during its stop)."""
    texts = page.locator(".mantine-Notification-root").all_inner_texts()
    return [t for t in texts if "Control loop not running" not in t and "protective stop" not in t]


def close_notifications(page) -> None:  # type: ignore[no-untyped-def]
    for button in page.locator(".mantine-Notification-closeButton").all():
        button.dispatch_event("click")


def choose_mode(page, demo: DemoServer, label: str, mode: Mode) -> None:  # type: ignore[no-untyped-def]
    page.get_by_role("button", name=label, exact=True).click()
    deadline = time.monotonic() + CHANGE_S
    while Mode(demo.loop.settings()["mode"]) is not mode:
        assert time.monotonic() < deadline, f"mode {label} never reached the loop"
        time.sleep(0.02)
    wait_idle(demo)


def test_surgeons_view_stays_on_the_scope_through_a_drag_and_a_wheel(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    controls = next(iter(demo.clients.values()))
    client, pin = controls.client, controls.camera_pin
    overview = np.array(client.camera.position), np.array(client.camera.wxyz)
    page.get_by_role("checkbox", name=SURGEON).check()
    wait_camera_on(client, lambda: scope_camera(demo))
    wait_idle(demo)
    box = page.locator("canvas").first.bounding_box()
    x, y = box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5
    undone = pin.undone
    page.mouse.move(x, y)
    page.mouse.down()
    for i in range(1, 16):  # a slow orbit drag, as a hand would
        page.mouse.move(x + 12 * i, y + 5 * i)
        time.sleep(0.03)
    page.mouse.up()
    after_drag = wait_page_back_on_pin(pin, undone)
    undone = pin.undone
    page.mouse.move(x, y)
    for _ in range(5):
        page.mouse.wheel(0, -400)  # dolly in
        time.sleep(0.05)
    after_wheel = wait_page_back_on_pin(pin, undone)
    reports = pin.reports
    time.sleep(2.0)  # at rest: still on the scope
    assert pin.back_on_pin
    distance, angle = camera_error(client, *scope_camera(demo))
    assert distance <= POSITION_TOLERANCE_M and angle <= ANGLE_TOLERANCE_RAD
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "surgeons-view-after-drag.png"))
    times = np.array(pin.undo_times)
    print(
        f"\ncamera moves undone {pin.undone} ({pin.reports} reports, {pin.reports - reports} at rest); "
        f"page back on the scope {after_drag:.2f} s after the drag, {after_wheel:.2f} s after the wheel; "
        f"page report off the pin to page report back on it: median {np.median(times) * 1e3:.0f} ms, "
        f"max {times.max() * 1e3:.0f} ms; the page renders {page_frame_rate(page):.1f} frames/s"
    )
    page.get_by_role("checkbox", name=SURGEON).uncheck()
    wait_camera_on(client, lambda: overview)  # leaving restores the overview camera


MODES = [
    ("Pan", Mode.TRANSLATE_GAZE),
    ("Zoom", Mode.ZOOM_GAZE),
    ("Rotate", Mode.ROTATE_VIEW),
    ("Pivot", Mode.PIVOT_GAZE),
]


# A page rendering in software sends a click's release late (viser's 50 ms GUI throttle, then its own
# frames): a click is still one step, because only a hold repeat moves on (app/input/buttons.py;
# before, a late Rotate release moved 0.110-0.123 rad, over 3 click steps, in fresh-clone runs). A
# click ramps up until it has gone a click step and down as fast: under two steps.
@pytest.mark.parametrize(("label", "mode"), MODES, ids=[m[0] for m in MODES])
def test_every_jog_click_steps_and_every_hold_moves_without_a_warning(page, demo: DemoServer, label, mode) -> None:  # type: ignore[no-untyped-def]
    from app.panel.labels import JOG_BUTTONS

    choose_mode(page, demo, label, mode)
    close_notifications(page)
    spec = mode.spec
    part = slice(0, 3) if spec.linear else slice(3, 6)
    for name, _ in JOG_BUTTONS[mode]:
        for _attempt in range(3):  # again if a watchdog's stop cut the motion short
            wait_idle(demo)
            before = gaze(demo)
            page.get_by_role("button", name=name, exact=True).click()
            wait_still(demo, before)
            step = float(np.linalg.norm(pose_displacement(before, gaze(demo))[part]))
            before = gaze(demo)
            press(page, name, 0.8)
            wait_still(demo, before)
            held = float(np.linalg.norm(pose_displacement(before, gaze(demo))[part]))
            if not protective_stop(demo):
                break
        print(f"\n{name}: click {step:.4g}, hold 0.8 s {held:.4g} ({'m' if spec.linear else 'rad'})")
        assert 0 < step < 2 * spec.click_step, f"{name}: a click moved {step} ({demo.loop.latest.stopped})"
        # (further than a click: pivot is partly blocked by the port, so only just, in some directions)
        assert held > step, f"{name}: a 0.8 s hold moved {held}, a click {step} ({demo.loop.latest.stopped})"
    time.sleep(0.5)  # a refusal reaches the page at the status rate (8 Hz)
    assert warnings(page) == [], "a jog warned"
    assert demo.status.refusal.content == "" or "protective stop" in demo.status.refusal.content
    print(f"watchdog stops met so far: {len(WATCHDOG_STOPS)}")


def hold_key(page, key: str, seconds: float) -> None:  # type: ignore[no-untyped-def]
    """Hold a key as a keyboard does: a keydown, then auto-repeats until it goes up."""
    page.keyboard.down(key)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(KEY_PERIOD_S)
        page.keyboard.down(key)  # (playwright marks it a repeat)
    page.keyboard.up(key)


KEYS = [
    ("ArrowRight", Mode.TRANSLATE_GAZE, 0, +1),
    ("PageUp", Mode.ZOOM_GAZE, 2, -1),  # zoom in: the gaze frame's z points back at the camera
    ("q", Mode.ROTATE_VIEW, 5, +1),
    ("Shift+ArrowRight", Mode.PIVOT_GAZE, 4, +1),
]


def test_the_keys_drive_and_space_latches_a_stop(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    controls = next(iter(demo.clients.values()))
    client = controls.client
    page.evaluate("document.activeElement && document.activeElement.blur()")  # keys to the page, not a field
    close_notifications(page)
    page.keyboard.press("2")
    deadline = time.monotonic() + CHANGE_S
    while Mode(demo.loop.settings()["mode"]) is not Mode.ZOOM_GAZE:
        assert time.monotonic() < deadline, "the key 2 did not choose the second mode"
        time.sleep(0.02)
    for key, mode, dof, sign in KEYS:
        for _attempt in range(3):  # again if a watchdog's stop cut the motion short
            wait_idle(demo)
            camera = np.array(client.camera.position), np.array(client.camera.wxyz)
            before = gaze(demo)
            modifier, _, name = key.rpartition("+")
            if modifier:
                page.keyboard.down(modifier)
            hold_key(page, name, 0.8)
            if modifier:
                page.keyboard.up(modifier)
            wait_still(demo, before)
            if not protective_stop(demo):
                break
        assert Mode(demo.loop.settings()["mode"]) is mode, f"{key} did not choose {mode}"
        moved = pose_displacement(before, gaze(demo))
        threshold = 0.002 if dof < 3 else np.deg2rad(0.5)
        assert sign * moved[dof] > threshold, f"{key} moved the gaze by {moved} ({demo.loop.latest.stopped})"
        deadline = time.monotonic() + CHANGE_S
        while controls.camera_pin.pinned:  # held until the page reports it back (or 5 s after the key)
            assert time.monotonic() < deadline, "the camera stayed pinned after the key went up"
            time.sleep(0.02)
        time.sleep(1.0)  # unpinned now: a late report of the page would move the server's copy
        distance, angle = camera_error(client, *camera)  # the page's last report: viser's key moves undone
        assert distance <= POSITION_TOLERANCE_M and angle <= ANGLE_TOLERANCE_RAD, (key, distance, angle)
    time.sleep(0.5)
    assert warnings(page) == [], "a key's release warned"
    page.keyboard.press("Space")
    deadline = time.monotonic() + CHANGE_S
    while demo.loop.latest.motion != "stopped":
        assert time.monotonic() < deadline, "Space did not stop"
        time.sleep(0.02)
    page.get_by_text("Stopped").first.wait_for(timeout=CHANGE_MS)  # the status panel shows the latch
    before = gaze(demo)
    hold_key(page, "ArrowLeft", 0.5)  # latched: no motion until Resume
    time.sleep(0.3)
    np.testing.assert_allclose(gaze(demo), before, atol=1e-12)
    page.get_by_role("button", name="Resume", exact=True).click()
    wait_idle(demo)
    close_notifications(page)
    page.keyboard.press("h")  # Home
    wait_home(demo)


MONITOR_PICTURE_JS = "() => document.querySelector('img[ismap]')?.getAttribute('src') ?? ''"
TITLE = "HISAR"  # the control panel's title (the server's label): a click on it folds the panel away


def monitor_picture(page) -> str:  # type: ignore[no-untyped-def]
    """The picture the page's scope monitor shows now (its JPEG, as the page has it)."""
    return str(page.evaluate(MONITOR_PICTURE_JS))


def wait_new_picture(page, before: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + CHANGE_S
    while monitor_picture(page) == before:
        assert time.monotonic() < deadline, "the scope monitor's picture did not change"
        time.sleep(0.05)


def drive_and_see(page, demo: DemoServer, key: str, dof: int, sign: float) -> None:  # type: ignore[no-untyped-def]
    """Hold ``key``: the gaze moves that way, and the page's scope monitor shows a new picture."""
    for _attempt in range(3):  # again if a watchdog's stop cut the motion short
        wait_idle(demo)
        before, picture = gaze(demo), monitor_picture(page)
        hold_key(page, key, 0.8)
        wait_still(demo, before)
        if not protective_stop(demo):
            break
    moved = pose_displacement(before, gaze(demo))
    assert sign * moved[dof] > 0.002, f"{key} moved the gaze by {moved} ({demo.loop.latest.stopped})"
    wait_new_picture(page, picture)


def test_the_keys_drive_with_the_panel_folded_away_and_space_still_stops(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    """A click on the panel's title folds it away (and viser puts the focus on its Expand button); a
    click on the scope monitor's tab puts it on the tab, a click on a checkbox on the checkbox. The
    keys still drive, and Space still stops (app/input/page_keys.py)."""
    choose_mode(page, demo, "Pan", Mode.TRANSLATE_GAZE)
    close_notifications(page)
    page.get_by_text(TITLE, exact=True).first.click()
    page.get_by_label("Expand panel").first.wait_for(timeout=CHANGE_MS)  # folded to its title bar
    assert page.get_by_role("button", name="Home", exact=True).count() == 0  # the controls are gone from view
    drive_and_see(page, demo, "ArrowRight", 0, +1)
    page.keyboard.press("Space")
    deadline = time.monotonic() + CHANGE_S
    while demo.loop.latest.motion != "stopped":
        assert time.monotonic() < deadline, "Space did not stop with the panel folded away"
        time.sleep(0.02)
    page.get_by_text(TITLE, exact=True).first.click()  # unfolded: the person sees the latch
    page.get_by_text("Stopped").first.wait_for(timeout=CHANGE_MS)
    page.get_by_role("button", name="Resume", exact=True).click()
    wait_idle(demo)
    page.get_by_role("tab", name="Scope monitor").click()  # the monitor's tab now has the focus
    drive_and_see(page, demo, "ArrowLeft", 0, -1)
    shadows = page.get_by_role("checkbox", name="Shadows")
    shadows.check()
    shadows.uncheck()  # (a focused checkbox took every key as typing: no key drove)
    drive_and_see(page, demo, "ArrowUp", 1, +1)


# The series' colours (app.panel.plots.AXIS_COLORS), as the page draws them on the plot's canvas.
PLOT_INK_JS = """() => {
  const canvases = [...document.querySelectorAll('.uplot canvas')];
  return canvases.map((c) => {
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let ink = 0;
    for (let i = 0; i < d.length; i += 4)
      if (d[i + 3] > 128 && Math.max(d[i], d[i + 1], d[i + 2]) - Math.min(d[i], d[i + 1], d[i + 2]) > 100) ink++;
    return ink;
  });
}"""


def test_the_plots_are_off_until_ticked_then_draw_the_motion(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    """A page never pays for the plots (each draw can hold a software page a second) unless it asks."""
    choose_mode(page, demo, "Pan", Mode.TRANSLATE_GAZE)
    before = gaze(demo)
    press(page, "→ Right", 0.6)
    wait_still(demo, before)
    assert page.locator(".uplot").count() == 0, "plots drawn without being asked for"
    page.get_by_text("Plots", exact=True).click()  # open the folder
    page.get_by_role("checkbox", name="Live plots").check()
    page.locator(".uplot canvas").nth(3).wait_for(timeout=CHANGE_MS)
    deadline = time.monotonic() + CHANGE_S
    while min(ink := page.evaluate(PLOT_INK_JS)) == 0:  # the last motion's traces, at once, at rest
        assert time.monotonic() < deadline, f"coloured pixels per plot: {ink}"
        time.sleep(0.1)
    page.locator(".uplot").first.screenshot(path=str(ARTIFACTS / "plots.png"))
    assert len(ink) == 4, ink
    page.get_by_role("checkbox", name="Live plots").uncheck()
    page.locator(".uplot").first.wait_for(state="detached", timeout=CHANGE_MS)
