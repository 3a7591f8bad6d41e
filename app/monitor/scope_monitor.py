"""The scope monitor: a movable panel in every browser that always shows the image through the laparoscope.

The image through the scope is rendered on the server (app/monitor/render.py), once for every
browser, by the feed (app/monitor/feed.py): a page that renders WebGL in software could not draw it 10 times a second
(client.get_render renders inside one of the page's own frames; 0.5 images/s there). The feed draws
the crosshair, horizon and the mode's directions over it (app/monitor/overlay.py) and hands it to each
:class:`ScopeMonitor`, which shows it in its panel; so a monitor costs its page one small JPEG per
image, and the control loop (its own process) nothing.

Swapped (the surgeon's view: the main view on the scope), a browser's monitor shows the overview
camera it had before: that one its own page renders (``client.get_render``), as it does the scope's
image where the server has no OpenGL (no EGL). Images are made only when what they show changed (the
arm moved, the second instrument, the mode or the swap), at most ``MAX_HZ``; at rest nothing is sent.
A page that does not answer (a hidden tab renders no frames) is asked again later: the monitor never
blocks anything else.

A click on the monitor's picture centres the tissue under it (issue 12.6). viser's GUI image takes no
clicks (and the page runs no script of ours but the keys' one handler, app/input/page_keys.py), so
the picture is plain HTML: a server-side image map (``<img ismap>`` in a link), whose click the
browser itself sends as ``?x,y`` in the picture's pixels to ``/monitor-click/<token>`` in a hidden
frame; the gate answers it (app/edge/gate.py: same
host, same origin) and the token, this browser's own and sent only to it, says whose monitor was clicked.
The pixel maps back through the camera of the picture shown: the scope's, or the overview's swapped.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections.abc import Callable

import numpy as np
import viser
from numpy.typing import NDArray

from app.edge.latency import LatencyMeter
from app.monitor.feed import MAX_HZ, FeedKey, ScopeFeed
from app.monitor.picture import CLICK_FRAME, HEIGHT, WIDTH, View, image_ray, jpeg_base64, overlaid, picture_html
from hisar.geometry import Geometry
from hisar.modes import Mode
from hisar.nogo import NoGoRegion
from hisar.transforms import quat_wxyz

log = logging.getLogger("hisar.demo")

# What a picture shows: the camera's pose, whether it is the scope's, the mode, the joints, the note, the regions
ShownKey = tuple[bytes, bool, Mode, bytes, str, tuple[NoGoRegion, ...]]
RENDER_TIMEOUT_S = 10.0  # s without a frame (a hidden tab, software WebGL under load): ask again later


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
        self._wanted: tuple[View, Mode, bytes, str, tuple[NoGoRegion, ...]] | None = None
        self._shown: ShownKey | None = None
        self._fed: FeedKey | None = None  # the feed's image shown last
        self._wake = threading.Event()
        self._closed = threading.Event()
        self.frames = 0  # images shown
        self.latency: LatencyMeter | None = None  # this browser's (app.edge.latency): its pictures are stamped
        self.failures = 0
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

    def show(self, view: View, mode: Mode, scene: bytes, note: str = "", regions: tuple[NoGoRegion, ...] = ()) -> None:
        """Show this view of the scene in state ``scene`` (the joint angles; publisher thread), ``note``
        in the overlay's caption (the distance to tissue), with these no-go regions drawn.

        The scope's view comes from the feed; another one (the overview), or the scope's where the
        feed has no OpenGL, this monitor asks its page for, if that differs from what is shown and
        the panel is on.
        """
        previous = self._wanted
        self._wanted = (view, mode, scene, note, regions)
        if self._key(*self._wanted) == self._shown or not self.panel.visible:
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
        """The feed's picture (base64 JPEG) of the state ``key`` (the feed's thread); shown unless it is."""
        if key == self._fed or not self.wants_scope():
            return
        pose = np.frombuffer(key[0]).reshape(4, 4)
        self._picture(jpeg, View(pose, self.geometry.angle_of_view, scope=True), state_read)
        self._fed = key
        pose, mode, scene, _, note, regions = key
        self._shown = (pose, True, mode, scene, note, regions)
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
    def _key(view: View, mode: Mode, scene: bytes, note: str, regions: tuple[NoGoRegion, ...]) -> ShownKey:
        return (view.pose.tobytes(), view.scope, mode, scene, note, regions)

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

    def _render(
        self, view: View, mode: Mode, scene: bytes, note: str, regions: tuple[NoGoRegion, ...], state_read: float
    ) -> None:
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
        # (the no-go regions are in the page's scene: app.scene.nogo_view)
        jpeg = jpeg_base64(overlaid(image, view, mode, self.geometry, self.mode_label, note))
        self._picture(jpeg, view, state_read)
        self._shown = self._key(view, mode, scene, note, regions)
        self._fed = None
        self.frames += 1
