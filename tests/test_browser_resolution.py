"""The pixels a page draws, in a real browser drawing WebGL in software (app/panel/resolution.py):
unasked, half of them, said so over the view; the way back; the links; and the person's first jog
after the page reloaded itself, which the reload must not have stopped.

A server of its own (test_browser.py's fixture, one per module): the first page on it drives, as the
person's page does.
"""

from __future__ import annotations

import pytest
from test_browser import (
    ARTIFACTS,
    CHANGE_MS,
    FIRST_CONTENT_MS,
    PAGE_QUERY,
    demo,
    open_page,
    pressed_motion,
)

from app.panel.resolution import FULL_LINK_TEXT, NOTE_ID, NOTE_TEXT
from app.server import DemoServer

pytestmark = pytest.mark.browser
__all__ = ["demo"]  # test_browser.py's server, one for this module: its first page drives
WIDTH, HEIGHT = 1400, 900

# The 3D view's canvas: its drawn pixels per CSS pixel of the screen (three.js marks it data-engine).
CANVAS_SCALE_JS = """() => { const c = document.querySelector('canvas[data-engine]');
  return c.width / (c.clientWidth * window.devicePixelRatio); }"""


def test_a_page_drawing_in_software_starts_at_half_resolution_and_says_so(browser, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    """The person on a PC without a GPU opens the bare address: the page reloads itself at half
    resolution, says so over the view, drives at the first press, and its link gives full resolution
    back, kept on reload."""
    page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
    try:
        page.goto(f"http://127.0.0.1:{demo.port}/")
        page.wait_for_url("**resolution=auto", timeout=FIRST_CONTENT_MS)
        note = page.locator(f"#{NOTE_ID}")
        note.wait_for(timeout=FIRST_CONTENT_MS)
        assert NOTE_TEXT in note.inner_text()
        page.get_by_text("You drive.").first.wait_for(timeout=FIRST_CONTENT_MS)  # the panel is live
        assert page.evaluate(CANVAS_SCALE_JS) == pytest.approx(0.5, abs=0.01)
        box = note.bounding_box()
        assert box is not None and abs(box["x"] + box["width"] / 2 - WIDTH / 2) < 5 and box["y"] > HEIGHT - 100, box
        at_note = f"document.elementFromPoint({box['x'] + 5}, {box['y'] + box['height'] / 2})"
        assert page.evaluate(f"{at_note}.closest('#{NOTE_ID}') !== null"), "the note is under something"

        # The first press drives: the page's reload left no latched stop behind.
        assert pressed_motion(demo, page, "→ Right")[0] > 0.002, demo.loop.latest.stopped
        assert page.get_by_text("Motion refused").count() == 0
        page.screenshot(path=str(ARTIFACTS / "auto-half-resolution.png"))

        note.get_by_role("link", name=FULL_LINK_TEXT).click()
        page.wait_for_url("**resolution=full", timeout=CHANGE_MS)
        page.wait_for_selector("svg.tabler-icon-cloud-check", timeout=CHANGE_MS)  # connected again
        page.get_by_text("You drive.").first.wait_for(timeout=FIRST_CONTENT_MS)
        assert "fixedDpr" not in page.url
        assert page.evaluate(CANVAS_SCALE_JS) >= 0.75  # viser's own: the screen's ratio, or 0.75 of it when slow
        assert note.count() == 0
        page.reload()
        page.get_by_text("You drive.").first.wait_for(timeout=FIRST_CONTENT_MS)
        assert "resolution=full" in page.url and "fixedDpr" not in page.url, page.url
        assert page.evaluate(CANVAS_SCALE_JS) >= 0.75 and note.count() == 0
    finally:
        page.close()


def test_the_half_resolution_link_halves_the_pixels_the_page_draws(browser, demo: DemoServer) -> None:  # type: ignore[no-untyped-def]
    """The person picks half resolution with the Camera folder's link, and gets the page back full."""
    page = open_page(browser, demo, status="· motion")
    try:
        assert PAGE_QUERY in page.url
        assert page.evaluate(CANVAS_SCALE_JS) >= 0.75
        page.get_by_role("link", name="half").click()
        page.wait_for_url("**fixedDpr=0.5")
        page.wait_for_selector("svg.tabler-icon-cloud-check", timeout=CHANGE_MS)  # connected again
        page.get_by_text("· motion").first.wait_for(timeout=CHANGE_MS)
        assert page.evaluate(CANVAS_SCALE_JS) == pytest.approx(0.5, abs=0.01)
        assert page.locator(f"#{NOTE_ID}").count() == 0  # chosen, not automatic: nothing to say
        page.screenshot(path=str(ARTIFACTS / "half-resolution.png"))
        page.get_by_role("link", name="full").click()
        page.wait_for_url(lambda url: "fixedDpr" not in url)
        page.wait_for_selector("svg.tabler-icon-cloud-check", timeout=CHANGE_MS)
        page.get_by_text("· motion").first.wait_for(timeout=CHANGE_MS)
        assert page.evaluate(CANVAS_SCALE_JS) >= 0.75
    finally:
        page.close()
