"""One browser's scope monitor: a movable panel that always shows the image through the laparoscope.

The browser renders it: ``client.get_render`` draws the scene once more from the scope camera's
pose, with its angle of view, at the monitor's size, and sends the picture back; the server draws the
crosshair, horizon and the mode's directions over it (app.scope_overlay) and shows it in the panel.
So each browser pays for its own monitor, and the control loop (its own process) none of it.

Swapped (the surgeon's view: the main view on the scope), the monitor shows the overview camera
the browser had before. A render is asked for only when what it shows changed (the arm moved, the
mode or the swap changed), at most ``MAX_HZ``; at rest nothing is sent. A page that does not answer
(a hidden tab renders no frames) is asked again later: the monitor never blocks anything else.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser
from numpy.typing import NDArray

from app.scope_overlay import draw_overlay, mode_glyphs
from hisar.geometry import Geometry
from hisar.modes import Mode
from hisar.transforms import Mat, quat_wxyz

log = logging.getLogger("hisar.demo")

WIDTH, HEIGHT = 320, 240  # px: the 4:3 of the view cone; small enough for software rendering
MAX_HZ = 15.0  # renders per second at most (the issue asks >= 10 Hz while the arm moves)
RENDER_TIMEOUT_S = 10.0  # s without a frame (a hidden tab, software WebGL under load): ask again later
JPEG_QUALITY = 80


@dataclass(frozen=True)
class View:
    """What the monitor shows: a camera pose in {b} (4x4, OpenCV axes), its vertical field of view,
    and whether it is the scope's (with the overlay) or the overview."""

    pose: Mat
    fov: float
    scope: bool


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


class ScopeMonitor:
    """The monitor panel of one browser and the thread that keeps it up to date."""

    def __init__(
        self,
        client: viser.ClientHandle,
        geometry: Geometry,
        on_swap: Callable[[], None],
        mode_label: Callable[[Mode], str],
        max_hz: float = MAX_HZ,
    ) -> None:
        self.client = client
        self.geometry = geometry
        self.mode_label = mode_label
        self.max_hz = max_hz
        gui = client.gui
        self.panel = gui.add_panel()
        with self.panel.add_tab("Scope monitor", viser.Icon.CAMERA):
            self.image = gui.add_image(
                np.full((HEIGHT, WIDTH, 3), 24, dtype=np.uint8), format="jpeg", jpeg_quality=JPEG_QUALITY
            )
            self.caption = gui.add_markdown("Through the scope (70°)")
            self.swap = gui.add_button("Swap: scope in the main view", icon=viser.Icon.ARROWS_EXCHANGE)
            self.swap.on_click(lambda _: on_swap())
        self.panel.float(x=15, y=-15, width=WIDTH + 24)  # bottom left: clear of the control panel
        self._wanted: tuple[View, Mode, bytes] | None = None
        self._shown: tuple[bytes, bool, Mode, bytes] | None = None
        self._wake = threading.Event()
        self._closed = threading.Event()
        self.frames = 0  # images shown
        self.failures = 0
        self._thread = threading.Thread(target=self._run, name=f"hisar-monitor-{client.client_id}", daemon=True)
        self._thread.start()

    def turn(self, on: bool) -> None:
        """Show or hide the panel; hidden, it asks the page for nothing."""
        self.panel.visible = on
        if on:
            self._shown = None  # the image may be stale: render the current view
            self._wake.set()

    def show(self, view: View, mode: Mode, scene: bytes) -> None:
        """Ask for this view of the scene in state ``scene`` (the joint angles; publisher thread).

        A render follows if that differs from what is shown, and the panel is on.
        """
        self._wanted = (view, mode, scene)
        if self._key(view, mode, scene) != self._shown and self.panel.visible:
            self._wake.set()

    def showing(self, scene: bytes) -> bool:
        """Whether the last image shown was of the scene in state ``scene`` (the joint angles)."""
        shown = self._shown
        return shown is not None and shown[3] == scene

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

    def close(self) -> None:
        self._closed.set()
        self._wake.set()

    def _run(self) -> None:
        period = 1.0 / self.max_hz
        backoff = 1.0
        while not self._closed.is_set():
            self._wake.wait()
            self._wake.clear()
            wanted = self._wanted
            if self._closed.is_set() or wanted is None or not self.panel.visible:
                continue
            if self._key(*wanted) == self._shown:
                continue
            started = time.monotonic()
            try:
                self._render(*wanted)
                backoff = 1.0
            except Exception:  # no frame in time (a hidden tab, a page still loading), or the browser left
                self.failures += 1
                log.debug("scope monitor: no render", exc_info=True)
                self._wake.set()  # ask again later; a request timed out still costs the page one render
                self._closed.wait(backoff)
                backoff = min(8.0, 2 * backoff)
                continue
            self._closed.wait(max(0.0, period - (time.monotonic() - started)))

    def _render(self, view: View, mode: Mode, scene: bytes) -> None:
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
        if view.scope:
            glyphs = mode_glyphs(mode.spec, self.geometry.gaze_distance)
            image = draw_overlay(image, T[:3, :3], glyphs, caption=f"{self.mode_label(mode)} mode")
        else:
            image = draw_overlay(image, None, [], caption="overview")
        self.image.image = image
        self._shown = self._key(view, mode, scene)
        self.frames += 1
