"""The demo server: the control loop, the viser scene and GUI, and the publisher that links them.

Threads: the control loop (fixed rate, single writer of robot state), the publisher (scene at
``scene_hz``, readouts slower), viser's own event loop and callback pool (GUI events, which only
enqueue commands).
"""

from __future__ import annotations

import logging
import queue
import secrets
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import viser

from app.control_process import ControlProcess, LoopRecipe, ServedLoop
from app.ownership import ControlOwnership
from app.panel import ClientSession, SessionPanel, StatusPanel
from app.scene import SceneView
from hisar import commands as cmd
from hisar.control.controller import DEFAULT_SOLVER
from hisar.tasks import Mode

log = logging.getLogger("hisar.demo")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
DEFAULT_RATE_HZ = 500.0
DEFAULT_SCENE_HZ = 30.0
STATUS_HZ = 8.0
PLOT_HZ = 4.0
REFUSAL_SHOWN_S = 6.0  # how long the last refusal stays in the status panel
NOTICE_REPEAT_S = 3.0  # the same notification is not shown again within this time


@dataclass(frozen=True)
class DemoConfig:
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    rate_hz: float = DEFAULT_RATE_HZ
    scene_hz: float = DEFAULT_SCENE_HZ
    solver: str = DEFAULT_SOLVER
    control_token: str | None = None  # if set, a browser must enter it before it may drive
    record_dir: Path | None = Path("recordings")  # where the GUI's Record button writes sessions
    # The control loop in a process of its own (app.control_process); False: a thread in the server's.
    control_process: bool = True


def serve_loop(recipe: LoopRecipe, config: DemoConfig) -> ServedLoop:
    """The loop the server runs for ``recipe``: in its own process unless the config says otherwise.

    A damaged session or script file raises its format error here, before a process starts.
    """
    if not config.control_process:
        return recipe.build()
    recipe.check()
    return ControlProcess(recipe)


def build_loop(config: DemoConfig) -> ServedLoop:
    return serve_loop(LoopRecipe(config.rate_hz, config.solver), config)


