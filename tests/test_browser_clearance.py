"""The tissue clearance and the no-go regions in a real browser (issue 22).

What a person sees is checked where they see it: the words and the distance in the page's status
panel, a no-go sphere placed with the page's own controls (a click on tissue, the radius, "Add
sphere") and drawn where the page shows it; the server's reading is checked to agree.
"""

from __future__ import annotations

import io
import re
import time

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Error as PlaywrightError
from test_browser import ARTIFACTS, CHANGE_MS, CHANGE_S, SURGEON, demo, protective_stop, wait_idle, wait_page_on_scope
from test_browser_console import page

from app.server import DemoServer
from hisar.keep_clear import DEFAULT_TISSUE_CLEARANCE
from hisar.render import NOGO_COLOR
from hisar.tasks import Mode
from tests.waiting import until as wait_for  # (the suite's one poll: returns as soon as it holds)

pytestmark = pytest.mark.browser
__all__ = ["demo", "page"]  # the module's server and page, as in test_browser_console.py

HOLD_S = 45.0  # a generous deadline for the full-speed zoom to reach the clearance (about 3 s of motion)
DISTANCE = re.compile(r"(\d+\.\d) mm to the (\w[\w ]*) \(the (lens|shaft)")


def controls(demo: DemoServer):  # type: ignore[no-untyped-def]
    return demo.clients[demo.ownership.driver]


def status_distance(page) -> tuple[float, str]:  # type: ignore[no-untyped-def]
    """The lens–tissue distance (mm) and the tissue the page's status panel shows."""
    row = page.get_by_text(DISTANCE).first
    row.wait_for(timeout=CHANGE_MS)
    found = DISTANCE.search(row.inner_text())
    assert found is not None
    return float(found[1]), found[2]


def screenshot(page, name: str | None = None) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The page as a person sees it (RGB, rows first), saved as ``name`` among the test artifacts."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = page.screenshot(path=str(ARTIFACTS / name) if name else None)
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).astype(int)


def see(page, text: str) -> None:  # type: ignore[no-untyped-def]
    """Until the page shows ``text``; failing, what it shows instead."""
    try:
        page.get_by_text(text).first.wait_for(timeout=CHANGE_MS)
    except PlaywrightError:
        shown = ARTIFACTS / "clearance-page-text.txt"
        shown.write_text(page.inner_text("body"))
        raise AssertionError(f"the page never showed {text!r} (what it shows: {shown})") from None


def scroll_to(page, text: str) -> None:  # type: ignore[no-untyped-def]
    """The panel scrolled to show ``text`` (the status re-renders a few times a second: try again)."""
    for _ in range(20):
        try:
            page.get_by_text(text).first.evaluate("e => e.scrollIntoView({block: 'center'})", timeout=CHANGE_MS)
            return
        except PlaywrightError:  # (the row was replaced meanwhile)
            time.sleep(0.1)
    raise AssertionError(f"{text!r} never stayed in the page")


def hold_until_held_back(page, demo: DemoServer, button, what: str) -> None:  # type: ignore[no-untyped-def]
    """Press ``button`` and keep it down until the loop holds the motion at a clearance (the caller
    releases it). A watchdog's protective stop (a loaded machine) cuts the motion short: released,
    resumed (wait_idle counts it) and pressed again."""
    deadline = time.monotonic() + HOLD_S
    button.hover()
    page.mouse.down()
    while not demo.loop.latest.tissue.holding:
        assert time.monotonic() < deadline, what
        if protective_stop(demo):
            page.mouse.up()
            wait_idle(demo)
            button.hover()
            page.mouse.down()
        time.sleep(0.05)


