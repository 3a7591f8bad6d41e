"""The scope monitor: a movable panel in every browser that always shows the image through the laparoscope.

The image through the scope is rendered on the server (app.scope_render), once for every browser,
by :class:`ScopeFeed`: a page that renders WebGL in software could not draw it 10 times a second
(client.get_render renders inside one of the page's own frames; 0.5 images/s there). The feed draws
the crosshair, horizon and the mode's directions over it (app.scope_overlay) and hands it to each
:class:`ScopeMonitor`, which shows it in its panel; so a monitor costs its page one small JPEG per
image, and the control loop (its own process) nothing.

Swapped (the surgeon's view: the main view on the scope), a browser's monitor shows the overview
camera it had before: that one its own page renders (``client.get_render``), as it does the scope's
image where the server has no OpenGL (no EGL). Images are made only when what they show changed (the
arm moved, the second instrument, the mode or the swap), at most ``MAX_HZ``; at rest nothing is sent.
A page that does not answer (a hidden tab renders no frames) is asked again later: the monitor never
blocks anything else.

A click on the monitor's picture centres the tissue under it (issue 12.6). viser's GUI image takes no
clicks and the page runs no script of ours, so the picture is plain HTML: a server-side image map
(``<img ismap>`` in a link), whose click the browser itself sends as ``?x,y`` in the picture's
pixels to ``/monitor-click/<token>`` in a hidden frame; the gate answers it (app.gate: same host,
same origin) and the token, this browser's own and sent only to it, says whose monitor was clicked.
The pixel maps back through the camera of the picture shown: the scope's, or the overview's swapped.
"""

from __future__ import annotations

import base64
import io
import logging
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh
import viser
from numpy.typing import NDArray
from PIL import Image

from app.latency import ECHO_PATH, LatencyMeter
from app.meshes import Color
from app.scope_overlay import draw_overlay, mode_glyphs
from hisar.follow import Instrument
from hisar.geometry import Geometry
from hisar.modes import Mode
from hisar.transforms import Mat, quat_wxyz

log = logging.getLogger("hisar.demo")

WIDTH, HEIGHT = 320, 240  # px: the 4:3 of the view cone; small enough for software rendering
MAX_HZ = 12.0  # images per second at most while the arm moves: the 10 with a margin (at 10, the
# feed's own timing sent 9.0-10.0 a second); a page without a GPU shows them with a light overview
RENDER_TIMEOUT_S = 10.0  # s without a frame (a hidden tab, software WebGL under load): ask again later
JPEG_QUALITY = 80
CLICK_PATH = "/monitor-click/"  # + the monitor's token, ?x,y: a click on its picture (app.gate routes it)
CLICK_FRAME = "hisar-monitor-clicks"  # the hidden frame the image map's clicks load in (answered 204)


@dataclass(frozen=True)
class View:
    """What the monitor shows: a camera pose in {b} (4x4, OpenCV axes), its vertical field of view,
    and whether it is the scope's (with the overlay) or the overview."""

    pose: Mat
    fov: float
    scope: bool


