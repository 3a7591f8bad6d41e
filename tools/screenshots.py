"""Take the README's screenshots: the overview and the surgeon's view, from the real server in chromium.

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
SURGEON = "Surgeon's view (through the scope)"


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
            time.sleep(3.0)
            page.screenshot(path=str(out / "overview.png"))
            page.get_by_role("checkbox", name=SURGEON).check()
            time.sleep(3.0)
            page.screenshot(path=str(out / "surgeons-view.png"))
            browser.close()
    finally:
        demo.stop()
    print(f"wrote {out / 'overview.png'} and {out / 'surgeons-view.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs"))
