"""The control panel: per-browser controls (mode, gizmo, jog, views, surgeon's view) and shared readouts.

Every control only submits a command to the loop's queue; nothing here touches robot state.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Coroutine, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import viser

from app import port_view
from app.arm_view import ArmFrame, ArmView
from app.camera_pin import CameraPin
from app.gate import MessageGate
from app.instrument_gizmo import InstrumentGizmo
from app.keyboard import KeyboardControls, key_table
from app.loop import LoopStats, ServedLoop
from app.meshes import set_pose
from app.ownership import ControlOwnership
from app.plots import ClientPlots, plot_data
from app.scope_monitor import ScopeFeed, ScopeMonitor, View, look_at_pose
from app.seam import InputSeam
from app.weights_panel import WeightControls
from hisar import commands as cmd
from hisar.geometry import Geometry
from hisar.modes import DOF_NAMES, Mode, ModeSpec, mode_spec
from hisar.monitor import InvariantMonitor
from hisar.port import PORT_MODELS
from hisar.session import default_recording_path
from hisar.teleop import TeleopReport
from hisar.transforms import quat_wxyz
from hisar.weights import Weights

# The UI's words per mode. The modes themselves (DOF, frame, jog directions, speeds) are the registry
# in hisar.modes; a registered mode missing here still gets its controls, labelled with its name.
_LABELS: dict[str, str] = {
    "translate-gaze": "Pan",
    "zoom-gaze": "Zoom",
    "rotate-view": "Rotate",
    "pivot-gaze": "Pivot",
}
_HELP: dict[str, str] = {
    "translate-gaze": "Pan (translate-gaze): move the gaze point across the image.",
    "zoom-gaze": "Zoom (zoom-gaze): move camera and gaze point along the line of sight.",
    "rotate-view": "Rotate view: turn the image about the line of sight (camera head, θ7).",
    "pivot-gaze": "Pivot (pivot-gaze): turn the line of sight about the gaze point. The port allows "
    "only part of it: the paper's least well tracked task.",
}
# Jog button labels per mode, by the direction names of its spec (ModeSpec.jog).
_JOG_LABELS: dict[str, dict[str, str]] = {
    "translate-gaze": {"left": "← Left", "right": "→ Right", "up": "↑ Up", "down": "↓ Down"},
    "zoom-gaze": {"in": "Zoom in", "out": "Zoom out"},
    "rotate-view": {"left": "↺ Rotate left", "right": "↻ Rotate right"},
    "pivot-gaze": {"up": "Pivot ↑", "down": "Pivot ↓", "left": "Pivot ←", "right": "Pivot →"},
}
_V = TypeVar("_V")


class _PerMode(Mapping[Mode, _V]):
    """A table with an entry for every registered mode, read live: ``given`` by name, else ``default``."""

    def __init__(self, given: Mapping[str, _V], default: Callable[[ModeSpec], _V]) -> None:
        self._given = given
        self._default = default

    def __getitem__(self, mode: Mode | str) -> _V:
        try:
            spec = mode_spec(mode)
        except ValueError:
            raise KeyError(mode) from None
        return self._given[spec.name] if spec.name in self._given else self._default(spec)

    def __iter__(self) -> Iterator[Mode]:
        return iter(Mode)

    def __len__(self) -> int:
        return len(Mode)


def _jog_buttons(spec: ModeSpec) -> tuple[tuple[str, tuple[float, ...]], ...]:
    labels = _JOG_LABELS.get(spec.name, {})
    return tuple((labels.get(name, f"{MODE_LABELS[spec.name]} {name}"), d) for name, d in spec.jog.items())


def _gizmo_handles(spec: ModeSpec) -> tuple[tuple[bool, bool, bool], bool]:
    """The gizmo's handles for a mode: the axes of its DOF, and rotation rings if it turns."""
    axes = {d % 3 for d in spec.dofs}
    return (0 in axes, 1 in axes, 2 in axes), not spec.linear


