"""One browser's controls: its folders, its keys and gizmos, its view decorations and scope monitor.

Every control only submits a command to the input seam; nothing here touches robot state. The
folders are their own modules (driving, motion, camera, weights, plots, the port switch); this
class builds them in the panel's order and shows each report in them (publisher thread).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import viser

from app.edge.gate import MessageGate
from app.input.device import BrowserInputs
from app.input.devices import BROWSER_DEVICES
from app.input.gizmo import GazeGizmo
from app.input.keyboard import key_table
from app.input.seam import InputSeam
from app.loop.served import ServedLoop
from app.monitor.feed import ScopeFeed
from app.monitor.scope_monitor import ScopeMonitor
from app.panel.camera import CameraFolder, SurgeonView
from app.panel.clearance_rows import tissue_distance_text
from app.panel.driving import DrivingFolder
from app.panel.labels import MODE_LABELS
from app.panel.latency import LatencyRow
from app.panel.motion import MotionFolders
from app.panel.nogo import NoGoFolder
from app.panel.plots import ClientPlots, plot_data
from app.panel.port_switch import PortSwitch
from app.panel.weights import WeightControls
from app.scene.arm_view import ArmFrame, ArmView
from app.scene.camera_pin import CameraPin
from app.scene.decorations import ViewDecorations
from app.scene.meshes import set_pose
from app.scene.nogo_view import regions_of
from hisar import commands as cmd
from hisar.modes import Mode
from hisar.port import PORT_MODELS
from hisar.teleop import TeleopReport
from hisar.weights import Weights


class ClientControls:
    """One browser: its controls, its gizmo at the gaze frame, and its surgeon's-view camera.

    Every control hands its command to the input seam (``seam``), which passes only the driver's;
    Stop works from every browser, like an emergency stop anyone in the room may press, and the
    message gate (``gate``) acts on it before any callback queue.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        loop: ServedLoop,
        seam: InputSeam,
        gate: MessageGate | None,
        on_mode: Callable[[Mode], None],
        arm: ArmView,
        scope_feed: ScopeFeed | None = None,
        delay_s: float = 0.0,
    ) -> None:
        self.client = client
        self.arm = arm  # this browser's own arm and live markers (app.scene.arm_view)
        self.loop = loop
        self.seam = seam
        self.ownership = seam.ownership
        self._lock = threading.Lock()
        self._last_q: bytes | None = None
        self.view = SurgeonView(client, loop.geometry)
        gui = client.gui
        settings = loop.settings()
        self.mode = Mode(settings["mode"])
        self.driving_folder = DrivingFolder(client, self.ownership, seam.replay)
        # Each element is known to the gate as soon as the page can see it: a message may follow at once.
        self._open_to_all(gate, self.driving_folder.take_control, self.driving_folder.token)  # nothing shared changes
        self.motion = MotionFolders(
            client, self._submit, lambda: seam.stop(client.client_id), gate, loop.settings, on_mode
        )
        with gui.add_folder("Simulation", order=1.5):
            model = loop.latest.cycle_report.plant.port_model if loop.latest is not None else PORT_MODELS[0]
            self.port_switch = PortSwitch(gui, self._submit, model)
        with gui.add_folder("Weights", order=1.6, expand_by_default=False):
            self.weights = WeightControls(
                gui,
                Weights.from_json(settings["weights"]),
                self._submit,
                self._notify,
            )
        self.no_go = NoGoFolder(client, self._submit, self._notify)  # the driver's no-go spheres (issue 22)
        self.camera = CameraFolder(client, self._set_surgeon_view, self._monitor_turned, self._light_overview)
        self._open_to_all(gate, *self.camera.handles)  # its own view
        with gui.add_folder("Keyboard", order=2.5, expand_by_default=False):
            gui.add_markdown(key_table(MODE_LABELS.__getitem__))
        self.plots = ClientPlots(gui, lambda: plot_data(loop))
        self._open_to_all(gate, self.plots.live)  # this browser's own view
        given = BrowserInputs(client, seam, gate, lambda: self.mode, on_mode, self._key_held)
        self.devices = {name: make(given) for name, make in BROWSER_DEVICES.items()}  # keys, the tip's gizmo...
        self.decorations = ViewDecorations(client, loop.geometry)
        self.monitor = ScopeMonitor(client, loop.geometry, self._swap, MODE_LABELS.__getitem__, scope_feed)
        self.gizmo = GazeGizmo(client, self._submit, self.mode)
        self.latency = LatencyRow(client, self.monitor.token, delay_s)  # (its own folder: app.panel.latency)
        self.monitor.latency = self.latency.meter  # the monitor's pictures carry its stamps
        self.device_text: viser.GuiMarkdownHandle | None = None

    @staticmethod
    def _open_to_all(gate: MessageGate | None, *handles: Any) -> None:
        if gate is not None:
            gate.open_to_all(*handles)

    @property
    def driving(self) -> bool:
        return self.ownership.may_drive(self.client.client_id)

    @property
    def surgeon_view(self) -> bool:
        """Whether this browser's main view is the scope's (the surgeon's view)."""
        return self.view.on

    @property
    def camera_pin(self) -> CameraPin:
        return self.view.pin

    def add_device_readout(self) -> None:
        """The gamepad / 3D mouse folder (app/input/gamepad.py), for a server that reads such a device."""
        with self.client.gui.add_folder("Gamepad / 3D mouse", order=2.6):
            self.device_text = self.client.gui.add_markdown("")

    def show_devices(self, text: str) -> None:
        """The device readout, sent only when it changed (the publisher calls this at ≤ 10 Hz)."""
        handle = self.device_text
        if handle is not None and handle.content != text:
            handle.content = text

    def _notify(self, title: str, text: str) -> None:
        """A refusal in this browser only (a value refused before it became a command)."""
        self.client.add_notification(title, text, auto_close_seconds=4.0, color="orange")

    def _submit(self, command: cmd.Command) -> bool:
        """Hand a command to the input seam (it passes only the driver's, and says why not)."""
        return self.seam.submit(self.client.client_id, command)

    # -- every browser is told (from any thread) -------------------------------------------

    def show_mode(self, mode: Mode) -> None:
        """Show the jog buttons and gizmo handles of ``mode`` (called for every browser)."""
        with self._lock:
            self.mode = mode
            self.motion.show_mode(mode)
            self.gizmo.show_mode(mode)

    def show_control(self, driver: int | None) -> None:
        """Who drives, and this browser's controls enabled or read-only (called for every browser)."""
        driving = driver == self.client.client_id
        robot = driving and not self.seam.replay  # a replay's driver has its timeline, not the robot
        with self._lock:
            self.driving_folder.show(driver)
            self.motion.enable(robot)
            self.port_switch.enable(robot)
            self.weights.enable(robot)
            self.no_go.enable(robot)
            self._show_gizmos(robot and not self.view.on)

    def _show_gizmos(self, shown: bool) -> None:
        self.gizmo.handle.visible = shown
        for device in self.devices.values():
            device.enable(shown)

    # -- callbacks (viser's threads) ---------------------------------------------------------

    def _key_held(self, held: bool) -> None:
        with self._lock:
            self.view.key_held(held)

    def _monitor_turned(self, on: bool) -> None:
        self.monitor.turn(on)

    def _light_overview(self, on: bool) -> None:
        self.arm.light = on

    def _swap(self) -> None:
        """The monitor's swap: the scope into the main view (the surgeon's view) or back."""
        on = not self.view.on
        self.camera.surgeon.value = on  # (its callback ignores a change made here)
        self._set_surgeon_view(on)

    def close(self) -> None:
        """The browser left."""
        self.monitor.close()
        for device in self.devices.values():
            device.close()

    def _set_surgeon_view(self, on: bool) -> None:
        with self._lock:
            self._last_q = None  # the next publish sends the camera and the decorations, at rest too
            if on and not self.view.on:
                self.view.enter(self.loop.latest)
                self.decorations.visible = False
                self._show_gizmos(False)
            elif not on and self.view.on:
                self.view.leave()
                self.decorations.visible = True
                self._show_gizmos(self.driving and not self.seam.replay)
            self.monitor.swapped(self.view.on)

    # -- publisher thread -------------------------------------------------------------------

    def update(self, report: TeleopReport, frame: ArmFrame) -> None:
        """Show ``report`` in this browser (publisher thread); ``frame``: its arm's poses (app.scene.arm_view)."""
        poses = report.cycle_report.kinematics_after.poses
        q = report.cycle_report.q.tobytes()
        for device in self.devices.values():
            device.show(report)  # (the second instrument moves while the arm rests)
        with self._lock:
            moved = q != self._last_q or self.gizmo.dragging
            self._last_q = q
            self.port_switch.show(report.cycle_report)
            self.motion.show_stopped(report.motion == "stopped")
            note = tissue_distance_text(report.tissue)  # the distance to tissue, in the overlay's caption
            self.monitor.show(self.view.monitor_view(poses["c"]), self.mode, q, note, regions_of(report))
            self.weights.in_force(self.loop.settings())  # another driver's, a replay's: every browser sees them
            # The overview: the arm, the view cone and the gizmo, at this browser's rate (a light one's is
            # slow); the surgeon's view follows the scope at every state.
            shown = self.arm.show(frame)
            if shown:
                self.latency.scene_sent()  # (its echo goes in this batch)
            if self.gizmo.snap or (shown and not self.gizmo.dragging):
                set_pose(self.gizmo.handle, poses["g"])
                self.gizmo.snap = False
            if shown:
                self.decorations.update(poses["c"], poses["g"])
            if self.view.on and moved:
                self.view.follow(poses["c"])
