"""The scope monitor and click-to-centre in a real browser (issue 12, items 1 and 6).

What a person sees is checked where they see it: the monitor's picture in the page (an element
screenshot), the main view's picture after a swap or a click on tissue.
"""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from PIL import Image
from test_browser import ARTIFACTS, CHANGE_MS, CHANGE_S, demo, press, wait_page_on_scope
from test_browser_console import WATCHDOG_STOPS, page, wait_camera_on, wait_home, wait_idle

from app.monitor.picture import HEIGHT, WIDTH, image_ray
from app.scene import meshes
from app.server import DemoServer
from hisar.transforms import quat_wxyz

pytestmark = pytest.mark.browser
__all__ = ["demo", "page"]  # the module's server and page, as in test_browser_console.py

MONITOR_S = 60.0  # a software-rendering page renders its first frames slowly (see test_browser.py)
CENTRED_MM = 3.0  # "within a few mm of the image centre"


def controls(demo: DemoServer):  # type: ignore[no-untyped-def]
    return next(iter(demo.clients.values()))


def monitor_box(page) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Where the monitor's picture is in the page (the <img> of its image map, replaced at each picture)."""
    image = page.locator("img[ismap]")
    deadline = time.monotonic() + CHANGE_S
    while True:
        image.wait_for(timeout=CHANGE_MS)
        box = image.bounding_box()  # (None if that <img> was replaced meanwhile: the next one is looked at)
        if box is not None:
            assert round(box["width"]) == WIDTH, f"the monitor's picture is {box}"
            return box
        assert time.monotonic() < deadline, "no monitor picture stays in the page"


def monitor_picture(page) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The monitor's image as the page shows it (RGB): the page's pixels where its picture is."""
    box = monitor_box(page)
    clip = {"x": round(box["x"]), "y": round(box["y"]), "width": WIDTH, "height": HEIGHT}
    return np.asarray(Image.open(io.BytesIO(page.screenshot(clip=clip))).convert("RGB")).astype(int)


def wait_frames(monitor, after: int, timeout: float = MONITOR_S) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while monitor.frames <= after:
        assert time.monotonic() < deadline, f"no new monitor image in {timeout} s ({monitor.failures} renders failed)"
        time.sleep(0.05)


def wait_picture_changed(page, before: np.ndarray, timeout: float = CHANGE_S) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The monitor's picture once it differs from ``before`` (the page decodes the new image late)."""
    deadline = time.monotonic() + timeout
    while True:
        now = monitor_picture(page)
        if now.shape == before.shape and np.abs(now - before).mean() > 2.0:
            return now
        assert time.monotonic() < deadline, "the monitor's picture did not change"
        time.sleep(0.2)


def wait_picture_settled(page, before: np.ndarray, timeout: float = CHANGE_S) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The monitor's picture once it differs from ``before`` and is the same twice in a row."""
    deadline = time.monotonic() + timeout
    last = wait_picture_changed(page, before, timeout)
    while True:
        time.sleep(0.5)
        now = monitor_picture(page)
        if now.shape == last.shape and np.abs(now - last).mean() < 0.5:
            return now
        assert time.monotonic() < deadline, "the monitor's picture did not settle"
        last = now


def tissue(picture: np.ndarray) -> float:
    """The share of reddish (tissue) pixels."""
    r, g, b = picture[..., 0], picture[..., 1], picture[..., 2]
    return float(np.mean((r > g + 30) & (r > b + 30)))


