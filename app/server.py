"""The demo server: the control loop, the viser scene and GUI, and the publisher that links them.

Threads: the control loop (fixed rate, single writer of robot state; by default in a process of
its own, app/loop/control_process.py), the publisher (app/panel/publisher.py: the scene at
``scene_hz``, readouts slower), viser's own event loop and callback pool (GUI events, which only
enqueue commands), the watchdog (app/edge/watchdog.py) and any input devices' reader.
"""

from __future__ import annotations

import base64
import gc
import logging
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import viser

from app.edge.delay import InjectedDelay
from app.edge.gate import MessageGate, allowed_hosts, install_hooks
from app.edge.latency import ECHO_PATH, Echoes
from app.edge.ownership import ControlOwnership
from app.edge.watchdog import STOP_AFTER_S, LoopWatchdog
from app.input.gamepad import DeviceSource
from app.input.seam import InputSeam
from app.loop.control_process import ControlProcess
from app.loop.rate import StartRateCheck
from app.loop.recipe import LoopRecipe
from app.loop.served import ServedLoop
from app.monitor.feed import ScopeFeed
from app.monitor.picture import CLICK_PATH
from app.panel.controls import ClientControls
from app.panel.labels import MODE_LABELS
from app.panel.notices import RefusalNotices
from app.panel.publisher import Publisher
from app.panel.session import RecordingPanel
from app.panel.status import StatusPanel
from app.panel.tissue_clicks import TissueClicks
from app.scene.overview import SceneView, drawn_anatomy
from hisar import commands as cmd
from hisar.arm import DEFAULT_ARM
from hisar.control.controller import DEFAULT_SOLVER
from hisar.simulation import SimulationOptions
from hisar.tasks import Mode

