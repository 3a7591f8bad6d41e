"""Take the README's screenshots: the overview with the scope monitor, and the swapped layout (the
scope in the main view, the overview in the monitor), from the real server in chromium.

python tools/screenshots.py docs
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from app.server import DemoConfig, DemoServer
from hisar import commands as cmd
from hisar.tasks import Mode

CHROMIUM = "/usr/bin/chromium"
SWAP = "Swap: scope in the main view"
MONITOR_S = 60.0  # a software-rendering page may take this long for its monitor's first image


def wait_monitor(demo: DemoServer, after: int) -> None:
    """Until the monitor has shown an image since ``after`` images."""
    monitor = next(iter(demo.clients.values())).monitor
    deadline = time.monotonic() + MONITOR_S
    while monitor.frames <= after and time.monotonic() < deadline:
        time.sleep(0.1)


def drive(demo: DemoServer) -> None:
    """Move away from home a little, so the pictures show a view being adjusted."""
    loop = demo.loop
    loop.submit(cmd.SetMode(Mode.TRANSLATE_GAZE))
    for _ in range(6):
        loop.submit(cmd.Jog((1, 1), "hold"))
        time.sleep(0.1)
    loop.submit(cmd.Jog((1, 1), "release"))
    time.sleep(1.0)


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    demo = DemoServer(DemoConfig(port=0))
    demo.start()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM, args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
            )
            page = browser.new_page(viewport={"width": 1500, "height": 900})
            page.goto(f"http://127.0.0.1:{demo.port}/")
            page.wait_for_selector("svg.tabler-icon-cloud-check", timeout=30_000)
            page.get_by_text("motion idle").first.wait_for(timeout=15_000)
            toast = page.locator(".mantine-Notification-closeButton")
            if toast.count():
                toast.first.dispatch_event("click")
            drive(demo)
            monitor = next(iter(demo.clients.values())).monitor
            wait_monitor(demo, 0)
            time.sleep(3.0)
            page.screenshot(path=str(out / "overview.png"))
            shown = monitor.frames
            page.get_by_role("button", name=SWAP).click()
            wait_monitor(demo, shown)
            time.sleep(3.0)
            page.screenshot(path=str(out / "surgeons-view.png"))
            browser.close()
    finally:
        demo.stop()
    print(f"wrote {out / 'overview.png'} and {out / 'surgeons-view.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs"))
