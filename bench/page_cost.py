"""What a page of ours costs where the browser renders WebGL in software, and what it costs the loop.

``python -m bench.page_cost``: the real server (control loop in its own process) and Debian's
headless Chromium (SwiftShader, no GPU), one or three pages. For each case, over a window:

* the page's CPU, in cores: every Chromium process of this run (browser, renderers, the GPU
  process where SwiftShader rasterises), from /proc;
* the frames the page draws per second (clears of its default framebuffer, counted in the page);
* the scope monitor's images per second: made and sent by the server, and shown by the page (new
  pictures in its <img>, counted in the page: a page busy drawing its own frames shows fewer);
* the server process's CPU (the web server, the publisher, the scope monitor's render), in cores,
  and the scope render's own time per image;
* the control loop's overruns in the window, and its rate.

A page's first half-minute costs more (shader compiles, texture uploads, the JIT): each page settles
for ``--settle`` seconds before its first case. ``--monitor-render browser`` measures the monitor
the pages render themselves (client.get_render), as before the server rendered it.

Cases: idle and moving (the driver's pan jog, back and forth), scope monitor on and off, shadows
off (the default) and on; ``--light``: every page with a light overview (its arm moves once a second).
Issue 12.7's targets: an idle page <= 0.3 core, a moving one <= 1 core.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from bench.common import CpuMonitor

CHROMIUM = os.environ.get("HISAR_CHROMIUM", "/usr/bin/chromium")
FRAME_COUNTER = """
window.__frames = 0;
window.__pictures = 0;  // pictures an <img> shows for the first time: the scope monitor's, as the page shows them
document.addEventListener("DOMContentLoaded", () => {
  const seen = new Set();  // (React may set a new src or put in a new <img>: both are looked at)
  new MutationObserver(() => {
    for (const img of document.querySelectorAll("img"))
      if (img.src && !seen.has(img.src)) { seen.add(img.src); window.__pictures++; }
  }).observe(document.body, { subtree: true, childList: true, attributes: true, attributeFilter: ["src"] });
});
for (const C of [WebGL2RenderingContext, WebGLRenderingContext]) {
  const bind = C.prototype.bindFramebuffer, clear = C.prototype.clear;
  C.prototype.bindFramebuffer = function (t, fb) { this.__fb = fb; return bind.call(this, t, fb); };
  C.prototype.clear = function (m) { if (!this.__fb) window.__frames++; return clear.call(this, m); };
}
"""
PAGE_COUNTERS = "[window.__frames, window.__pictures, performance.now()]"
IDLE_CORES, MOVING_CORES = 0.3, 1.0
REST_S = 10.0  # idle: the arm at rest this long before the window (the plots' tail, the page's last frames)
# Headless Chromium with no GPU, two ways: its own fallback (software compositing and raster, WebGL
# in SwiftShader: what a PC or VM without a usable GPU gets), and SwiftShader made the GPU for
# everything, compositing included (the browser tests' flags; dearer for every change of the page).
BROWSER_FLAGS = {
    "fallback": [],
    "swiftshader-gpu": ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
}


@dataclass
class Case:
    pages: int
    moving: bool
    monitor: bool
    shadows: bool = False


@dataclass
class Figures:
    cores: float
    fps: float
    monitor_hz: float
    shown_hz: float  # the monitor's new pictures in the page, per second
    overruns: int
    cycles: int
    rate_hz: float
    server_cores: float
    render_ms: float  # the server's scope render per image (nan: none in the window)


def chromium_pids() -> list[int]:
    """Every Chromium process below this one."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    found, stack = [], [os.getpid()]
    while stack:
        for child in children.get(stack.pop(), []):
            stack.append(child)
            try:
                with open(f"/proc/{child}/comm") as f:
                    if "chrom" in f.read():
                        found.append(child)
            except OSError:
                pass
    return found


