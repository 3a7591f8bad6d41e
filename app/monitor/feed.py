"""The image through the scope, rendered on the server once for every browser's monitor.

A page that renders WebGL in software could not draw it 10 times a second (client.get_render renders
inside one of the page's own frames; 0.5 images/s there), so the feed's thread renders it in a
process of its own (app/monitor/render.py) when the scope moved, draws the overlay over it and
offers it, as a JPEG, to each monitor that shows the scope.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Protocol

import trimesh

from app.monitor.picture import HEIGHT, WIDTH, View, jpeg_base64, overlaid
from app.scene.meshes import Color
from hisar.follow import Instrument
from hisar.geometry import Geometry
from hisar.modes import Mode
from hisar.nogo import NoGoRegion
from hisar.transforms import Mat

log = logging.getLogger("hisar.demo")

MAX_HZ = 12.0  # images per second at most while the arm moves: the 10 with a margin (at 10, the
# feed's own timing sent 9.0-10.0 a second); a page without a GPU shows them with a light overview

# The scope's pose, the mode, the joints, the instrument, the overlay's note (the distance to tissue), the no-go regions
FeedKey = tuple[bytes, Mode, bytes, "Instrument | None", str, tuple[NoGoRegion, ...]]


class FedMonitor(Protocol):
    """What the feed asks of a monitor (app/monitor/scope_monitor.py's ScopeMonitor)."""

    def wants_scope(self) -> bool: ...
    def offer(self, key: FeedKey, jpeg: str, state_read: float = math.inf) -> None: ...
    def wake(self) -> None: ...


def _wants_scope(monitor: FedMonitor) -> bool:
    try:
        return monitor.wants_scope()
    except Exception:  # as for an offer that raises: that monitor is skipped, the feed goes on
        log.exception("scope monitor: asking a monitor failed")
        return False


class ScopeFeed:
    """The image through the scope, rendered on the server once for every browser's monitor.

    The publisher calls :meth:`show` with each state; the feed's thread renders it when it changed
    and some monitor shows the scope, at most ``max_hz``, and offers it to those monitors. The
    rendering is done in a process of its own (app.monitor.render.RenderProcess), started by that
    thread; if it cannot render (no EGL, no OpenGL 3.3) or stops, ``failed`` is set and the monitors
    ask their own pages instead.
    """

    def __init__(
        self,
        cavity: list[tuple[str, trimesh.Trimesh, Color | None]],
        geometry: Geometry,
        mode_label: Callable[[Mode], str],
        max_hz: float = MAX_HZ,
    ) -> None:
        self.geometry = geometry
        self.mode_label = mode_label
        self.max_hz = max_hz
        self.failed = False
        self.renders = 0
        self.on_picture: Callable[[str], None] | None = None  # told each new picture (a recording keeps it)
        self.render_seconds = 0.0  # spent rendering and drawing the overlay (the benchmark's figure)
        self._cavity = cavity
        self._monitors: list[FedMonitor] = []
        self._lock = threading.Lock()
        self._wanted: tuple[FeedKey, Mat, float] | None = None  # the key, the scope's pose c, when it came
        self._latest: tuple[FeedKey, str, float] | None = None  # the key, its picture (base64 JPEG), when read
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hisar-scope-feed", daemon=True)
        self._thread.start()

    def attach(self, monitor: FedMonitor) -> None:
        with self._lock:
            self._monitors.append(monitor)
        self._wake.set()

    def detach(self, monitor: FedMonitor) -> None:
        with self._lock:
            if monitor in self._monitors:
                self._monitors.remove(monitor)

    def show(
        self,
        c: Mat,
        mode: Mode,
        scene: bytes,
        instrument: Instrument | None,
        note: str = "",
        regions: tuple[NoGoRegion, ...] = (),
    ) -> None:
        """The state to show (publisher thread): the scope camera's pose c, the mode, the joint angles,
        the second instrument, the overlay's ``note`` ("10.4 mm to the bowel") and the no-go regions."""
        key: FeedKey = (c.tobytes(), mode, scene, instrument, note, regions)
        wanted = self._wanted
        if wanted is None or wanted[0] != key:
            self._wanted = (key, c.copy(), time.monotonic())  # when the state reached the server
            self._wake.set()

    def wake(self) -> None:
        """A monitor wants the current image (it was turned on, or swapped back to the scope)."""
        self._wake.set()

    def close(self) -> None:
        self._closed.set()
        self._wake.set()

    def _run(self) -> None:
        from app.monitor.render import RenderProcess

        try:
            renderer = RenderProcess(self._cavity, WIDTH, HEIGHT)
        except Exception as error:  # any failure of the driver: the pages render instead
            self._fail(f"no OpenGL on the server ({error})")
            return
        log.info("scope monitor: rendered on the server (%s)", renderer.renderer)
        period = 1.0 / self.max_hz
        try:
            while not self._closed.is_set():
                self._wake.wait()
                self._wake.clear()
                wanted = self._wanted
                with self._lock:
                    wanting = [m for m in self._monitors if _wants_scope(m)]
                if self._closed.is_set() or wanted is None or not wanting:
                    continue
                key, c, state_read = wanted
                latest = self._latest
                started = time.monotonic()
                if latest is None or latest[0] != key:
                    view = View(c, self.geometry.angle_of_view, scope=True)
                    try:
                        image = renderer.render(c, view.fov, key[3], key[5])
                    except (EOFError, OSError) as error:
                        self._fail(f"the render process stopped ({error!r})")
                        return
                    image = overlaid(image, view, key[1], self.geometry, self.mode_label, key[4])
                    latest = self._latest = (key, jpeg_base64(image), state_read)
                    self.renders += 1
                    if self.on_picture is not None:
                        self.on_picture(latest[1])
                    self.render_seconds += time.monotonic() - started
                for monitor in wanting:
                    try:
                        monitor.offer(*latest)
                    except Exception:  # one page's fault (a client that left meanwhile): the others still see
                        log.exception("scope monitor: offering the picture failed")
                self._closed.wait(max(0.0, period - (time.monotonic() - started)))
        finally:
            renderer.close()

    def _fail(self, reason: str) -> None:
        """From now on each browser renders its own monitor."""
        log.warning("scope monitor: %s; each browser renders its own", reason)
        self.failed = True
        with self._lock:
            monitors = list(self._monitors)
        for monitor in monitors:
            monitor.wake()