def test_a_full_speed_zoom_in_from_home_stops_at_the_clearance_and_the_page_says_so(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    page.get_by_role("button", name="Zoom", exact=True).click()
    wait_for(lambda: Mode(demo.loop.settings()["mode"]) is Mode.ZOOM_GAZE, "Zoom never reached the loop")
    speed = page.get_by_role("slider").first  # the mode folder's speed, the panel's first slider
    speed.focus()
    speed.press("End")  # full speed, as a person does it with the keyboard
    wait_for(lambda: demo.loop.settings()["speed_fraction"] == 1.0, "full speed never reached the loop")
    far, tissue = status_distance(page)
    assert far > 30, f"at home the page says the lens is {far} mm from the {tissue}"
    button = page.get_by_role("button", name="Zoom in", exact=True)
    try:
        # Held until the arm rests at the clearance: the loop holds it, the page says so.
        hold_until_held_back(page, demo, button, "the zoom never came to rest at the clearance")
        page.get_by_text("holding: clearance reached").first.wait_for(timeout=CHANGE_MS)
        held = demo.loop.latest.tissue.distance
        time.sleep(1.0)  # still held in: the lens comes no nearer
        later = demo.loop.latest.tissue.distance
        moved = f"{held * 1e3:.2f} -> {later * 1e3:.2f} mm"
        assert later >= DEFAULT_TISSUE_CLEARANCE and abs(later - held) < 0.2e-3, moved
        # The page redraws its distance row at the status panel's rate, every 5 s once the arm holds
        # still (a pinned CI run read 10.9 mm beside "holding" while the loop held at 10.5): the
        # person reads the held distance once it is redrawn.
        deadline = time.monotonic() + CHANGE_S
        while abs((shown := status_distance(page)[0]) - later * 1e3) >= 0.2:
            assert time.monotonic() < deadline, f"the page says {shown} mm, the loop holds at {later * 1e3:.2f} mm"
            time.sleep(0.5)
        shown, tissue = status_distance(page)
        scroll_to(page, "holding: clearance reached")  # the status panel's row, in the screenshot
        screenshot(page, "clearance-reached.png")
    finally:
        page.mouse.up()
    reading = demo.loop.latest.tissue
    assert abs(shown - DEFAULT_TISSUE_CLEARANCE * 1e3) <= 1.0, f"the page says {shown} mm to the {tissue}"
    assert tissue == reading.tissue == "bowel"
    assert abs(reading.distance * 1e3 - shown) < 0.2, f"the loop reads {reading.distance * 1e3:.2f} mm"
    page.get_by_text(f"clearance reached ({int(shown)} mm to the bowel)").first.wait_for(timeout=CHANGE_MS)


def test_a_no_go_sphere_placed_from_the_page_is_drawn_and_kept(page, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    ctl = controls(demo)
    page.get_by_role("button", name="Home", exact=True).click()
    time.sleep(0.5)
    wait_idle(demo)
    page.get_by_role("button", name="Add sphere", exact=True).click()  # no centre yet: refused, visibly
    page.get_by_text("No centre for the sphere").first.wait_for(timeout=CHANGE_MS)
    assert demo.loop.latest.tissue.regions == ()
    # The scope in the main view: its centre pixel is the optical axis, the tissue on it is where the
    # click lands. The person clicks on what the page shows: wait for the page's camera on the scope.
    pin, reports = ctl.camera_pin, ctl.camera_pin.reports
    page.get_by_role("checkbox", name=SURGEON).check()
    wait_page_on_scope(pin, reports)
    c = demo.loop.latest.cycle_report.kinematics_after.poses["c"]
    on_axis = demo.scene.tissue_hit(c[:3, 3], c[:3, 2])
    assert on_axis is not None, "no tissue on the optical axis at home"
    page.get_by_role("checkbox", name="Pick the centre").check()
    wait_for(lambda: ctl.no_go.picking, "picking never reached the server")
    viewport = page.viewport_size
    w, h = viewport["width"], viewport["height"]
    q = demo.loop.latest.cycle_report.q.copy()
    page.mouse.click(w / 2, h / 2)
    wait_for(lambda: ctl.no_go.centre is not None, "the click on tissue picked no centre")
    assert np.linalg.norm(np.subtract(ctl.no_go.centre, on_axis)) < 3e-3, f"picked {ctl.no_go.centre}, not {on_axis}"
    time.sleep(0.5)
    assert np.array_equal(q, demo.loop.latest.cycle_report.q), "a pick must not centre (move) anything"
    page.get_by_text("Centre: (").first.wait_for(timeout=CHANGE_MS)
    radius = page.get_by_role("slider").nth(1)  # the folder's radius: the largest, so that the zoom meets it first
    radius.focus()
    radius.press("End")
    wait_for(lambda: ctl.no_go.radius.value == 50, "the radius never reached the server")
    beside = (h // 2 + 50, w // 2 - 50)  # inside the sphere as the scope sees it, clear of its label
    before = screenshot(page)[beside]
    page.get_by_role("button", name="Add sphere", exact=True).click()
    wait_for(lambda: len(demo.loop.latest.tissue.regions) == 1, "the loop never got the sphere")
    region = demo.loop.latest.tissue.regions[0]
    assert region.shape == "sphere" and region.size == pytest.approx((0.050,))
    np.testing.assert_allclose(region.centre, ctl.no_go.centre)
    wait_for(lambda: demo.scene.no_go.shown == (region,), "the scene never drew the sphere")
    see(page, "sphere 1: 50 mm about")  # the status panel
    # Translucent magenta over the tissue: more blue than the tissue alone, the tissue still seen (a
    # software page takes its time to draw it: looked at until it shows, generously).
    deadline = time.monotonic() + CHANGE_S
    while (after := screenshot(page, "no-go-sphere.png")[beside])[2] <= before[2] + 30:
        assert time.monotonic() < deadline, f"{before} became {after} under the sphere ({NOGO_COLOR}, translucent)"
        time.sleep(0.5)
    # The loop keeps it: a zoom in along the axis stops outside it, not at the tissue's clearance.
    page.get_by_role("checkbox", name=SURGEON).uncheck()
    page.get_by_role("button", name="Zoom", exact=True).click()
    button = page.get_by_role("button", name="Zoom in", exact=True)
    try:
        hold_until_held_back(page, demo, button, "the zoom never came to rest at the sphere")
        see(page, "no-go sphere 1 reached")
    finally:
        page.mouse.up()
    lens = demo.loop.latest.cycle_report.kinematics_after.poses["c"][:3, 3]
    assert np.linalg.norm(lens - region.centre) > region.size[0] + demo.loop.geometry.scope_radius - 1e-4
    page.get_by_role("button", name="Clear all", exact=True).click()
    wait_for(lambda: demo.loop.latest.tissue.regions == (), "Clear all never reached the loop")
    wait_for(lambda: demo.scene.no_go.shown == (), "the scene still draws the sphere")