@contextmanager
def jogging(demo, driver: int) -> Iterator[None]:  # type: ignore[no-untyped-def]
    """The driver's pan jog, right then left, renewed like a held button (10 Hz)."""
    from hisar import commands as cmd

    stop = threading.Event()

    def run() -> None:
        sign, flipped = 1.0, time.monotonic()
        while not stop.is_set():
            if time.monotonic() - flipped > 1.5:
                sign, flipped = -sign, time.monotonic()
            demo.seam.submit(driver, cmd.Jog((0.6 * sign, 0.0)))
            time.sleep(0.1)
        demo.seam.submit(driver, cmd.Jog((0.0, 0.0), "release"))

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def measure(demo, pages, case: Case, seconds: float, light: bool = False) -> Figures:  # type: ignore[no-untyped-def]
    controls = list(demo.clients.values())
    for c in controls:
        c.arm.light = light
        c.monitor.turn(case.monitor)
        c.client.scene.configure_default_lights(enabled=True, cast_shadow=case.shadows)
    time.sleep(2.0 if case.moving else REST_S)
    driver = demo.ownership.driver
    with jogging(demo, driver) if case.moving else _nothing():
        time.sleep(1.0)
        # A busy page answers late: its counters and its own clock are read together, and the
        # server's counters on either side of the window alone.
        counters0 = [p.evaluate(PAGE_COUNTERS) for p in pages]
        shown0 = [c.monitor.frames for c in controls]
        feed = demo.scope_feed
        renders0 = (feed.renders, feed.render_seconds) if feed is not None else (0, 0.0)
        stats0 = demo.loop.stats()
        cpu, server_cpu = CpuMonitor(chromium_pids()), CpuMonitor()
        start = time.monotonic()
        time.sleep(seconds)
        cores, _ = cpu.cores()
        server_cores, _ = server_cpu.cores()
        shown = sum(c.monitor.frames for c in controls) - sum(shown0)
        renders = (feed.renders - renders0[0], feed.render_seconds - renders0[1]) if feed is not None else (0, 0.0)
        elapsed = time.monotonic() - start
        stats1 = demo.loop.stats()
        counters1 = [p.evaluate(PAGE_COUNTERS) for p in pages]
    time.sleep(1.0)
    n = len(pages)
    per_page = [
        [(b - a) / ((t1 - t0) / 1e3) for a, b in zip(c0[:2], c1[:2], strict=True)]
        for (*c0, t0), (*c1, t1) in zip(counters0, counters1, strict=True)
    ]
    return Figures(
        cores / n,
        sum(fps for fps, _ in per_page) / n,
        renders[0] / elapsed if feed is not None else shown / elapsed / n,  # each monitor is sent every render
        sum(pictures for _, pictures in per_page) / n,
        stats1.overruns - stats0.overruns,
        stats1.cycles - stats0.cycles,
        stats1.rate_hz,
        server_cores,
        1e3 * renders[1] / renders[0] if renders[0] else float("nan"),
    )


@contextmanager
def _nothing() -> Iterator[None]:
    yield


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="the window of each case")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--settle", type=float, default=30.0, help="seconds a new page settles before measuring")
    parser.add_argument("--monitor-render", choices=("server", "browser"), default="server")
    parser.add_argument("--browser", choices=tuple(BROWSER_FLAGS), default="fallback", help="how Chromium renders")
    parser.add_argument("--query", default="", help="the page's URL query, e.g. fixedDpr=0.5 (viser's pixel ratio)")
    parser.add_argument("--one-page", action="store_true", help="skip the three-page cases")
    parser.add_argument("--light", action="store_true", help="every page with a light overview (Camera folder)")
    args = parser.parse_args(argv)

    from playwright.sync_api import sync_playwright

    from app.server import DemoConfig, DemoServer

    demo = DemoServer(DemoConfig(port=0, watchdog_stop_s=1.0, monitor_render=args.monitor_render))
    demo.start()
    rows = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_FLAGS[args.browser])
            pages = []

            def open_page():  # type: ignore[no-untyped-def]
                page = browser.new_page(viewport={"width": args.width, "height": args.height})
                page.add_init_script(FRAME_COUNTER)
                page.goto(f"http://127.0.0.1:{demo.port}/" + (f"?{args.query}" if args.query else ""))
                page.wait_for_selector("svg.tabler-icon-cloud-check", timeout=120_000)
                page.get_by_text("· motion").first.wait_for(timeout=120_000)
                pages.append(page)

            open_page()
            time.sleep(args.settle)
            cases = [Case(1, moving, monitor) for monitor in (False, True) for moving in (False, True)]
            cases += [Case(1, moving, True, shadows=True) for moving in (False, True)]
            for case in cases:
                rows.append((case, measure(demo, pages, case, args.seconds, args.light)))
                print_row(*rows[-1], args)
            if not args.one_page:
                open_page()
                open_page()
                time.sleep(args.settle)
                for monitor in (False, True):
                    for moving in (False, True):
                        case = Case(3, moving, monitor)
                        rows.append((case, measure(demo, pages, case, args.seconds, args.light)))
                        print_row(*rows[-1], args)
            browser.close()
    finally:
        demo.stop()
    return 0


def print_row(case: Case, f: Figures, args: argparse.Namespace) -> None:
    target = MOVING_CORES if case.moving else IDLE_CORES
    verdict = "meets" if f.cores <= target else "MISSES"
    print(
        f"{args.browser}{' light' if args.light else ''} {args.width}x{args.height} {case.pages} page(s) "
        f"{'moving' if case.moving else 'idle  '} "
        f"monitor {'on ' if case.monitor else 'off'} shadows {'on ' if case.shadows else 'off'}: "
        f"{f.cores:.2f} core/page ({verdict} {target}), {f.fps:.1f} frames/s, monitor {f.monitor_hz:.1f} Hz sent "
        f"({args.monitor_render}{f', {f.render_ms:.1f} ms/image' if f.render_ms == f.render_ms else ''}), "
        f"{f.shown_hz:.1f} Hz shown, "
        f"server {f.server_cores:.2f} core, loop {f.overruns} overruns in {f.cycles} cycles ({f.rate_hz:.0f} Hz)",
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