MODE_LABELS: Mapping[Mode, str] = _PerMode(_LABELS, lambda spec: spec.name)
MODE_HELP: Mapping[Mode, str] = _PerMode(
    _HELP, lambda spec: f"{spec.name}: moves {', '.join(DOF_NAMES[d] for d in spec.dofs)} of the {spec.frame} frame."
)
# Jog buttons per mode: label and direction.
JOG_BUTTONS: Mapping[Mode, tuple[tuple[str, tuple[float, ...]], ...]] = _PerMode({}, _jog_buttons)
# Which handles of the gizmo each mode offers: (translation axes, rotations enabled).
GIZMO_AXES: Mapping[Mode, tuple[tuple[bool, bool, bool], bool]] = _PerMode({}, _gizmo_handles)
SPEED_MIN = 10  # %
HOLD_HZ = 10.0  # hold-to-move messages per second (the browser caps GUI messages at ~20 Hz)
CLICK_REPEATS = 2  # a press moves on only from this repeat of its hold (200 ms pressed, in the page's time)
PRESS_GAP_S = 0.4  # holds this far apart belong to two presses (the first one's release never came)


# viser draws its canvas at the screen's pixel ratio (stepping down to 0.75 of it when slow) unless
# the page's URL fixes it. A page that renders WebGL in software pays for every pixel of every frame:
# at half resolution (bench.page_cost, 1280x720, a 2-core VM) its idle page cost 0.10-0.20 core instead
# of 0.29-0.41, and it showed the scope monitor's pictures 3.5-6.2 times a second instead of 2.2-2.4.
# The server cannot set a page's pixel ratio, so the person picks it with a link.
RESOLUTION_LINKS = (
    "**Resolution:** [full](./) · [half](./?fixedDpr=0.5), for a browser that draws 3D without a GPU "
    "(a VM, a remote desktop): smoother, and the monitor's picture comes more often."
)


class _Press:
    """Counts one button's hold messages in the current press (see ClientControls._press)."""

    def __init__(self) -> None:
        self.count = 0
        self.last = -1e9

    def hold(self, now: float) -> int:
        """A hold message arrived at ``now`` (s, monotonic); return how many this press has had."""
        self.count = 1 if now - self.last > PRESS_GAP_S else self.count + 1
        self.last = now
        return self.count

    def release(self) -> None:
        self.count, self.last = 0, -1e9


MASK = "•"  # what the token field shows for each character typed
KEY_CAMERA_SETTLE_S = 5.0  # after a jog key's release, the camera stays held until the page reports it back, or this


def unmask(secret: str, shown: str) -> str:
    """The token after an edit of its masked field: leading bullets stand for the characters kept."""
    kept = len(shown) - len(shown.lstrip(MASK))
    return secret[:kept] + shown[kept:].replace(MASK, "")


@dataclass
class SavedCamera:
    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov: float


GAZE_COLOR = (60, 140, 255)


