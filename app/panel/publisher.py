"""The publisher: the loop's latest state shown in every browser, on a thread of its own.

At ``scene_hz`` it fetches the loop's snapshot, moves each browser's arm and controls, hands the
scope's pose to the monitor feed and sends the frame at once. The readouts go slower: they cost
the page more than the scene at rest (each is a React re-render and a re-layout of the panel, and
with software WebGL an idle page spent ~0.3 core on them at 8 Hz (status) and 4 Hz (plots)). So
they run at these rates while the arm moves, at a slow rate at rest (their figures, the loop's
timings, change little then: at 1 Hz they still cost a SwiftShader page 0.1 of its 0.45 core idle),
and at once when a setting, the recording or the pause changes. The plots stop once the motion has
scrolled out of them (their traces are flat at rest).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from app.input.gamepad import DeviceSource, readout_markdown
from app.loop.served import ServedLoop
from app.monitor.feed import ScopeFeed
from app.panel.clearance_rows import tissue_distance_text
from app.panel.controls import ClientControls
from app.panel.notices import RefusalNotices
from app.panel.plots import plot_data
from app.panel.session import RecordingPanel
from app.panel.status import StatusPanel
from app.scene.nogo_view import regions_of
from app.scene.overview import SceneView
from hisar.modes import Mode
from hisar.teleop import TeleopReport

log = logging.getLogger("hisar.demo")

STATUS_HZ = 4.0
STATUS_AT_REST_HZ = 0.2
PLOT_HZ = 4.0
DEVICE_HZ = 8.0  # the gamepad / 3D mouse readout: its axes live, at rest too
PLOT_TAIL_S = 3.0  # after the arm comes to rest, the plots go on this long (the traces come to zero)
TRIM_INTERVAL_S = 2.0  # after browsers leave, freed memory is returned at most this often
FAILURE_LOG_S = 10.0  # a frame that raises is logged at most this often (the count is kept)


def _malloc_trim() -> Callable[[], None]:
    """glibc's malloc_trim(0), or nothing elsewhere.

    A browser's connection allocates a few megabytes (its GUI, its buffers, two zstd contexts) on
    viser's threads; freed, glibc keeps them in per-thread arenas: 100 quick connects left the RSS
    60 MB up, with no Python object left behind (tracemalloc). Trimming returns it to the system.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return lambda: None
    return lambda: trim(0)


return_freed_memory = _malloc_trim()


class Publisher:
    """Shows the loop's state in every browser until ``stop`` is set (which it sets if the loop dies).

    ``clients()`` are the browsers' controls now; ``mode()`` the mode every panel shows.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        loop: ServedLoop,
        scene: SceneView,
        clients: Callable[[], list[ClientControls]],
        mode: Callable[[], Mode],
        readouts: tuple[StatusPanel, RecordingPanel, RefusalNotices],
        scope_feed: ScopeFeed | None,
        devices: DeviceSource | None,
        scene_hz: float,
        stop: threading.Event,
    ) -> None:
        self.server = server
        self.loop = loop
        self.scene = scene
        self.clients = clients
        self.mode = mode
        self.status, self.recording_panel, self.notices = readouts
        self.scope_feed = scope_feed
        self.devices = devices
        self.period = 1.0 / scene_hz
        self._stop = stop
        self.published_frames = 0
        self.failed_frames = 0  # frames that raised (logged at most every FAILURE_LOG_S)
        self._last_failure_log = -float("inf")
        self.clients_left = False  # since the publisher last returned freed memory
        self._last_status = self._last_plot = self._last_trim = self._last_motion = self._last_devices = 0.0
        self._last_q: bytes | None = None
        self._last_state: tuple[Any, ...] | None = None
        self._thread = threading.Thread(target=self._run, name="hisar-scene-publisher", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float) -> None:
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        next_frame = time.perf_counter()
        while not self._stop.is_set():
            self.loop.refresh()
            report = self.loop.latest
            if report is not None:
                self._publish(report)
            if not self.loop.running and self.loop.error is not None:
                log.error("control loop stopped: %r", self.loop.error)
                self._stop.set()
            next_frame += self.period
            delay = next_frame - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_frame = time.perf_counter()

    def _publish(self, report: TeleopReport) -> None:
        """One frame to every browser. Whatever it raises, the thread goes on: it also refreshes the
        loop's reports, which the server's other parts read (a CI run's publisher died of viser's
        "deque mutated during iteration", a message buffer's asyncio.Event set from this thread while
        the event loop waited on it, and the server's copy of the arm froze for the rest of the run)."""
        try:
            clients = self.clients()
            self._show_frame(report, clients)
            self._show_readouts(report, clients, time.perf_counter())
            self.published_frames += 1
        except Exception:
            self.failed_frames += 1
            now = time.perf_counter()
            if now - self._last_failure_log >= FAILURE_LOG_S:
                self._last_failure_log = now
                log.exception("publisher: a frame failed (%d so far); the next one goes on", self.failed_frames)

    def _show_frame(self, report: TeleopReport, clients: list[ClientControls]) -> None:
        q = report.cycle_report.q.tobytes()
        if q != self._last_q or report.motion != "idle":
            self._last_motion, self._last_q = time.perf_counter(), q
        frame = self.scene.frame(report)
        regions = regions_of(report)
        self.scene.no_go.show(regions)  # (only when they changed)
        if self.scope_feed is not None:
            c = report.cycle_report.kinematics_after.poses["c"]
            self.scope_feed.show(c, self.mode(), q, report.instrument, tissue_distance_text(report.tissue), regions)
        for controls in clients:
            controls.update(report, frame)
        # Send the frame now rather than after viser's 1/60 s batching window: the gizmo-to-scene
        # latency p95 falls from 55 to 28 ms (bench/).
        self.server.flush()

    def _show_readouts(self, report: TeleopReport, clients: list[ClientControls], now: float) -> None:
        # What a person changes (a setting, the port model, the recording, the pause):
        state = (self.loop.settings(), report.cycle_report.plant.port_model, self.loop.recording, self.loop.paused)
        if state != self._last_state:
            self._last_state, self._last_status = state, 0.0  # shown at once, at rest too
        resting = now - self._last_motion > 1.0 / STATUS_HZ
        if now - self._last_status >= 1.0 / (STATUS_AT_REST_HZ if resting else STATUS_HZ):
            self.status.update_text(report)
            self.recording_panel.update(report)
            self._last_status = now
        if now - self._last_devices >= 1.0 / DEVICE_HZ:
            self._show_devices(clients)  # (sent only when it changes)
            self._last_devices = now
        self.notices.show()  # at once, at rest too: a refusal answers what the person just did
        for controls in clients:
            controls.latency.show()  # (at most its own rate, when its figures change)
        if now - self._last_plot >= 1.0 / PLOT_HZ and now - self._last_motion <= PLOT_TAIL_S:
            showing = [controls.plots for controls in clients if controls.plots.showing]
            if showing:  # (made only for the browsers that show them)
                data = plot_data(self.loop)
                for plots in showing:
                    plots.show(data)
            self._last_plot = now
        if self.clients_left and now - self._last_trim >= TRIM_INTERVAL_S:
            self.clients_left = False
            return_freed_memory()
            self._last_trim = now

    def _show_devices(self, clients: list[ClientControls]) -> None:
        if self.devices is None:
            return
        readouts, driver = self.devices.readouts(), self.devices.seam.ownership.driver
        for controls in clients:
            controls.show_devices(readout_markdown(readouts, controls.client.client_id, driver))
