"""The demo server: the control loop, the viser scene and GUI, and the publisher that links them.

Threads: the control loop (fixed rate, single writer of robot state), the publisher (scene at
``scene_hz``, readouts slower), viser's own event loop and callback pool (GUI events, which only
enqueue commands).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import queue
import secrets
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import viser

from app.control_process import ControlProcess, LoopRecipe
from app.gamepad import DeviceSource, readout_markdown
from app.gate import MessageGate, allowed_hosts, install_hooks
from app.loop import ServedLoop
from app.ownership import ControlOwnership
from app.panel import MODE_LABELS, ClientControls, RecordingPanel, StatusPanel
from app.plots import plot_data
from app.scene import SceneView
from app.scope_monitor import CLICK_PATH, ScopeFeed
from app.seam import InputSeam
from app.watchdog import STOP_AFTER_S, LoopWatchdog
from hisar import commands as cmd
from hisar.arm import DEFAULT_ARM
from hisar.control.controller import DEFAULT_SOLVER
from hisar.simulation import SimulationOptions
from hisar.tasks import Mode
from hisar.teleop import DRAG_LOST, HOLD_LOST

log = logging.getLogger("hisar.demo")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
DEFAULT_RATE_HZ = 500.0
DEFAULT_SCENE_HZ = 30.0
# Readouts cost the page more than the scene at rest: each is a React re-render and a re-layout of the
# panel, and with software WebGL an idle page spent ~0.3 core on them at 8 Hz (status) and 4 Hz (plots).
# So they run at these rates while the arm moves, at a slow rate at rest (its figures, the loop's
# timings, change little then: at 1 Hz they still cost a SwiftShader page 0.1 of its 0.45 core idle),
# and at once when a setting, the recording or the pause changes. The plots stop once the motion has
# scrolled out of them (their traces are flat at rest).
STATUS_HZ = 4.0
STATUS_AT_REST_HZ = 0.2
PLOT_HZ = 4.0
DEVICE_HZ = 8.0  # the gamepad / 3D mouse readout: its axes live, at rest too
PLOT_TAIL_S = 3.0  # after the arm comes to rest, the plots go on this long (the traces come to zero)
REFUSAL_SHOWN_S = 6.0  # how long the last refusal stays in the status panel
NOTICE_REPEAT_S = 3.0  # the same notification is not shown again within this time
LOST_GRACE_S = 1.0  # a lost hold is told only if the page sends no hold or release for this long after
HOLD_ECHO_S = 0.1  # the dead-man's word reaches the publisher at most this late (a frame, the pipe)


MONITOR_RENDERS = ("server", "browser")


@dataclass(frozen=True)
class DemoConfig:
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    rate_hz: float = DEFAULT_RATE_HZ
    scene_hz: float = DEFAULT_SCENE_HZ
    solver: str = DEFAULT_SOLVER
    control_token: str | None = None  # if set, a browser must enter it before it may drive
    allowed_hosts: tuple[str, ...] = ()  # more names the page may be reached by (behind a proxy)
    watchdog_stop_s: float = STOP_AFTER_S  # no cycle for this long latches a protective stop (app.watchdog)
    record_dir: Path | None = Path("recordings")  # where the GUI's Record button writes sessions
    # The control loop in a process of its own (app.control_process); False: a thread in the server's.
    control_process: bool = True
    simulation: SimulationOptions = field(default_factory=SimulationOptions)  # port, noise, estimators (issue 13)
    arm: str = DEFAULT_ARM  # hisar.arm.ARMS: the paper's 7-axis arm or Section 5's 8-axis one
    input_devices: tuple[str, ...] = ()  # evdev paths of gamepads and 3D mice (app.gamepad); none: no readout
    monitor_render: str = "server"  # MONITOR_RENDERS: the scope monitor's image, by the server or each browser


def serve_loop(recipe: LoopRecipe, config: DemoConfig) -> ServedLoop:
    """The loop the server runs for ``recipe``: in its own process unless the config says otherwise.

    A damaged session or script file raises its format error here, before a process starts.
    """
    if not config.control_process:
        return recipe.build()
    recipe.check()
    return ControlProcess(recipe)


def build_loop(config: DemoConfig) -> ServedLoop:
    return serve_loop(LoopRecipe(config.rate_hz, config.solver, options=config.simulation, arm=config.arm), config)


class DemoServer:
    """Starts everything in :meth:`start`; :meth:`stop` shuts it down cleanly."""

    def __init__(self, config: DemoConfig, loop: ServedLoop | None = None, replay: bool = False) -> None:
        if config.monitor_render not in MONITOR_RENDERS:
            choices = ", ".join(MONITOR_RENDERS)
            raise ValueError(f"monitor render must be one of {choices}, got {config.monitor_render!r}")
        if not 1 <= config.scene_hz <= 120:
            raise ValueError(f"scene rate must be between 1 and 120 Hz, got {config.scene_hz}")
        self.config = config
        self.loop = loop or build_loop(config)
        self.clients: dict[int, ClientControls] = {}  # the controls of each connected browser
        # Connect and disconnect callbacks run concurrently on viser's pool, in either order: both
        # take this lock, and a disconnect that comes first leaves a mark so its connect is ignored.
        self._clients_lock = threading.RLock()
        self._left_early: set[int] = set()
        self._clients_left = False  # since the publisher last returned freed memory
        self._stop = threading.Event()
        self._publisher = threading.Thread(target=self._publish, name="hisar-scene-publisher", daemon=True)
        self.server: viser.ViserServer | None = None
        self.published_frames = 0
        self._refusal_shown_at = 0.0
        self._recent_notices: dict[str, float] = {}
        self._lost_holds: list[tuple[float, str]] = []  # (when read, text): lost holds not told yet
        self.replay = replay  # a replay's driver controls its timeline; the seam lets no command in
        if replay:  # the first browser sees the session from its beginning: it starts paused
            self.loop.prepare_replay()  # (before the loop starts: still one writer)
        self.ownership = ControlOwnership(config.control_token, on_change=self._control_changed)
        self.seam = InputSeam(self.loop, self.ownership, self.notify, replay=replay)
        self.gate: MessageGate | None = None
        self.scope_feed: ScopeFeed | None = None  # the scope monitor's image, rendered here (made in start)
        self.mode = Mode.TRANSLATE_GAZE  # what every panel shows (a device jogs in it); the loop's at start
        devices = config.input_devices
        self.devices = DeviceSource(devices, self.seam, lambda: self.mode) if devices else None
        self.watchdog = LoopWatchdog(
            self.loop, self._watchdog_state, self._loop_stalled, stop_after=config.watchdog_stop_s
        )

    @property
    def port(self) -> int:
        assert self.server is not None
        return self.server.get_port()

    def start(self) -> None:
        if self.config.host not in ("127.0.0.1", "localhost", "::1"):
            log.warning(
                "listening on %s: anyone who can reach this address can %s",
                self.config.host,
                "watch (driving needs the control token)" if self.config.control_token else "drive the robot",
            )
        self.loop.start()  # first: a control process tells the scene its geometry and port
        self.mode = Mode(self.loop.settings()["mode"])
        install_hooks()  # before viser starts listening: its handshake is checked from the first request
        self.gate = MessageGate(
            None,
            may_drive=self.ownership.may_drive,
            on_stop=self.seam.stop,
            notify=self.notify,
            on_watcher=self.seam.refuse_watcher,
            hosts=allowed_hosts(self.config.host, self.config.allowed_hosts),
        )
        if self.config.port:
            self.gate.install(self.config.port)
        self.server = viser.ViserServer(host=self.config.host, port=self.config.port, label="HISAR", verbose=False)
        self.gate.server = self.server
        self.gate.install(self.server.get_port())  # (viser moves to the next port if this one is taken)
        self.server.gui.configure_theme(control_width="large", show_share_button=False, brand_color=(40, 120, 200))
        self.server.initial_camera.position = (0.15, 1.55, -0.3)
        self.server.initial_camera.look_at = (-0.22, 0.3, -0.66)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        # The static scene is every browser's; the arm moves in each browser's own, at its own rate.
        self.scene = SceneView(self.server, self.loop.geometry, self.loop.port, shared_arm=False)
        if self.config.monitor_render == "server":  # one image through the scope for every browser's monitor
            self.scope_feed = ScopeFeed(self.scene.cavity, self.loop.geometry, MODE_LABELS.__getitem__)
        # A click on tissue centres it in the image (a driver's click; the seam refuses a watcher's).
        self.scene.on_tissue_click(lambda client_id, point: self.seam.submit(client_id, cmd.CentreOn(point)))
        self.gate.add_route(CLICK_PATH, self._monitor_clicked)  # and a click on the monitor's picture
        self.status = StatusPanel(self.server, self.loop, self.loop.geometry)
        self.recording_panel = RecordingPanel(self.server, self.loop, self.ownership, self.config.record_dir)
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)
        self._publisher.start()
        self.watchdog.start()
        if self.devices is not None:
            self.devices.start()
        gc.freeze()  # what start-up built lives as long as the server: later collections skip it (Stop's path too)

    def stop(self) -> None:
        self._stop.set()
        if self.devices is not None:
            self.devices.stop()  # first: its hold ends before the loop does
        self.watchdog.stop()
        if self.gate is not None:
            self.gate.uninstall()
        self.loop.stop()
        if self._publisher.is_alive():
            self._publisher.join(2.0)
        if self.scope_feed is not None:
            self.scope_feed.close()
        if self.server is not None:
            self.server.stop()

    # -- clients ----------------------------------------------------------------------------

    def _client_connected(self, client: viser.ClientHandle) -> None:
        client_id = client.client_id
        with self._clients_lock:
            if client_id in self._left_early:  # its disconnect ran first: it is gone
                self._left_early.discard(client_id)
                return
            self.ownership.connected(client_id)  # first: by the time its controls show, who drives is decided
            controls = ClientControls(
                client,
                self.loop,
                self.seam,
                self.gate,
                self._mode_changed,
                self.scene.arm_view(client),
                self.scope_feed,
            )
            if self.devices is not None:
                controls.add_device_readout()
            self.clients[client_id] = controls
            controls.show_control(self.ownership.driver)

    def _client_disconnected(self, client: viser.ClientHandle) -> None:
        client_id = client.client_id
        with self._clients_lock:
            controls = self.clients.pop(client_id, None)
            if controls is None:
                self._left_early.add(client_id)
            else:
                controls.close()
            self.ownership.disconnected(client_id)
        self._clients_left = True
        self.seam.forget(client_id)
        if self.gate is not None:
            self.gate.forget(client_id)

    def notify(self, client_id: int, title: str, text: str, color: str = "orange") -> None:
        """A notification in one browser (if it is still there)."""
        if self.server is None:
            return
        client = self.server.get_clients().get(client_id)
        if client is not None:
            client.add_notification(title, text, auto_close_seconds=4.0, color=color)

    def _watchdog_state(self, text: str) -> None:
        self.status.show_watchdog(text)

    def _loop_stalled(self, reason: str) -> None:
        assert self.server is not None
        for client in list(self.server.get_clients().values()):
            client.add_notification(
                "Control loop not running", f"{reason}: protective stop latched.", auto_close_seconds=8.0, color="red"
            )

    def _control_changed(self, previous: int | None, new: int | None) -> None:
        """Tell every browser who drives; a handover or the driver leaving stops the robot (dead-man)."""
        if previous is not None:
            why = "the driving browser left" if new is None else f"browser #{new} took control"
            self.loop.submit(cmd.Stop(why))
        with self._clients_lock:
            clients = list(self.clients.values())
        for controls in clients:
            controls.show_control(new)
        log.info("control: %s -> %s", previous, new)

    def _mode_changed(self, mode: Mode) -> None:
        self.mode = mode
        with self._clients_lock:
            clients = list(self.clients.values())
        for controls in clients:
            controls.show_mode(mode)

    # -- publisher --------------------------------------------------------------------------

    def _publish(self) -> None:
        period = 1.0 / self.config.scene_hz
        next_frame = time.perf_counter()
        last_status = last_plot = last_trim = last_motion = last_devices = 0.0
        last_q: bytes | None = None
        last_state: tuple[Any, ...] | None = None
        while not self._stop.is_set():
            self.loop.refresh()
            report = self.loop.latest
            if report is not None:
                q = report.cycle_report.q.tobytes()
                if q != last_q or report.motion != "idle":
                    last_motion, last_q = time.perf_counter(), q
                frame = self.scene.frame(report)
                if self.scope_feed is not None:
                    c = report.cycle_report.kinematics_after.poses["c"]
                    self.scope_feed.show(c, self.mode, q, report.instrument)
                with self._clients_lock:
                    clients = list(self.clients.values())
                for controls in clients:
                    controls.update(report, self.loop.geometry, frame)
                # Send the frame now rather than after viser's 1/60 s batching window: the gizmo-to-scene
                # latency p95 falls from 55 to 28 ms (bench/).
                self.server.flush()
                now = time.perf_counter()
                # What a person changes (a setting, the port model, the recording, the pause):
                state = (
                    self.loop.settings(),
                    report.cycle_report.plant.port_model,
                    self.loop.recording,
                    self.loop.paused,
                )
                if state != last_state:
                    last_state, last_status = state, 0.0  # shown at once, at rest too
                resting = now - last_motion > 1.0 / STATUS_HZ
                if now - last_status >= 1.0 / (STATUS_AT_REST_HZ if resting else STATUS_HZ):
                    self.status.update_text(report)
                    self.recording_panel.update(report)
                    last_status = now
                if now - last_devices >= 1.0 / DEVICE_HZ:
                    self._show_devices(clients)  # (sent only when it changes)
                    last_devices = now
                self._show_refusals()  # at once, at rest too: a refusal answers what the person just did
                if now - last_plot >= 1.0 / PLOT_HZ and now - last_motion <= PLOT_TAIL_S:
                    showing = [controls.plots for controls in clients if controls.plots.showing]
                    if showing:  # (made only for the browsers that show them)
                        data = plot_data(self.loop)
                        for plots in showing:
                            plots.show(data)
                    last_plot = now
                if self._clients_left and now - last_trim >= TRIM_INTERVAL_S:
                    self._clients_left = False
                    return_freed_memory()
                    last_trim = now
                self.published_frames += 1
            if not self.loop.running and self.loop.error is not None:
                log.error("control loop stopped: %r", self.loop.error)
                self._stop.set()
            next_frame += period
            delay = next_frame - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_frame = time.perf_counter()

    def _monitor_clicked(self, token: str, query: str) -> int:
        """A click on a monitor's picture (the image map's ``?x,y``; on viser's event loop): the tissue
        under it is centred, as a click on it in the scene is. The HTTP status: 204, the page stays."""
        with self._clients_lock:
            controls = next((c for c in self.clients.values() if secrets.compare_digest(c.monitor.token, token)), None)
        if controls is None:
            return 404
        try:
            x, y = (int(v) for v in query.split(","))
        except ValueError:
            return 400
        client_id = controls.client.client_id
        ray = controls.monitor.ray_at(x, y)
        point = self.scene.tissue_hit(*ray) if ray is not None else None
        if point is None:
            self.seam.notify(client_id, "Nothing to centre", "There is no tissue at that point of the image.")
        else:
            self.seam.submit(client_id, cmd.CentreOn(point))
        return 204

    def _show_devices(self, clients: list[ClientControls]) -> None:
        if self.devices is None:
            return
        readouts, driver = self.devices.readouts(), self.ownership.driver
        for controls in clients:
            controls.show_devices(readout_markdown(readouts, controls.client.client_id, driver))

    def _show_refusals(self) -> None:
        """Notify every browser of each new refusal; keep the last one in the status for a while.

        A lost hold (the dead-man stopped a jog or a drag) is told only if the page stays silent for
        LOST_GRACE_S more: a page that renders in software can stall a second between two hold
        messages, and its next hold or its release says it is there. The arm stopped at the dead-man
        either way; only the warning waits for the signal to be really lost.
        """
        now = time.monotonic()
        while True:
            try:
                _, text = self.loop.refusals.get_nowait()
            except queue.Empty:
                break
            if text in (HOLD_LOST, DRAG_LOST):
                self._lost_holds.append((now, text))
            else:
                self._show_refusal(text)
        still_lost = []
        for at, text in self._lost_holds:
            if self.seam.held_at > at - HOLD_ECHO_S:
                continue  # the page's hold or release came after all: it was late, not gone
            if now - at < LOST_GRACE_S:
                still_lost.append((at, text))
            else:
                self._show_refusal(text)
        self._lost_holds = still_lost
        if self._refusal_shown_at and time.perf_counter() - self._refusal_shown_at > REFUSAL_SHOWN_S:
            self.status.show_refusal("")
            self._refusal_shown_at = 0.0

    def _show_refusal(self, text: str) -> None:
        assert self.server is not None
        now = time.perf_counter()
        if now - self._recent_notices.get(text, -1e9) < NOTICE_REPEAT_S:
            return  # the same message again: the status panel already shows it
        self._recent_notices = {t: at for t, at in self._recent_notices.items() if now - at < NOTICE_REPEAT_S}
        self._recent_notices[text] = now
        title = "Motion stopped" if text in (HOLD_LOST, DRAG_LOST) else "Motion refused"  # a lost hold
        for client in list(self.server.get_clients().values()):
            client.add_notification(title, text, auto_close_seconds=4.0, color="orange")
        self.status.show_refusal(text)
        self._refusal_shown_at = time.perf_counter()

    @property
    def replaying(self) -> bool:
        """A replay in the browser stays up after its last cycle (the loop may have stopped)."""
        return self.replay and not self._stop.is_set()

    def wait(self) -> None:
        """Block until stopped (by :meth:`stop`, a signal handler, or a dead control loop)."""
        while not self._stop.wait(0.2):
            pass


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
TRIM_INTERVAL_S = 2.0  # after browsers leave, freed memory is returned at most this often


def print_ready(url: str) -> None:
    sys.stdout.write(f"HISAR demo ready at {url}\n")
    sys.stdout.flush()