class DemoServer:
    """Starts everything in :meth:`start`; :meth:`stop` shuts it down cleanly."""

    def __init__(self, config: DemoConfig, loop: ServedLoop | None = None, replay: bool = False) -> None:
        if not 1 <= config.scene_hz <= 120:
            raise ValueError(f"scene rate must be between 1 and 120 Hz, got {config.scene_hz}")
        self.config = config
        self.loop = loop or build_loop(config)
        self.sessions: dict[int, ClientSession] = {}
        self._sessions_lock = threading.Lock()
        self._stop = threading.Event()
        self._publisher = threading.Thread(target=self._publish, name="hisar-scene-publisher", daemon=True)
        self.server: viser.ViserServer | None = None
        self.published_frames = 0
        self._refusal_shown_at = 0.0
        self._recent_notices: dict[str, float] = {}
        # A replay is watched, never driven: a token nobody knows.
        token = secrets.token_hex(16) if replay else config.control_token
        self.replay = replay
        if replay:  # the first browser sees the session from its beginning: it starts paused
            self.loop.prepare_replay()  # (before the loop starts: still one writer)
        self.ownership = ControlOwnership(token, on_change=self._control_changed)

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
        self.server = viser.ViserServer(host=self.config.host, port=self.config.port, label="HISAR", verbose=False)
        self.server.gui.configure_theme(control_width="large", show_share_button=False, brand_color=(40, 120, 200))
        self.server.initial_camera.position = (0.15, 1.55, -0.3)
        self.server.initial_camera.look_at = (-0.22, 0.3, -0.66)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.scene = SceneView(self.server, self.loop.geometry, self.loop.port)
        self.status = StatusPanel(self.server, self.loop, self.loop.geometry)
        self.session_panel = SessionPanel(self.server, self.loop, self.ownership, self.config.record_dir)
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)
        self._publisher.start()

    def stop(self) -> None:
        self._stop.set()
        self.loop.stop()
        if self._publisher.is_alive():
            self._publisher.join(2.0)
        if self.server is not None:
            self.server.stop()

    # -- clients ----------------------------------------------------------------------------

    def _client_connected(self, client: viser.ClientHandle) -> None:
        session = ClientSession(client, self.loop, self.ownership, self._mode_changed)
        with self._sessions_lock:
            self.sessions[client.client_id] = session
        session.show_control(self.ownership.driver)
        self.ownership.connected(client.client_id)

    def _client_disconnected(self, client: viser.ClientHandle) -> None:
        with self._sessions_lock:
            self.sessions.pop(client.client_id, None)
        self.ownership.disconnected(client.client_id)

    def _control_changed(self, previous: int | None, new: int | None) -> None:
        """Tell every browser who drives; a handover or the driver leaving stops the robot (dead-man)."""
        if previous is not None:
            why = "the driving browser left" if new is None else f"browser #{new} took control"
            self.loop.submit(cmd.Stop(why))
        with self._sessions_lock:
            sessions = list(self.sessions.values())
        for session in sessions:
            session.show_control(new)
        log.info("control: %s -> %s", previous, new)

    def _mode_changed(self, mode: Mode) -> None:
        with self._sessions_lock:
            sessions = list(self.sessions.values())
        for session in sessions:
            session.show_mode(mode)

    # -- publisher --------------------------------------------------------------------------

    def _publish(self) -> None:
        period = 1.0 / self.config.scene_hz
        next_frame = time.perf_counter()
        last_status = last_plot = 0.0
        while not self._stop.is_set():
            self.loop.refresh()
            report = self.loop.latest
            if report is not None:
                self.scene.update(report)
                with self._sessions_lock:
                    sessions = list(self.sessions.values())
                for session in sessions:
                    session.update(report, self.loop.geometry)
                # Send the frame now rather than after viser's 1/60 s batching window: the gizmo-to-scene
                # latency p95 falls from 55 to 28 ms (bench/).
                self.server.flush()
                now = time.perf_counter()
                if now - last_status >= 1.0 / STATUS_HZ:
                    self.status.update_text(report)
                    self.session_panel.update(report)
                    self._show_refusals()
                    last_status = now
                if now - last_plot >= 1.0 / PLOT_HZ:
                    self.status.update_plots()
                    last_plot = now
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

    def _show_refusals(self) -> None:
        """Notify every browser of each new refusal; keep the last one in the status for a while."""
        while True:
            try:
                _, text = self.loop.refusals.get_nowait()
            except queue.Empty:
                break
            assert self.server is not None
            now = time.perf_counter()
            if now - self._recent_notices.get(text, -1e9) < NOTICE_REPEAT_S:
                continue  # the same message again: the status panel already shows it
            self._recent_notices = {t: at for t, at in self._recent_notices.items() if now - at < NOTICE_REPEAT_S}
            self._recent_notices[text] = now
            for client in list(self.server.get_clients().values()):
                client.add_notification("Motion refused", text, auto_close_seconds=4.0, color="orange")
            self.status.show_refusal(text)
            self._refusal_shown_at = time.perf_counter()
        if self._refusal_shown_at and time.perf_counter() - self._refusal_shown_at > REFUSAL_SHOWN_S:
            self.status.show_refusal("")
            self._refusal_shown_at = 0.0

    @property
    def replaying(self) -> bool:
        """A replay in the browser stays up after its last cycle (the loop may have stopped)."""
        return self.replay and not self._stop.is_set()

    def wait(self) -> None:
        """Block until stopped (by :meth:`stop`, a signal handler, or a dead control loop)."""
        while not self._stop.wait(0.2):
            pass


def print_ready(url: str) -> None:
    sys.stdout.write(f"HISAR demo ready at {url}\n")
    sys.stdout.flush()