def image_ray(view: View, x: float, y: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ray through pixel (x, y) of a WIDTH x HEIGHT picture of ``view``: its origin and unit direction
    in {b}. A pinhole with the view's vertical angle, OpenCV axes (+x right, +y down), as rendered."""
    f = (HEIGHT / 2) / math.tan(view.fov / 2)
    d = view.pose[:3, :3] @ np.array([(x + 0.5 - WIDTH / 2) / f, (y + 0.5 - HEIGHT / 2) / f, 1.0])
    return view.pose[:3, 3].copy(), d / np.linalg.norm(d)


def jpeg_base64(image: NDArray[np.uint8]) -> str:
    """A WIDTH x HEIGHT picture as base64 JPEG (made once a picture, whatever the number of monitors)."""
    jpeg = io.BytesIO()
    Image.fromarray(image).save(jpeg, format="JPEG", quality=JPEG_QUALITY)
    return base64.b64encode(jpeg.getvalue()).decode("ascii")


def picture_html(jpeg: str, token: str, stamp: str | None = None) -> str:
    """The monitor's picture as an image map: a click on it loads CLICK_PATH + token + ?x,y, hidden.
    With a latency ``stamp``, a 1-pixel image the page fetches as it shows the picture (app.latency)."""
    echo = f'<img src="{ECHO_PATH}{token}?{stamp}" width="1" height="1" alt="" style="position:absolute;opacity:0">'
    return (echo if stamp else "") + (
        f'<a href="{CLICK_PATH}{token}" target="{CLICK_FRAME}" draggable="false" style="cursor:crosshair">'
        f'<img ismap src="data:image/jpeg;base64,{jpeg}" width="{WIDTH}" height="{HEIGHT}" draggable="false"'
        ' alt="the image through the scope; click on tissue to centre it"'
        f' style="display:block;width:{WIDTH}px;height:{HEIGHT}px;margin:0 auto"></a>'
    )


def look_at_pose(position: NDArray[np.float64], look_at: NDArray[np.float64], up: NDArray[np.float64]) -> Mat:
    """The OpenCV-convention camera pose (+z forward, +y down) at ``position`` looking at ``look_at``."""
    z = look_at - position
    z = z / np.linalg.norm(z)
    down = -(up - (up @ z) * z)
    norm = np.linalg.norm(down)
    if norm < 1e-9:  # up along the line of sight: any square axis will do
        down = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        norm = np.linalg.norm(down)
    y = down / norm
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = position
    return T


def overlaid(
    image: NDArray[np.uint8], view: View, mode: Mode, geometry: Geometry, mode_label: Callable[[Mode], str]
) -> NDArray[np.uint8]:
    """The monitor's picture: the scope's image with its crosshair, horizon and the mode's directions."""
    if view.scope:
        glyphs = mode_glyphs(mode.spec, geometry.gaze_distance)
        return draw_overlay(image, view.pose[:3, :3], glyphs, caption=f"{mode_label(mode)} mode")
    return draw_overlay(image, None, [], caption="overview")


FeedKey = tuple[bytes, Mode, bytes, "Instrument | None"]  # the scope's pose, the mode, the joints, the instrument


class ScopeFeed:
    """The image through the scope, rendered on the server once for every browser's monitor.

    The publisher calls :meth:`show` with each state; the feed's thread renders it when it changed
    and some monitor shows the scope, at most ``max_hz``, and offers it to those monitors. The
    rendering is done in a process of its own (app.scope_render.RenderProcess), started by that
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
        self.render_seconds = 0.0  # spent rendering and drawing the overlay (the benchmark's figure)
        self._cavity = cavity
        self._monitors: list[ScopeMonitor] = []
        self._lock = threading.Lock()
        self._wanted: tuple[FeedKey, Mat, float] | None = None  # the key, the scope's pose c, when it came
        self._latest: tuple[FeedKey, str, float] | None = None  # the key, its picture (base64 JPEG), when read
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hisar-scope-feed", daemon=True)
        self._thread.start()

    def attach(self, monitor: ScopeMonitor) -> None:
        with self._lock:
            self._monitors.append(monitor)
        self._wake.set()

    def detach(self, monitor: ScopeMonitor) -> None:
        with self._lock:
            if monitor in self._monitors:
                self._monitors.remove(monitor)

    def show(self, c: Mat, mode: Mode, scene: bytes, instrument: Instrument | None) -> None:
        """The state to show (publisher thread): the scope camera's pose c, the mode, the joint angles."""
        key: FeedKey = (c.tobytes(), mode, scene, instrument)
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
        from app.scope_render import RenderProcess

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
                    wanting = [m for m in self._monitors if m.wants_scope()]
                if self._closed.is_set() or wanted is None or not wanting:
                    continue
                key, c, state_read = wanted
                latest = self._latest
                started = time.monotonic()
                if latest is None or latest[0] != key:
                    view = View(c, self.geometry.angle_of_view, scope=True)
                    try:
                        image = renderer.render(c, view.fov, key[3])
                    except (EOFError, OSError) as error:
                        self._fail(f"the render process stopped ({error!r})")
                        return
                    image = overlaid(image, view, key[1], self.geometry, self.mode_label)
                    latest = self._latest = (key, jpeg_base64(image), state_read)
                    self.renders += 1
                    self.render_seconds += time.monotonic() - started
                for monitor in wanting:
                    monitor.offer(*latest)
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


class ScopeMonitor:
    """The monitor panel of one browser; the overview (swapped) it asks its page for, in a thread."""

    def __init__(
        self,
        client: viser.ClientHandle,
        geometry: Geometry,
        on_swap: Callable[[], None],
        mode_label: Callable[[Mode], str],
        feed: ScopeFeed | None = None,
        max_hz: float = MAX_HZ,
    ) -> None:
        self.client = client
        self.geometry = geometry
        self.mode_label = mode_label
        self.feed = feed
        self.max_hz = max_hz
        gui = client.gui
        self.panel = gui.add_panel()
        self.token = secrets.token_urlsafe(16)  # names this monitor in its clicks (sent to this page only)
        self.picture_view: View | None = None  # the camera of the picture shown: where a click on it points
        with self.panel.add_tab("Scope monitor", viser.Icon.CAMERA):
            blank = jpeg_base64(np.full((HEIGHT, WIDTH, 3), 24, dtype=np.uint8))
            self.image = gui.add_html(picture_html(blank, self.token))
            gui.add_html(f'<iframe name="{CLICK_FRAME}" title="monitor clicks" style="display:none"></iframe>')
            self.caption = gui.add_markdown("Through the scope (70°)")
            self.swap = gui.add_button("Swap: scope in the main view", icon=viser.Icon.ARROWS_EXCHANGE)
            self.swap.on_click(lambda _: on_swap())
        self.panel.float(x=15, y=-15, width=WIDTH + 24)  # bottom left: clear of the control panel
        self._wanted: tuple[View, Mode, bytes] | None = None
        self._shown: tuple[bytes, bool, Mode, bytes] | None = None
        self._fed: FeedKey | None = None  # the feed's image shown last
        self._wake = threading.Event()
        self._closed = threading.Event()
        self.frames = 0  # images shown
        self.failures = 0
        self.latency: LatencyMeter | None = None  # this browser's (app.latency): its pictures are stamped
        self._thread = threading.Thread(target=self._run, name=f"hisar-monitor-{client.client_id}", daemon=True)
        self._thread.start()
        if feed is not None:
            feed.attach(self)

    def turn(self, on: bool) -> None:
        """Show or hide the panel; hidden, it asks for nothing."""
        self.panel.visible = on
        if on:
            self._shown = self._fed = None  # the image may be stale: show the current view
            self.wake()

    def wake(self) -> None:
        self._wake.set()
        if self.feed is not None:
            self.feed.wake()

    def show(self, view: View, mode: Mode, scene: bytes) -> None:
        """Show this view of the scene in state ``scene`` (the joint angles; publisher thread).

        The scope's view comes from the feed; another one (the overview), or the scope's where the
        feed has no OpenGL, this monitor asks its page for, if that differs from what is shown and
        the panel is on.
        """
        previous = self._wanted
        self._wanted = (view, mode, scene)
        if self._key(view, mode, scene) == self._shown or not self.panel.visible:
            return
        if self._fed_by_feed(view):
            if previous is None or not previous[0].scope:  # back on the scope: the feed's latest will do
                self.feed.wake()  # type: ignore[union-attr]
        else:
            self._wake.set()

    def wants_scope(self) -> bool:
        """Whether the panel is on and shows the scope's image (the feed's)."""
        wanted = self._wanted
        return self.panel.visible and wanted is not None and wanted[0].scope and not self._closed.is_set()

    def offer(self, key: FeedKey, jpeg: str, state_read: float = math.inf) -> None:
        """The feed's picture (base64 JPEG) of the state ``key``, which reached the server at
        ``state_read`` (the feed's thread); shown unless it is."""
        if key == self._fed or not self.wants_scope():
            return
        pose = np.frombuffer(key[0]).reshape(4, 4)
        self._picture(jpeg, View(pose, self.geometry.angle_of_view, scope=True), state_read)
        self._fed = key
        pose, mode, scene, _ = key
        self._shown = (pose, True, mode, scene)
        self.frames += 1

    def _picture(self, jpeg: str, view: View, state_read: float) -> None:
        stamp = self.latency.stamp("picture", state_read) if self.latency is not None else None
        self.image.content = picture_html(jpeg, self.token, stamp)
        self.picture_view = view

    def ray_at(self, x: float, y: float) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The ray through pixel (x, y) of the picture shown (its origin and direction), or None."""
        view = self.picture_view
        if view is None or not self.panel.visible or not (0 <= x < WIDTH and 0 <= y < HEIGHT):
            return None
        return image_ray(view, x, y)

    def showing(self, scene: bytes) -> bool:
        """Whether the last image shown was of the scene in state ``scene`` (the joint angles)."""
        shown = self._shown
        return shown is not None and shown[3] == scene

    def _fed_by_feed(self, view: View) -> bool:
        return view.scope and self.feed is not None and not self.feed.failed

    @staticmethod
    def _key(view: View, mode: Mode, scene: bytes) -> tuple[bytes, bool, Mode, bytes]:
        return (view.pose.tobytes(), view.scope, mode, scene)

    def swapped(self, scope_in_main_view: bool) -> None:
        """Label the panel and its button for the layout: the monitor shows the other view."""
        self.swap.label = "Swap: overview in the main view" if scope_in_main_view else "Swap: scope in the main view"
        self.caption.content = (
            "The overview (your camera before the swap)"
            if scope_in_main_view
            else (
                "Through the scope (70°): crosshair at the gaze point, horizon in yellow, arrows: the mode's directions"
            )
        )
        self._fed = None  # back on the scope, the feed's image is shown again

    def close(self) -> None:
        self._closed.set()
        self._wake.set()
        if self.feed is not None:
            self.feed.detach(self)

    def _run(self) -> None:
        period = 1.0 / self.max_hz
        backoff = 1.0
        while not self._closed.is_set():
            self._wake.wait()
            self._wake.clear()
            wanted = self._wanted
            if self._closed.is_set() or wanted is None or not self.panel.visible:
                continue
            if self._key(*wanted) == self._shown or self._fed_by_feed(wanted[0]):
                continue
            started = time.monotonic()
            try:
                self._render(*wanted, started)
                backoff = 1.0
            except Exception:  # no frame in time (a hidden tab, a page still loading), or the browser left
                self.failures += 1
                log.debug("scope monitor: no render", exc_info=True)
                self._wake.set()  # ask again later; a request timed out still costs the page one render
                self._closed.wait(backoff)
                backoff = min(8.0, 2 * backoff)
                continue
            self._closed.wait(max(0.0, period - (time.monotonic() - started)))

    def _render(self, view: View, mode: Mode, scene: bytes, state_read: float) -> None:
        """The page's own render of ``view`` (the overview; the scope's where the server has no OpenGL)."""
        T = view.pose
        image = self.client.get_render(
            HEIGHT,
            WIDTH,
            wxyz=quat_wxyz(T[:3, :3]),
            position=T[:3, 3],
            fov=view.fov,
            transport_format="jpeg",
            timeout=RENDER_TIMEOUT_S,
        )
        if image.size == 0:
            raise RuntimeError("the page sent an empty render")
        self._picture(jpeg_base64(overlaid(image, view, mode, self.geometry, self.mode_label)), view, state_read)
        self._shown = self._key(view, mode, scene)
        self._fed = None
        self.frames += 1