def test_the_monitor_shows_the_scope_image_and_follows_the_arm(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    monitor = controls(demo).monitor
    wait_frames(monitor, 0)
    first = monitor_picture(page)
    before = wait_picture_changed(page, np.zeros_like(first)) if not first.any() else first
    assert tissue(before) > 0.3, "the scope looks into the abdomen: the picture is mostly tissue"
    frames = monitor.frames
    c0 = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    press(page, "→ Right", 0.8)  # a person's hold of the pan button
    wait_idle(demo)
    wait_frames(monitor, frames)
    rest = demo.loop.latest.cycle_report.q.tobytes()
    deadline = time.monotonic() + MONITOR_S
    while not monitor.showing(rest):  # the arm where it came to rest, not a picture from on the way
        assert time.monotonic() < deadline, "the monitor never showed the arm at rest"
        time.sleep(0.05)
    after = wait_picture_settled(page, before)
    Image.fromarray(after.astype(np.uint8)).save(ARTIFACTS / "monitor-after-pan.png")
    assert tissue(after) > 0.3
    # Panning right brings what was right of centre to the centre: the gallbladder moves left, by
    # what the camera's sideways motion makes of it at its depth (pinhole, the monitor's 70°).
    c1 = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    moved = c0[:3, :3].T @ (c1[:3, 3] - c0[:3, 3])  # in the camera's axes, before the pan
    assert moved[0] > 2e-3, f"the hold moved the camera {moved[0] * 1e3:.1f} mm to the right"
    f = (after.shape[0] / 2) / np.tan(demo.loop.geometry.angle_of_view / 2)
    depth = demo.loop.geometry.gaze_distance  # the gallbladder lies about the gaze distance away
    expected = f * moved[0] / depth
    shift = gallbladder_x(before) - gallbladder_x(after)
    assert 0.5 * expected < shift < 2.0 * expected, f"moved {shift:.0f} px left, {expected:.0f} px expected"


COUNT_PICTURES = """() => {
  // [when, src] of each picture an <img> shows for the first time: the monitor's are the ones that
  // change. React may set a new src or put in a new <img>: both are looked at after any change.
  window.__pictures = [];
  const seen = new Set();
  const look = () => {
    for (const img of document.querySelectorAll("img"))
      if (img.src && !seen.has(img.src)) { seen.add(img.src); window.__pictures.push([performance.now(), img.src]); }
  };
  look();
  const changes = { subtree: true, childList: true, attributes: true, attributeFilter: ["src"] };
  new MutationObserver(look).observe(document.body, changes);
}"""


def pictures_during_holds(page, demo: DemoServer) -> int:  # type: ignore[no-untyped-def]
    """The new pictures the page showed while a person held Left, then Right, 1.6 s each (its clock)."""
    return shown_and_sent_during_holds(page, demo)[0]


def shown_and_sent_during_holds(page, demo: DemoServer) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    """As :func:`pictures_during_holds`, and the pictures the server sent this page's monitor meanwhile."""
    monitor = controls(demo).monitor
    wait_idle(demo)
    page.evaluate(COUNT_PICTURES)
    during: set[str] = set()
    sent = 0
    for button in ("← Left", "→ Right"):  # a person's holds, there and back: the arm moves the whole time
        start, frames = page.evaluate("performance.now()"), monitor.frames
        press(page, button, 1.6)
        end, sent = page.evaluate("performance.now()"), sent + monitor.frames - frames
        wait_idle(demo)
        during |= {src for t, src in page.evaluate("window.__pictures") if start + 300 < t < end}
    return len(during), sent


@pytest.mark.usefixtures("server_gl")  # (a monitor the page renders itself shows about one picture in 2 s)
def test_the_monitors_picture_changes_while_the_arm_moves_not_only_when_it_stops(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    wait_frames(controls(demo).monitor, 0)
    shown = pictures_during_holds(page, demo)
    # The server renders the scope's image at up to 12 Hz for every page; a page rendering WebGL in
    # software shows about one a frame of its own, 2-6 a second here (bench/page_cost.py). A monitor
    # that waited for the arm to stop, or that the page rendered itself (0.5 a second), shows one a hold.
    print(f"\nthe monitor showed {shown} pictures in 2 x 1.3 s of motion")
    assert shown >= 3, f"the page showed {shown} pictures through the scope in 2 x 1.3 s of motion"


@pytest.mark.usefixtures("server_gl")
def test_a_light_overview_lets_a_software_page_show_the_monitor_more_often(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    ctl = controls(demo)
    wait_frames(ctl.monitor, 0)
    live, live_sent = shown_and_sent_during_holds(page, demo)
    page.get_by_role("checkbox", name="Light overview").check()
    deadline = time.monotonic() + CHANGE_S
    while not ctl.arm.light:
        assert time.monotonic() < deadline, "the tick did not reach the server"
        time.sleep(0.05)
    try:
        light, light_sent = shown_and_sent_during_holds(page, demo)
    finally:
        page.get_by_role("checkbox", name="Light overview").uncheck()
    # This page renders WebGL in software: with the arm live in its overview it draws without a pause
    # and shows the monitor only with its own frames; with the arm once a second it shows them as sent.
    # Counted as a share of the pictures the server sent (up to 12 a second, fewer while a loaded machine
    # starves the render process): how many the page can show is what the light overview changes.
    print(f"\nthe monitor showed {live} of {live_sent} pictures live, {light} of {light_sent} with a light overview")
    live_share, light_share = live / max(live_sent, 1), light / max(light_sent, 1)
    # More of them, unless the page showed nearly all of them live already (then it cannot tell).
    assert light >= 1 and light_share >= min(0.8, 1.5 * live_share), (live, live_sent, light, light_sent)
    rest = demo.loop.latest.cycle_report.q.tobytes()
    deadline = time.monotonic() + CHANGE_S
    while ctl.arm._shown is None or ctl.arm._shown[0] != rest:
        assert time.monotonic() < deadline, "the light overview never showed the arm where it stopped"
        time.sleep(0.05)


def gallbladder_x(picture: np.ndarray) -> float:
    """The mean column of the gallbladder's pale green (not the gaze frame's pure green axis)."""
    r, g, b = picture[..., 0], picture[..., 1], picture[..., 2]
    columns = np.nonzero((g > r + 15) & (g > b + 30) & (r > 100))[1]
    assert columns.size > 100, "no gallbladder in the monitor's picture"
    return float(columns.mean())


def test_swap_puts_the_scope_in_the_main_view_and_the_overview_in_the_monitor(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    ctl = controls(demo)
    client, monitor = ctl.client, ctl.monitor
    before = monitor_picture(page)
    frames = monitor.frames
    page.get_by_role("button", name="Swap: scope in the main view").click()
    page.get_by_role("button", name="Swap: overview in the main view").wait_for(timeout=CHANGE_MS)

    def scope() -> tuple[np.ndarray, np.ndarray]:
        c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
        return c[:3, 3], quat_wxyz(c[:3, :3])

    wait_camera_on(client, scope)
    wait_frames(monitor, frames)
    overview = wait_picture_changed(page, before)
    page.screenshot(path=str(ARTIFACTS / "monitor-swapped.png"))
    assert tissue(overview) < tissue(before) / 2, "the monitor shows the room, not the scope's image"
    # A click on the room in the overview's corner: nothing to centre there, and the page says so.
    q = demo.loop.latest.cycle_report.q.copy()
    box = monitor_box(page)
    page.mouse.click(box["x"] + 4, box["y"] + 4)
    page.get_by_text("There is no tissue at that point of the image.").wait_for(timeout=CHANGE_MS)
    assert np.array_equal(demo.loop.latest.cycle_report.q, q), "a click on no tissue moved the arm"
    main = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)
    h, w = main.shape[:2]
    assert tissue(main[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3]) > 0.3, "the main view looks through the scope"
    page.get_by_role("button", name="Swap: overview in the main view").click()
    page.get_by_role("button", name="Swap: scope in the main view").wait_for(timeout=CHANGE_MS)
    assert not ctl.surgeon_view


def clicked_to_rest(page, demo: DemoServer, x: float, y: float) -> bool:  # type: ignore[no-untyped-def]
    """Click at page pixel (x, y), which must move the arm; once it rests, whether it got there with
    no protective stop of the watchdog in between (a loaded machine's: the caller clicks again)."""
    stops = len(WATCHDOG_STOPS)
    start = demo.loop.latest.cycle_report.q.copy()
    page.mouse.click(x, y)
    deadline = time.monotonic() + CHANGE_S
    while np.array_equal(demo.loop.latest.cycle_report.q, start):
        assert time.monotonic() < deadline, f"the click at ({x:.0f}, {y:.0f}) moved nothing"
        time.sleep(0.05)
    wait_idle(demo)
    return len(WATCHDOG_STOPS) == stops


def test_a_click_on_the_gallbladder_brings_it_to_the_image_centre(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    ctl = controls(demo)
    frames = ctl.monitor.frames
    pin, reports = ctl.camera_pin, ctl.camera_pin.reports
    page.get_by_role("button", name="Swap: scope in the main view").click()
    page.get_by_role("button", name="Swap: overview in the main view").wait_for(timeout=CHANGE_MS)
    wait_idle(demo)
    wait_frames(ctl.monitor, frames)  # the overview, in the monitor
    try:
        click_the_gallbladder_in_the_main_view(page, demo, pin, reports)
    finally:  # the next test looks at the scope in the monitor
        page.get_by_role("button", name="Swap: overview in the main view").click()
    assert ctl is controls(demo)


def click_the_gallbladder_in_the_main_view(page, demo: DemoServer, pin, reports: int) -> None:  # type: ignore[no-untyped-def]
    ctl = controls(demo)
    wait_page_on_scope(pin, reports)
    gallbladder = next(mesh for handle, mesh in demo.scene._tissue if handle.name.endswith("gallbladder"))
    c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    viewport = page.viewport_size
    w, h = viewport["width"], viewport["height"]
    f = (h / 2) / np.tan(demo.loop.geometry.angle_of_view / 2)  # the page's vertical angle of view
    top = gallbladder.vertices[np.argmax(gallbladder.vertices[:, 2])]  # its highest point: in plain view
    in_c = c[:3, :3].T @ (top - c[:3, 3])
    assert in_c[2] > 0, "the gallbladder is in front of the scope at home"
    x, y = w / 2 + f * in_c[0] / in_c[2], h / 2 + f * in_c[1] / in_c[2]
    assert 0 < x < w * 0.7 and 0 < y < h, f"the gallbladder is at ({x:.0f}, {y:.0f}), off the canvas"
    ray = c[:3, :3] @ np.array([(x - w / 2) / f, (y - h / 2) / f, 1.0])
    hit = meshes.ray_hit(gallbladder, c[:3, 3], ray / np.linalg.norm(ray))
    assert hit is not None
    for _ in range(3):  # a protective stop of the watchdog (a loaded machine) cuts a motion short: click again
        reports = pin.reports
        if clicked_to_rest(page, demo, x, y):
            break
        wait_page_on_scope(pin, reports)  # (the click moved the camera: the page reports it)
        c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
        in_c = c[:3, :3].T @ (hit - c[:3, 3])  # the same point, where it is in the image now
        x, y = w / 2 + f * in_c[0] / in_c[2], h / 2 + f * in_c[1] / in_c[2]
    c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    offset = c[:3, :3].T @ (hit - c[:3, 3])
    off_axis_mm = float(np.hypot(offset[0], offset[1])) * 1e3
    assert off_axis_mm < CENTRED_MM, f"the clicked point is {off_axis_mm:.1f} mm from the image centre"
    frames = ctl.monitor.frames
    wait_frames(ctl.monitor, frames)  # the overview with the arm where it came to rest
    time.sleep(1.0)  # the page draws the last pose
    main = np.asarray(Image.open(io.BytesIO(page.screenshot(path=str(ARTIFACTS / "centred.png")))).convert("RGB"))
    r, g, b = (int(v) for v in main[h // 2, w // 2])
    assert g > r and g > b, f"the image centre shows ({r}, {g}, {b}), not the gallbladder's green"


def off_axis_mm(demo: DemoServer, point: np.ndarray) -> float:
    c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    offset = c[:3, :3].T @ (point - c[:3, 3])
    return float(np.hypot(offset[0], offset[1])) * 1e3


@pytest.mark.usefixtures("server_gl")  # (the monitor's picture of the scope, as every browser gets it)
def test_a_click_on_the_gallbladder_in_the_monitor_brings_it_to_the_image_centre(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    ctl = controls(demo)
    monitor = ctl.monitor
    page.get_by_role("button", name="Home").click()  # (an earlier test may have centred the gallbladder)
    wait_home(demo)
    rest = demo.loop.latest.cycle_report.q.tobytes()
    deadline = time.monotonic() + MONITOR_S
    while not (monitor.showing(rest) and monitor.picture_view is not None and monitor.picture_view.scope):
        assert time.monotonic() < deadline, "the monitor never showed the scope's image of the arm at rest"
        time.sleep(0.05)
    before = wait_picture_settled(page, np.zeros_like(monitor_picture(page)))
    # Where the gallbladder's top is in the picture: the scope's pinhole, as the server renders it.
    gallbladder = next(mesh for handle, mesh in demo.scene._tissue if handle.name.endswith("gallbladder"))
    top = gallbladder.vertices[np.argmax(gallbladder.vertices[:, 2])]
    view = monitor.picture_view
    in_c = view.pose[:3, :3].T @ (top - view.pose[:3, 3])
    f = (HEIGHT / 2) / np.tan(view.fov / 2)
    x, y = WIDTH / 2 + f * in_c[0] / in_c[2], HEIGHT / 2 + f * in_c[1] / in_c[2]
    assert 10 < x < WIDTH - 10 and 10 < y < HEIGHT - 10, f"the gallbladder is at ({x:.0f}, {y:.0f}), off the picture"
    assert abs(gallbladder_x(before) - x) < 25, "the page's picture shows the gallbladder where the camera puts it"
    hit = meshes.ray_hit(gallbladder, *image_ray(view, int(x), int(y)))
    assert hit is not None
    away = off_axis_mm(demo, hit)
    assert away > 10, f"the gallbladder starts {away:.1f} mm off the image centre"
    box, opened = monitor_box(page), page.url
    for _ in range(3):  # a protective stop of the watchdog (a loaded machine) cuts a motion short: click again
        if clicked_to_rest(page, demo, box["x"] + x, box["y"] + y):
            break
        # The same point, where the monitor shows it now.
        rest = demo.loop.latest.cycle_report.q.tobytes()
        while not monitor.showing(rest):
            time.sleep(0.05)
        view = monitor.picture_view
        in_c = view.pose[:3, :3].T @ (hit - view.pose[:3, 3])
        x, y = WIDTH / 2 + f * in_c[0] / in_c[2], HEIGHT / 2 + f * in_c[1] / in_c[2]
    assert off_axis_mm(demo, hit) < CENTRED_MM, f"the clicked point is {off_axis_mm(demo, hit):.1f} mm from the centre"
    assert page.url == opened, f"the click took the page elsewhere ({page.url})"
    rest = demo.loop.latest.cycle_report.q.tobytes()
    deadline = time.monotonic() + MONITOR_S
    while not monitor.showing(rest):
        assert time.monotonic() < deadline, "the monitor never showed the arm at rest"
        time.sleep(0.05)
    after = wait_picture_settled(page, before)
    Image.fromarray(after.astype(np.uint8)).save(ARTIFACTS / "monitor-click-centred.png")
    assert abs(gallbladder_x(after) - WIDTH / 2) < 20, "the monitor shows the gallbladder at its centre now"