log = logging.getLogger("hisar.demo")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
DEFAULT_RATE_HZ = 500.0
DEFAULT_SCENE_HZ = 30.0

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
    watchdog_stop_s: float = STOP_AFTER_S  # no cycle for this long latches a protective stop (app.edge.watchdog)
    record_dir: Path | None = Path("recordings")  # where the GUI's Record button writes sessions
    # The control loop in a process of its own (app.loop.control_process); False: a thread in the server's.
    control_process: bool = True
    simulation: SimulationOptions = field(default_factory=SimulationOptions)  # port, noise, estimators (issue 13)
    arm: str = DEFAULT_ARM  # hisar.arm.ARMS: the paper's 7-axis arm or Section 5's 8-axis one
    input_devices: tuple[str, ...] = ()  # evdev paths of gamepads and 3D mice (app.input.gamepad); none: no readout
    monitor_render: str = "server"  # MONITOR_RENDERS: the scope monitor's image, by the server or each browser
    delay_s: float = 0.0  # --delay-ms: added each way to every browser's messages (app.edge.delay)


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
        self._commanded: set[int] = set()  # the browsers whose commands reached the loop
        self._stop = threading.Event()
        self.server: viser.ViserServer | None = None
        self.publisher: Publisher | None = None  # (made in start, with the scene and the panels)
        self.replay = replay  # a replay's driver controls its timeline; the seam lets no command in
        if replay:  # the first browser sees the session from its beginning: it starts paused
            self.loop.prepare_replay()  # (before the loop starts: still one writer)
        self.ownership = ControlOwnership(config.control_token, on_change=self._control_changed)
        self.seam = InputSeam(self.loop, self.ownership, self.notify, replay=replay)
        self.seam.on_input = self._input_passed  # each browser's latency meter (app.panel.latency)
        self.echoes = Echoes()  # the pages' latency echoes, each browser's to its meter
        self.delay = InjectedDelay(config.delay_s)  # (a bad delay is refused here, before anything starts)
        self.gate: MessageGate | None = None
        self._rate_check: StartRateCheck | None = None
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

    @property
    def published_frames(self) -> int:
        return self.publisher.published_frames if self.publisher is not None else 0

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
        # The patient the loop keeps clear of (--anatomy, a replay's): the scene and the monitor draw it.
        patient = drawn_anatomy(self.loop.settings())
        self.scene = SceneView(self.server, self.loop.geometry, self.loop.port, shared_arm=False, anatomy=patient)
        if self.config.monitor_render == "server":  # one image through the scope for every browser's monitor
            self.scope_feed = ScopeFeed(self.scene.cavity, self.loop.geometry, MODE_LABELS.__getitem__)
            self.scope_feed.on_picture = self._picture_made
        # A click on tissue centres it in the image (a driver's click; the seam refuses a watcher's).
        clicks = TissueClicks(self._clients_now, self.scene.tissue_hit, self.seam, self.ownership.may_drive)
        self.scene.on_tissue_click(clicks.tissue_clicked)
        self.gate.add_route(CLICK_PATH, clicks.monitor_clicked)  # and a click on the monitor's picture
        self.gate.add_route(ECHO_PATH, self.echoes)
        self.gate.delay = self.delay
        self.status = StatusPanel(self.server, self.loop, self.loop.geometry)
        self.recording_panel = RecordingPanel(self.server, self.loop, self.ownership, self.config.record_dir)
        notices = RefusalNotices(self.server, self.loop, self.seam, self.status)
        self.publisher = Publisher(
            self.server,
            self.loop,
            self.scene,
            self._clients_now,
            lambda: self.mode,
            (self.status, self.recording_panel, notices),
            self.scope_feed,
            self.devices,
            self.config.scene_hz,
            self._stop,
        )
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)
        self.publisher.start()
        self.watchdog.start()
        if self.devices is not None:
            self.devices.start()
        self._rate_check = StartRateCheck(self.loop, self.status.show_rate)  # the loop's first second, then
        gc.freeze()  # what start-up built lives as long as the server: later collections skip it (Stop's path too)

    def stop(self) -> None:
        self._stop.set()
        if self._rate_check is not None:
            self._rate_check.cancel()
        if self.devices is not None:
            self.devices.stop()  # first: its hold ends before the loop does
        self.watchdog.stop()
        if self.gate is not None:
            self.gate.uninstall()
        self.loop.stop()
        if self.publisher is not None:
            self.publisher.join(2.0)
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
                self.delay.seconds,
            )
            self.echoes.add(controls.monitor.token, controls.latency.meter)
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
                self.echoes.remove(controls.monitor.token)
            self.ownership.disconnected(client_id)
            self._commanded.discard(client_id)
        if self.publisher is not None:
            self.publisher.clients_left = True
        self.seam.forget(client_id)
        if self.gate is not None:
            self.gate.forget(client_id)

    def _picture_made(self, jpeg: str) -> None:
        """The monitor's new picture (base64 JPEG; the feed's thread) to an MCAP recording, the format
        that keeps pictures (as foxglove.CompressedImage on /scope/image)."""
        recording = self.loop.recording
        if recording is not None and recording.suffix == ".mcap":
            self.loop.record_picture(base64.b64decode(jpeg))

    def _input_passed(self, client_id: int, command: cmd.Command) -> None:
        """A command of ``client_id``'s reached the loop: its latency meter times what shows it."""
        self._commanded.add(client_id)
        controls = self.clients.get(client_id)  # (a device's source is no browser: none)
        if controls is not None:
            arrived = self.gate.arrived.get(client_id) if self.gate is not None else None
            controls.latency.input(command, arrived)

    def _clients_now(self) -> list[ClientControls]:
        with self._clients_lock:
            return list(self.clients.values())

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
        if previous is not None and new is None and self._left_without_a_word(previous):
            log.info("control: browser #%d left having sent nothing, the arm at rest: nothing to stop", previous)
        elif previous is not None:
            why = "the driving browser left" if new is None else f"browser #{new} took control"
            self.loop.submit(cmd.Stop(why))
        for controls in self._clients_now():
            controls.show_control(new)
        log.info("control: %s -> %s", previous, new)

    def _left_without_a_word(self, client_id: int) -> bool:
        """A driver that sent no command and leaves an arm at rest has nothing to stop: a page that
        reloads itself at its start (app/panel/resolution.py) must not greet the person with a latched
        stop. Any motion (a script's, a device's) or any command of its own, and its leaving stops."""
        latest = self.loop.latest
        return client_id not in self._commanded and latest is not None and latest.motion == "idle"

    def _mode_changed(self, mode: Mode) -> None:
        self.mode = mode
        for controls in self._clients_now():
            controls.show_mode(mode)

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
