"""--delay-ms in a real browser: the page says the delay is injected, and its latency row shows it.

With 150 ms each way, a jog's first message waits 150 ms before viser reads it, and the scene update
and the monitor picture that show the arm moving wait 150 ms before they leave: the echo the page
fetches as it shows them comes at least 300 ms after the press reached the server.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator

import pytest

from app.server import DemoConfig, DemoServer
from tests.test_browser import ARTIFACTS, PAGE_TEST_WATCHDOG_S, open_page, press
from tests.waiting import FIRST_CONTENT_S

pytestmark = pytest.mark.browser

DELAY_S = 0.150
SCENE = re.compile(r"scene (\d+) / (\d+) ms")
MONITOR = re.compile(r"monitor (\d+) / (\d+) ms")
# Jogs until the row has figures. A page that draws in software on a loaded VM (load average 15 on 2
# cores, measured) takes seconds to put an update on screen, and replaces monitor pictures it never
# drew: their stamps are lost (the scene's, in the row itself, come back), so the monitor's figure may
# come later than the scene's or not within the deadline; the scene's must.
DEADLINE_S = 180.0


@pytest.fixture(scope="module")
def delayed() -> Iterator[DemoServer]:
    server = DemoServer(DemoConfig(port=0, watchdog_stop_s=PAGE_TEST_WATCHDOG_S, delay_s=DELAY_S))
    server.start()
    yield server
    server.stop()


def test_a_150_ms_delay_shows_as_at_least_300_ms_in_the_latency_row(browser, delayed: DemoServer, server_gl) -> None:  # type: ignore[no-untyped-def]
    page = open_page(browser, delayed)
    try:
        page.get_by_text("150 ms delay injected each way").first.wait_for(timeout=FIRST_CONTENT_S * 1000)
        row = page.get_by_text("input → p50 / p95").first
        row.wait_for(timeout=FIRST_CONTENT_S * 1000)
        deadline = time.monotonic() + DEADLINE_S
        buttons = ("→ Right", "← Left")
        presses = 0
        while SCENE.search(text := row.inner_text()) is None or (
            MONITOR.search(text) is None and time.monotonic() < deadline - 60
        ):
            assert time.monotonic() < deadline, f"after {presses} jogs the row says {text!r}"
            press(page, buttons[presses % 2], 0.6)
            presses += 1
            time.sleep(0.6)  # (the row shows at most twice a second)
        page.screenshot(path=str(ARTIFACTS / "latency-row.png"))
        figures = [(int(a), int(b)) for pattern in (SCENE, MONITOR) if (found := pattern.search(text))
                   for a, b in [found.groups()]]  # fmt: skip
        for p50, p95 in figures:
            assert 300 <= p50 <= p95, text
        assert "+150 ms each way injected" in text
    finally:
        page.close()