class ViewDecorations:
    """One browser's view cone, optical axis and gaze frame (hidden in that browser's surgeon's view)."""

    def __init__(self, client: viser.ClientHandle, geometry: Geometry) -> None:
        scene = client.scene
        self.cone = scene.add_camera_frustum(
            "/view/cone",
            fov=geometry.angle_of_view,
            aspect=4 / 3,
            scale=geometry.gaze_distance * 0.9,
            color=GAZE_COLOR,
            thickness=0.0012,
        )
        self.axis = scene.add_line_segments(
            "/view/optical_axis", np.zeros((1, 2, 3)), colors=GAZE_COLOR, thickness=0.001
        )
        self.gaze = scene.add_frame(
            "/view/gaze", axes_length=0.018, axes_radius=0.0012, origin_radius=0.003, origin_color=GAZE_COLOR
        )
        self._visible = True

    @property
    def visible(self) -> bool:
        return self._visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self._visible = value
        for handle in (self.cone, self.axis, self.gaze):
            handle.visible = value

    def update(self, c: np.ndarray, g: np.ndarray) -> None:
        if not self._visible:
            return
        set_pose(self.cone, c)
        set_pose(self.gaze, g)
        self.axis.points = np.array([[c[:3, 3], g[:3, 3]]])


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
    ) -> None:
        self.client = client
        self.arm = arm  # this browser's own arm and live markers (app.arm_view)
        self.loop = loop
        self.seam = seam
        self.ownership = seam.ownership
        self._on_mode = on_mode
        self._token = ""  # what was typed in the masked token field
        self.dragging = False
        self.surgeon_view = False
        self._saved_camera: SavedCamera | None = None
        self._lock = threading.Lock()
        self._shown_driving: bool | None = None
        self._shown_stopped: bool | None = None
        self._last_q: bytes | None = None
        self._snap_gizmo = True  # put the gizmo back on the gaze frame at the next publish
        self.camera_pin = CameraPin(client)  # the surgeon's view: viser's own camera moves are undone
        gui = client.gui
        settings = loop.settings()
        self.mode = Mode(settings["mode"])
        with gui.add_folder("Control", order=-1):
            self.control_text = gui.add_markdown("")
            self.token = gui.add_text("Control token", initial_value="", visible=self.ownership.token is not None)
            self.token.on_update(self._token_typed)
            self.take_control = gui.add_button(
                "Take control" if not seam.replay else "Take control of the replay", icon=viser.Icon.STEERING_WHEEL
            )
            self.take_control.on_click(self._take_control)
        # Each element is known to the gate as soon as the page can see it: a message may follow at once.
        self._open_to_all(gate, self.take_control, self.token)  # nothing shared changes
        with gui.add_folder("View mode", order=0):
            self.mode_buttons = gui.add_button_group("Mode", [MODE_LABELS[m] for m in Mode])
            self.mode_help = gui.add_markdown(MODE_HELP[self.mode])
            self.mode_buttons.on_click(self._mode_clicked)
            self.jog: dict[Mode, list[viser.GuiButtonHandle]] = {}
            for mode, buttons in JOG_BUTTONS.items():
                self.jog[mode] = []
                for label, direction in buttons:
                    button = gui.add_button(
                        label, visible=mode is self.mode, hint="Hold to move; click for a small step"
                    )
                    hold, release = self._press(direction)
                    button.on_hold(hold, callback_hz=HOLD_HZ)
                    button.on_click(release)
                    self.jog[mode].append(button)
            self.speed = gui.add_slider(
                "Speed (%)", min=SPEED_MIN, max=100, step=5, initial_value=round(settings["speed_fraction"] * 100)
            )
            self.speed.on_update(self._speed_changed)
        with gui.add_folder("Motion", order=1):
            stop = gui.add_button("Stop", color="red", icon=viser.Icon.PLAYER_STOP)
            stop.on_click(lambda _: seam.stop(self.client.client_id))  # where no gate acts on it first
            if gate is not None:
                gate.stop_button(stop)
            self.resume = gui.add_button("Resume", color="green", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.resume.on_click(lambda _: self._submit(cmd.Resume()))
            self.home = gui.add_button("Home", icon=viser.Icon.HOME)
            self.home.on_click(lambda _: self._submit(cmd.Home()))
            self.horizon = gui.add_checkbox("Keep horizon upright (θ7)", initial_value=settings["horizon"])
            self.horizon.on_update(self._horizon_changed)
            store = gui.add_button_group("Store view", ["1", "2", "3"])
            store.on_click(lambda ev: self._submit(cmd.StoreView(int(ev.target.value))))
            goto = gui.add_button_group("Go to view", ["1", "2", "3"])
            goto.on_click(lambda ev: self._submit(cmd.GoToView(int(ev.target.value))))
        with gui.add_folder("Simulation", order=1.5):
            model = loop.latest.cycle_report.plant.port_model if loop.latest is not None else PORT_MODELS[0]
            self.port_switch = port_view.PortSwitch(gui, self._submit, model)
        with gui.add_folder("Weights", order=1.6, expand_by_default=False):
            self.weights = WeightControls(
                gui,
                Weights.from_json(settings["weights"]),
                self._submit,
                lambda title, text: client.add_notification(title, text, auto_close_seconds=4.0, color="orange"),
            )
        with gui.add_folder("Camera", order=2):
            self.surgeon = gui.add_checkbox("Surgeon's view (through the scope)", initial_value=False)
            self.surgeon.on_update(self._surgeon_toggled)
            self.monitor_on = gui.add_checkbox(
                "Scope monitor", initial_value=True, hint="The image through the scope, in a panel of its own"
            )
            self.shadows = gui.add_checkbox(
                "Shadows", initial_value=False, hint="A depth cue; costly where the browser renders WebGL in software"
            )
            self.shadows.on_update(self._shadows_toggled)
            self.light_overview = gui.add_checkbox(
                "Light overview",
                initial_value=False,
                hint="The arm moves once a second in the overview (at rest, where it stopped): a browser without "
                "a GPU then has the time to show the scope monitor's pictures as they come",
            )
            self.light_overview.on_update(self._light_overview_toggled)
            gui.add_markdown(RESOLUTION_LINKS)
            self.monitor_on.on_update(self._monitor_toggled)
        self._open_to_all(gate, self.surgeon, self.monitor_on, self.shadows, self.light_overview)  # its own view
        with gui.add_folder("Keyboard", order=2.5, expand_by_default=False):
            gui.add_markdown(key_table(MODE_LABELS.__getitem__))
        self.plots = ClientPlots(gui, lambda: plot_data(loop))
        self._open_to_all(gate, self.plots.live)  # this browser's own view
        self.keyboard = KeyboardControls(client, seam, gate, lambda: self.mode, on_mode, self._key_held)
        self.decorations = ViewDecorations(client, loop.geometry)
        self.monitor = ScopeMonitor(client, loop.geometry, self._swap, MODE_LABELS.__getitem__, scope_feed)
        axes, rotations = GIZMO_AXES[self.mode]
        self.gizmo = client.scene.add_transform_controls(
            "/gizmo",
            scale=0.05,
            line_width=2.0,
            active_axes=axes,
            disable_rotations=not rotations,
            disable_sliders=True,
            depth_test=False,
            visible=False,
        )
        self.gizmo.on_update(self._gizmo_moved)
        self.instrument_gizmo = InstrumentGizmo(client, self._submit)  # the second instrument's tip

    @staticmethod
    def _open_to_all(gate: MessageGate | None, *handles: Any) -> None:
        if gate is not None:
            gate.open_to_all(*handles)

    @property
    def driving(self) -> bool:
        return self.ownership.may_drive(self.client.client_id)

    def add_device_readout(self) -> None:
        """The gamepad / 3D mouse folder (app/gamepad.py), for a server that reads such a device."""
        with self.client.gui.add_folder("Gamepad / 3D mouse", order=2.6):
            self.device_text: viser.GuiMarkdownHandle | None = self.client.gui.add_markdown("")

    def show_devices(self, text: str) -> None:
        """The device readout, sent only when it changed (the publisher calls this at ≤ 10 Hz)."""
        handle = getattr(self, "device_text", None)
        if handle is not None and handle.content != text:
            handle.content = text

    def _submit(self, command: cmd.Command) -> bool:
        """Hand a command to the input seam (it passes only the driver's, and says why not)."""
        return self.seam.submit(self.client.client_id, command)

    # -- callbacks (viser's thread pool) ----------------------------------------------------

    def _token_typed(self, event: viser.GuiEvent) -> None:
        """Keep what was typed here and show bullets: the token never stays readable on screen."""
        shown = self.token.value
        self._token = unmask(self._token, shown)
        if shown != MASK * len(self._token):
            self.token.value = MASK * len(self._token)

    def _take_control(self, _: viser.GuiEvent) -> None:
        token = self._token if self.ownership.token is not None else None
        refusal = self.ownership.request(self.client.client_id, token)
        if refusal:
            self.client.add_notification("Control refused", refusal, auto_close_seconds=4.0, color="red")

    def _mode_clicked(self, event: viser.GuiEvent) -> None:
        mode = next(m for m, label in MODE_LABELS.items() if label == event.target.value)
        if self._submit(cmd.SetMode(mode)):
            self._on_mode(mode)

    def show_mode(self, mode: Mode) -> None:
        """Show the jog buttons and gizmo handles of ``mode`` (called for every browser)."""
        with self._lock:
            self.mode = mode
            self.mode_help.content = MODE_HELP[mode]
            for m, buttons in self.jog.items():
                for button in buttons:
                    button.visible = m is mode
            axes, rotations = GIZMO_AXES[mode]
            self.gizmo.active_axes = axes
            self.gizmo.disable_rotations = not rotations

    def show_control(self, driver: int | None) -> None:
        """Who drives, and this browser's controls enabled or read-only (called for every browser)."""
        driving = driver == self.client.client_id
        robot = driving and not self.seam.replay  # a replay's driver has its timeline, not the robot
        with self._lock:
            if driving and self.seam.replay:
                text = "**You control the replay.** Other browsers watch."
            elif driving:
                text = "**You drive.** Other browsers watch."
            elif driver is None:
                text = "**Nobody drives.** " + (
                    "Enter the control token, then Take control." if self.ownership.token else "Take control to drive."
                )
            else:
                text = f"**Watching:** browser #{driver} drives."
            self.control_text.content = text
            self.take_control.disabled = driving
            for buttons in self.jog.values():
                for button in buttons:
                    button.disabled = not robot
            self.home.disabled = not robot
            self.speed.disabled = not robot
            self.horizon.disabled = not robot
            self.port_switch.enable(robot)
            self.weights.enable(robot)
            self.gizmo.visible = robot and not self.surgeon_view
            self.instrument_gizmo.show(robot and not self.surgeon_view)
            self._shown_driving = driving

    # A button's holds and its click (the release), and the gizmo's start, updates and end, must reach
    # the loop in the order the browser sent them. viser runs a plain callback on its thread pool,
    # where a release could overtake the hold before it (the jog then started after its release and
    # ran into the dead-man: "the hold signal stopped arriving" after every click); a coroutine it
    # awaits on its event loop, in message order. These only hand a command to the seam.
    #
    # A press is a click until it is held: its first hold message is a step (a hold and a release at
    # once, as a key's first keydown), and motion goes on only from the CLICK_REPEATS-th repeat. The
    # page sends that first hold at once on pointer-down, but the release (viser's click) waits at
    # least its 50 ms GUI throttle, longer on a page busy rendering: a Rotate click released late
    # moved 3.5 click steps. The repeats are counted in the page's time, so a late release no longer
    # moves the arm.

    def _press(
        self, direction: tuple[float, ...]
    ) -> tuple[
        Callable[[viser.GuiEvent], Coroutine[Any, Any, None]], Callable[[viser.GuiEvent], Coroutine[Any, Any, None]]
    ]:
        """One jog button's hold and release (its click) handlers."""
        press = _Press()

        async def hold(_: viser.GuiEvent) -> None:
            count = press.hold(time.monotonic())
            if count == 1:
                if self._submit(cmd.Jog(direction, "hold")):
                    self._submit(cmd.Jog(direction, "release"))
            elif count > CLICK_REPEATS:
                self._submit(cmd.Jog(direction, "hold"))

        async def release(_: viser.GuiEvent) -> None:
            press.release()
            self._submit(cmd.Jog(direction, "release"))

        return hold, release

    def _key_held(self, held: bool) -> None:
        """A jog key went down or up: viser's camera keys overlap ours, so the camera stays put meanwhile."""
        with self._lock:
            if self.surgeon_view:
                return  # pinned to the scope already
            if held:
                self.camera_pin.hold_here()
            else:
                self.camera_pin.release(settle_s=KEY_CAMERA_SETTLE_S)

    def _speed_changed(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        value = float(self.speed.value)
        in_range = bool(np.isfinite(value)) and SPEED_MIN <= value <= 100
        if in_range and self._submit(cmd.SetSpeed(value / 100.0)):
            return
        if not in_range:
            self.client.add_notification(
                "Speed refused", f"{value} is outside {SPEED_MIN}–100 %", auto_close_seconds=4.0, color="orange"
            )
        self.speed.value = round(self.loop.settings()["speed_fraction"] * 100)  # show what is in force

    def _horizon_changed(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        if not self._submit(cmd.SetHorizon(bool(self.horizon.value))):
            self.horizon.value = self.loop.settings()["horizon"]

    async def _gizmo_moved(self, event: viser.TransformControlsEvent) -> None:
        self.dragging = event.phase != "end"
        if not self.dragging:
            self._snap_gizmo = True  # released: back to the actual gaze pose, moved or not
        self._submit(cmd.GizmoTarget(tuple(self.gizmo.position), tuple(self.gizmo.wxyz), event.phase))

    def _surgeon_toggled(self, event: viser.GuiEvent) -> None:
        if event.client is not None:
            self._set_surgeon_view(bool(self.surgeon.value))

    def _light_overview_toggled(self, event: viser.GuiEvent) -> None:
        self.arm.light = bool(self.light_overview.value)

    def _shadows_toggled(self, event: viser.GuiEvent) -> None:
        self.client.scene.configure_default_lights(enabled=True, cast_shadow=bool(self.shadows.value))

    def _monitor_toggled(self, event: viser.GuiEvent) -> None:
        self.monitor.turn(bool(self.monitor_on.value))

    def _swap(self) -> None:
        """The monitor's swap: the scope into the main view (the surgeon's view) or back."""
        on = not self.surgeon_view
        self.surgeon.value = on  # (its callback ignores a change made here)
        self._set_surgeon_view(on)

    def close(self) -> None:
        """The browser left."""
        self.monitor.close()

    def _set_surgeon_view(self, on: bool) -> None:
        camera = self.client.camera
        with self._lock:
            self._last_q = None  # the next publish sends the camera and the decorations, at rest too
            if on and not self.surgeon_view:
                self._saved_camera = SavedCamera(
                    np.array(camera.position), np.array(camera.look_at), np.array(camera.up_direction), camera.fov
                )
                self.surgeon_view = True
                self.decorations.visible = False
                self.gizmo.visible = False
                self.instrument_gizmo.show(False)
                camera.near = 0.002  # the default near plane would clip tissue close to the lens
                camera.fov = self.loop.geometry.angle_of_view
                report = self.loop.latest
                if report is not None:  # pinned at rest too, from this moment (the publisher keeps it on c)
                    c = report.cycle_report.kinematics_after.poses["c"]
                    self.camera_pin.hold(c[:3, 3], quat_wxyz(c[:3, :3]))
            elif not on and self.surgeon_view:
                self.surgeon_view = False
                self.camera_pin.release()
                self.decorations.visible = True
                self.gizmo.visible = self.driving and not self.seam.replay
                self.instrument_gizmo.show(self.driving and not self.seam.replay)
                saved = self._saved_camera
                if saved is not None:
                    with self.client.atomic():
                        camera.position = saved.position
                        camera.look_at = saved.look_at  # after position: the position setter moves look_at
                        camera.up_direction = saved.up
                        camera.fov = saved.fov
            self.monitor.swapped(self.surgeon_view)

    # -- publisher thread -------------------------------------------------------------------

    def _monitor_view(self, c: np.ndarray, geometry: Geometry) -> View:
        """The scope's view; swapped (the surgeon's view in the main view), the overview camera."""
        saved = self._saved_camera
        if self.surgeon_view and saved is not None:
            return View(look_at_pose(saved.position, saved.look_at, saved.up), saved.fov, scope=False)
        return View(c, geometry.angle_of_view, scope=True)

    def update(self, report: TeleopReport, geometry: Geometry, frame: ArmFrame) -> None:
        """Show ``report`` in this browser (publisher thread); ``frame``: its arm's poses (app.arm_view)."""
        poses = report.cycle_report.kinematics_after.poses
        q = report.cycle_report.q.tobytes()
        self.instrument_gizmo.update(report.instrument)  # (it moves while the arm rests)
        with self._lock:
            moved = q != self._last_q or self.dragging
            self._last_q = q
            self.port_switch.show(report.cycle_report)
            stopped = report.motion == "stopped"
            if stopped != self._shown_stopped:
                self.resume.disabled = not stopped
                self._shown_stopped = stopped
            self.monitor.show(self._monitor_view(poses["c"], geometry), self.mode, q)
            self.weights.in_force(self.loop.settings())  # another driver's, a replay's: every browser sees them
            # The overview: the arm, the view cone and the gizmo, at this browser's rate (a light one's is
            # slow); the surgeon's view follows the scope at every state.
            shown = self.arm.show(frame)
            if self._snap_gizmo or (shown and not self.dragging):
                set_pose(self.gizmo, poses["g"])
                self._snap_gizmo = False
            if shown:
                self.decorations.update(poses["c"], poses["g"])
            if self.surgeon_view and moved:  # both OpenCV: +z forward, +y down
                self.camera_pin.hold(poses["c"][:3, 3], quat_wxyz(poses["c"][:3, :3]))


def _qp_times(stats: LoopStats) -> str:
    if not np.isfinite(stats.qp_median):
        return "none lately (at rest the arm holds without a QP)"
    return f"{stats.qp_median * 1e6:.0f} µs median, {stats.qp_p99 * 1e6:.0f} µs p99"


def _overruns(stats: LoopStats) -> str:
    """The count and the share of all cycles: a count alone grows with uptime and alarms for nothing."""
    share = 100.0 * stats.overruns / stats.cycles if stats.cycles else 0.0
    return f"{stats.overruns} overruns ({share:.2g} % of {stats.cycles} cycles)"


def _bar(value: float, low: float, high: float, width: int = 12) -> str:
    filled = round(float(np.clip((value - low) / (high - low), 0, 1) * (width - 1)))
    return "".join("●" if i == filled else "·" for i in range(width))


def _invariants(monitor: InvariantMonitor | None) -> str:
    if monitor is None:
        return "not checked"
    if monitor.broken:
        return "⚠ " + "; ".join(monitor.broken)
    return f"all held, {monitor.steps} cycles checked"


def status_markdown(
    report: TeleopReport,
    stats: LoopStats,
    geometry: Geometry,
    nominal_hz: float,
    monitor: InvariantMonitor | None,
    priority: str,
    weights: Weights | None = None,
) -> str:
    cycle = report.cycle_report
    lam_hat, lam_true = cycle.estimator.lambda_hat, cycle.plant.lambda_true
    lines = [
        f"**Mode** {MODE_LABELS[report.mode]} · **motion** {report.motion}",
        "",
        "| | |",
        "|---|---|",
        f"| rate | {stats.rate_hz:.0f} Hz of {nominal_hz:.0f}, {_overruns(stats)} |",
        f"| scheduling | {priority} |",
        f"| cycle | {stats.cycle_median * 1e6:.0f} µs median, {stats.cycle_p99 * 1e6:.0f} µs p99 |",
        f"| QP solve | {_qp_times(stats)} |",
        f"| QP status | {cycle.qp.status} |",
        *([f"| weights | {weights.describe()} |"] if weights is not None else []),
        f"| port ↔ axis | {cycle.plant.port_distance * 1e9:.2f} nm |",
        f"| λ̂ / λ | {lam_hat * 1e3:.1f} / {lam_true * 1e3:.1f} mm (error {abs(lam_hat - lam_true) * 1e3:.2f} mm) |",
        *port_view.status_rows(cycle),
        f"| singularity | wrist {report.singularity_distance * 1e3:.0f} mm from the torso axis |",
        f"| invariants | {_invariants(monitor)} |",
        "",
        "| joint | angle | range |",
        "|---|---|---|",
    ]
    q = cycle.q
    arm = geometry.arm_spec  # 7 or 8 joints
    for i, name in enumerate(arm.joint_names):
        lo, hi = np.rad2deg(geometry.q_min[i]), np.rad2deg(geometry.q_max[i])
        tag = " *(passive)*" if i in arm.passive_joints else ""
        lines.append(
            f"| {arm.symbols[i]} {name}{tag} | {np.rad2deg(q[i]):6.1f}° "
            f"| {lo:.0f}° {_bar(np.rad2deg(q[i]), lo, hi)} {hi:.0f}° |"
        )
    if report.motion == "stopped":
        lines += ["", f"**Stopped** ({report.stopped}): the driver must press Resume."]
    if report.blocked_by:
        lines += ["", f"**Blocked:** {', '.join(report.blocked_by)}"]
    return "\n".join(lines)


class StatusPanel:
    """Shared readouts: the status table, the last refusal, the watchdog's alarm (the plots: app/plots.py)."""

    def __init__(self, server: viser.ViserServer, loop: ServedLoop, geometry: Geometry) -> None:
        self.loop = loop
        self.geometry = geometry
        gui = server.gui
        with gui.add_folder("Status", order=3):
            self.alarm = gui.add_markdown("")  # the watchdog's: set from its thread, at once
            self.refusal = gui.add_markdown("")
            self.text = gui.add_markdown("starting…")

    def show_watchdog(self, text: str) -> None:
        self.alarm.content = text

    def show_refusal(self, text: str) -> None:
        self.refusal.content = f"⚠ **{text}**" if text else ""

    def update_text(self, report: TeleopReport) -> None:
        loop = self.loop
        weights = loop.settings().get("weights")
        self.text.content = status_markdown(
            report,
            loop.stats(),
            self.geometry,
            loop.rate_hz,
            loop.monitor,
            loop.priority,
            Weights.from_json(weights) if weights is not None else None,
        )


REPLAY_SPEEDS = {"0.25×": 0.25, "0.5×": 0.5, "1×": 1.0, "2×": 2.0, "4×": 4.0}


class RecordingPanel:
    """The shared recorder: Record / Stop recording, or during a replay its timeline."""

    def __init__(
        self, server: viser.ViserServer, loop: ServedLoop, ownership: ControlOwnership, record_dir: Path | None
    ) -> None:
        self.loop = loop
        self.ownership = ownership
        self.record_dir = record_dir
        gui = server.gui
        self.replay_length = loop.replay_length
        self._shown_paused: bool | None = True
        with gui.add_folder("Session", order=12, expand_by_default=self.replay_length is not None):
            self.text = gui.add_markdown("")
            if self.replay_length is not None:
                self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
                self.play.on_click(self._toggle_play)
                self.speed = gui.add_dropdown("Replay speed", list(REPLAY_SPEEDS), initial_value="1×")
                self.speed.on_update(self._speed_chosen)
                self.progress = gui.add_progress_bar(0.0)
            else:
                self.record = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD, color="red")
                self.record.on_click(self._toggle_record)

    def _may_control(self, event: viser.GuiEvent, what: str) -> bool:
        """Only the driving browser controls the replay and the recorder (the gate checks it first)."""
        if event.client is not None and self.ownership.may_drive(event.client.client_id):
            return True
        if event.client is not None:
            event.client.add_notification(f"{what} refused", f"Only the driving browser may {what.lower()}.")
        return False

    def _speed_chosen(self, event: viser.GuiEvent) -> None:
        speed = REPLAY_SPEEDS.get(self.speed.value)
        if speed is None or not self._may_control(event, "Replay speed"):
            self.speed.value = next(k for k, v in REPLAY_SPEEDS.items() if v == self.loop.speed)
            return
        self.loop.speed = speed

    def _toggle_play(self, event: viser.GuiEvent) -> None:
        if not self._may_control(event, "Play"):
            return
        if self.loop.source_finished:
            return  # at the end; restart the server to watch again
        self.loop.paused = not self.loop.paused
        self._show_paused(self.loop.paused)

    def _show_paused(self, paused: bool) -> None:
        if self._shown_paused is paused:
            return
        self._shown_paused = paused
        self.play.label = "Play" if paused else "Pause"
        self.play.icon = viser.Icon.PLAYER_PLAY if paused else viser.Icon.PLAYER_PAUSE

    def _toggle_record(self, event: viser.GuiEvent) -> None:
        if not self._may_control(event, "Record") or event.client is None:
            return
        if self.loop.recording is not None or self.record_dir is None:
            self.loop.stop_recording()
            self.record.label = "Record"
        else:
            try:
                path = default_recording_path(self.record_dir)
            except OSError as error:
                event.client.add_notification("Recording refused", f"{self.record_dir}: {error}", color="red")
                return
            self.loop.record(path)
            self.record.label = "Stop recording"

    def update(self, report: TeleopReport) -> None:
        if self.replay_length is not None:
            last = max(1, self.replay_length)
            self.progress.value = min(100.0, 100.0 * report.cycle / last)
            self._show_paused(self.loop.paused)  # a Stop pauses a replay too
            state = "finished" if self.loop.source_finished else ("paused" if self.loop.paused else "playing")
            self.text.content = (
                f"**Replay** {state}: {report.cycle / self.loop.rate_hz:.1f} s of {last / self.loop.rate_hz:.1f} s"
            )
        else:
            path = self.loop.recording
            self.text.content = f"**Recording** to `{path}`" if path else "Not recording."
