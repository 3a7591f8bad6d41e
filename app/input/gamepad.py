"""A gamepad or a 3D mouse (SpaceMouse) as an input source: analog axes -> the analog jog, a button -> Stop.

Read on the server's machine from Linux evdev (app/input/evdev.py: viser's page has no Gamepad API or WebHID code).
One thread reads every device given (``--input-device``) and, ``DEVICE_HOLD_HZ`` times a second
(hisar/hold.py), turns the deflection into a velocity in the current mode's DOF (``ModeSpec.dofs``):
a ``Jog(direction, "hold")`` whose length is the fraction of the jog speed (hisar.commands.Jog),
times the speed slider in the loop.

* A held stick sends no kernel events, so the hold is re-asserted every cycle while the device is open
  and deflected; back inside the dead zone it is a ``"release"``. A device that disappears (a read
  error, EOF) releases at once, well before the loop's dead-man; it is reopened every ``RETRY_S``.
* A gamepad's left stick moves like the keyboard's arrows (the mode's jog directions right/left/up/
  down, zoom's in/out on up/down), in proportion. A 3D mouse's cap is the gaze frame: its six axes
  are (vx, vy, vz, ωx, ωy, ωz) of {g} (image right, image up, towards the viewer), and each mode takes
  its own DOF of them (zoom's {c} is {g} turned half a turn about x: ``gaze_in_camera``).
* Any button is Stop, latched like Space. After a Stop, a handover, a mode change or a (re)opened
  device, the axes must come back to centre before they move the arm again: the arm never jumps
  into motion on Resume, nor off in a new mode's direction.
* The device acts for the browser that drives (app/edge/ownership.py) through the input seam; with nobody
  driving, or in a replay, it moves nothing (its readout says so), and its Stop still works.
"""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.input import evdev
from app.input.axes import DEVICE_TO_GAZE, six_axis_command, stick_command, with_dead_zone
from app.input.held import HeldControl
from app.input.seam import InputSeam
from hisar import commands as cmd
from hisar.hold import DEVICE_HOLD_HZ
from hisar.modes import Mode, ModeSpec, mode_spec

REL_STALE_S = 0.1  # an EV_REL axis not reported for this long is back at 0 (the kernel drops zeros)
RETRY_S = 1.0  # a missing or lost device is reopened this often
READ_BYTES = 64 * evdev.EVENT_SIZE


class DeviceGoneError(Exception):
    """The device cannot be read any more (unplugged, EOF, a read error)."""


@dataclass(frozen=True)
class DeviceReadout:
    """What the panel shows of one device (a snapshot, safe to read from any thread)."""

    path: str
    name: str
    kind: str  # "gamepad" or "3D mouse"
    state: str  # "open", or why not
    axes: tuple[tuple[str, float], ...]  # label, value in [-1, 1]
    buttons: tuple[str, ...]  # those held down
    doing: str  # what it does to the robot now, in plain words


class Device:
    """One evdev device: its file, its axes in [-1, 1] and its buttons."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.fd: int | None = None
        self.info = evdev.DeviceInfo(os.path.basename(path))
        self.state = "not opened yet"
        self.retry_at = 0.0
        self.events = evdev.EventStream()
        self.abs_values: dict[int, float] = {}
        self.rel_values: dict[int, tuple[float, float]] = {}  # code -> (value, when)
        self.buttons: set[int] = set()
        self._ranges: dict[int, evdev.AbsRange] = {}
        self._frame: list[evdev.InputEvent] = []
        self.saw_rel = False

    @property
    def six_axis(self) -> bool:
        """A 3D mouse: by its vendor, or by its relative axes (a FIFO has no vendor)."""
        return self.info.spacemouse or self.saw_rel

    @property
    def kind(self) -> str:
        return "3D mouse" if self.six_axis else "gamepad"

    def open(self, now: float) -> bool:
        try:
            self.fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
            self.info = evdev.query(self.fd, self.path)
        except OSError as error:
            self.close(f"cannot open: {error.strerror}", now)
            return False
        self._ranges = dict(self.info.abs_ranges)
        self.state = "open"
        return True

    def close(self, why: str, now: float) -> None:
        if self.fd is not None:
            os.close(self.fd)
        self.fd = None
        self.state = f"{why}; retrying every {RETRY_S:.0f} s"
        self.retry_at = now + RETRY_S
        self.events = evdev.EventStream()
        self.abs_values.clear()
        self.rel_values.clear()
        self.buttons.clear()
        self._frame.clear()

    def read(self, now: float) -> list[int]:
        """Take what the kernel has; the buttons pressed since the last read. DeviceGoneError if it is."""
        assert self.fd is not None
        try:
            data = os.read(self.fd, READ_BYTES)
        except BlockingIOError:
            return []
        except OSError as error:
            raise DeviceGoneError(f"gone ({error.strerror})") from error
        if not data:
            raise DeviceGoneError("gone (end of file)")
        pressed = []
        for event in self.events.feed(data):
            if event.type == evdev.EV_SYN and event.code == evdev.SYN_REPORT:
                pressed += self._apply(self._frame, now)
                self._frame.clear()
            elif event.type in (evdev.EV_KEY, evdev.EV_REL, evdev.EV_ABS):
                self._frame.append(event)
        return pressed

    def _apply(self, frame: list[evdev.InputEvent], now: float) -> list[int]:
        """One kernel frame (up to SYN_REPORT): its changes take effect together."""
        pressed = []
        for event in frame:
            if event.type == evdev.EV_KEY:
                if event.value == 1 and event.code not in self.buttons:
                    pressed.append(event.code)
                (self.buttons.add if event.value else self.buttons.discard)(event.code)
            elif event.type == evdev.EV_ABS:
                self.abs_values[event.code] = self._range(event.code).normalised(event.value)
            elif event.type == evdev.EV_REL and event.code <= evdev.ABS_RZ:
                self.saw_rel = True
                self.rel_values[event.code] = (max(-1.0, min(1.0, event.value / evdev.FULL_SCALE_3D)), now)
        return pressed

    def _range(self, code: int) -> evdev.AbsRange:
        known = self._ranges.get(code)
        if known is not None:
            return known
        if self.info.spacemouse:
            return evdev.AbsRange(-evdev.FULL_SCALE_3D, evdev.FULL_SCALE_3D)
        return evdev.AbsRange(*evdev.DEFAULT_ABS)

    def axis(self, code: int, now: float) -> float:
        if code in self.rel_values:
            value, when = self.rel_values[code]
            if now - when <= REL_STALE_S:
                return value
        return self.abs_values.get(code, 0.0)

    def command(self, spec: ModeSpec, now: float) -> NDArray[np.float64] | None:
        """The jog direction the device asks of ``spec`` now, or None inside the dead zone."""
        if self.fd is None:
            return None
        if self.six_axis:
            raw = np.array([self.axis(code, now) for code in range(6)])
            twist = np.concatenate([DEVICE_TO_GAZE @ raw[:3], DEVICE_TO_GAZE @ raw[3:]])
            return with_dead_zone(six_axis_command(spec, twist))
        # evdev's y axes grow downwards: a stick pushed up reads negative
        return with_dead_zone(stick_command(spec, self.axis(evdev.ABS_X, now), -self.axis(evdev.ABS_Y, now)))

    def shown_axes(self, now: float) -> tuple[tuple[str, float], ...]:
        labels = ("X", "Y", "Z", "RX", "RY", "RZ") if self.six_axis else ("X", "Y", "RX", "RY")
        codes = range(6) if self.six_axis else (evdev.ABS_X, evdev.ABS_Y, evdev.ABS_RX, evdev.ABS_RY)
        return tuple((label, self.axis(code, now)) for label, code in zip(labels, codes, strict=True))


def button_name(code: int) -> str:
    base = evdev.BTN_SOUTH if code >= evdev.BTN_SOUTH else evdev.BTN_MISC
    return f"button {code - base + 1}"


class AxesHold(HeldControl):
    """The devices' deflection as a held jog (no click: a stick moves at once), for the driver.

    ``direction`` is what the axes ask now; the release ends the current mode's jog.
    """

    def __init__(self, submit: Callable[[cmd.Command], bool], current_mode: Callable[[], Mode]) -> None:
        super().__init__(submit)
        self.direction: tuple[float, ...] = ()
        self._current_mode = current_mode

    def hold_command(self) -> cmd.Command:
        return cmd.Jog(self.direction, "hold")

    def release_command(self) -> cmd.Command:
        # Any direction of the current mode ends its jog (a mode change may have come between).
        return cmd.Jog(next(iter(mode_spec(self._current_mode()).jog.values())), "release")


class DeviceSource:
    """Every ``--input-device``, read on one thread, handed to the input seam for the driving browser.

    ``current_mode()`` is the mode the panels show (set as soon as a browser picks one). ``step`` is
    one read-and-hold cycle; ``start`` runs it on its own thread until ``stop``.
    """

    def __init__(
        self,
        paths: Sequence[str],
        seam: InputSeam,
        current_mode: Callable[[], Mode],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.devices = [Device(path) for path in paths]
        self.seam = seam
        self.current_mode = current_mode
        self.clock = clock
        self.holds = 0  # hold messages the seam passed
        # For the driver the axes last acted for (the handover check reads it first, every tick).
        self._axes = AxesHold(lambda command: self.seam.submit(self._driver or 0, command), current_mode)
        self._armed = False  # the axes came back to centre since the last Stop, handover, mode change or open
        self._driver: int | None = None
        self._mode: Mode | None = None
        self._doing = "centred"
        self._next_hold = 0.0
        self._readouts: tuple[DeviceReadout, ...] = ()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hisar-input-devices", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        now = self.clock()
        self._release()
        for device in self.devices:
            device.close("closed", now)

    def readouts(self) -> tuple[DeviceReadout, ...]:
        return self._readouts

    def _run(self) -> None:
        while not self._stop.is_set():
            self.step(max(0.0, self._next_hold - self.clock()))

    def step(self, timeout: float) -> None:
        """Open what is missing, wait up to ``timeout`` for events, apply them, and hold or release."""
        now = self.clock()
        for device in self.devices:
            if device.fd is None and now >= device.retry_at and device.open(now):
                self._disarm()
        open_fds = [d.fd for d in self.devices if d.fd is not None]
        if open_fds:
            select.select(open_fds, [], [], timeout)
        else:
            self._stop.wait(min(timeout, RETRY_S))
        now = self.clock()
        for device in self.devices:
            if device.fd is None:
                continue
            try:
                pressed = device.read(now)
            except DeviceGoneError as gone:
                device.close(str(gone), now)
                self._release()  # at once: no dead-man wait for a device that went away
                continue
            if pressed:
                self._stopped_by(device, pressed[0])
        if now >= self._next_hold:
            self._next_hold = now + 1.0 / DEVICE_HOLD_HZ
            self._hold(now)
        self._readouts = tuple(self._readout(d, now) for d in self.devices)

    def _stopped_by(self, device: Device, button: int) -> None:
        self._release()
        self._disarm()
        driver = self.seam.ownership.driver
        self.seam.stop(driver or 0, f"Stop pressed on the {device.kind} ({device.info.name}, {button_name(button)})")

    def _hold(self, now: float) -> None:
        """Re-assert the hold of the first deflected device, or release; only for the driver."""
        mode = self.current_mode()
        spec = mode_spec(mode)
        direction = next((c for d in self.devices if (c := d.command(spec, now)) is not None), None)
        driver = self.seam.ownership.driver
        if (driver, mode) != (self._driver, self._mode):
            # A handover stops the robot, a mode change ends the jog and gives the axes another
            # meaning: either way the axes start again from centre.
            self._driver, self._mode = driver, mode
            self._axes.forget()  # (the loop ended that jog itself)
            self._disarm()
        latest = self.seam.loop.latest
        stopped = latest is not None and latest.motion == "stopped"
        if direction is None:
            self._armed = True
            self._release()
            self._doing = "centred"
        elif driver is None or self.seam.replay:
            self._release()
            self._doing = "a replay is watched: it moves nothing" if self.seam.replay else "nobody drives: no motion"
        elif stopped or not self._armed:
            self._release()
            self._disarm()
            self._doing = "stopped: Resume, then centre the axes" if stopped else "centre the axes to move"
        else:
            self._axes.direction = tuple(float(x) for x in direction)
            if not self._axes.hold():
                return
            self.holds += 1
            self._doing = f"{mode.value} at {100 * min(1.0, float(np.linalg.norm(direction))):.0f} % of its jog speed"

    def _release(self) -> None:
        self._axes.release()

    def _disarm(self) -> None:
        self._armed = False

    def _readout(self, device: Device, now: float) -> DeviceReadout:
        return DeviceReadout(
            path=device.path,
            name=device.info.name,
            kind=device.kind,
            state=device.state,
            axes=device.shown_axes(now),
            buttons=tuple(button_name(b) for b in sorted(device.buttons)),
            doing=self._doing if device.fd is not None else "nothing (not open)",
        )


def _bar(value: float, width: int = 11) -> str:
    """A value in [-1, 1] as a row of dots with a mark (the centre is the middle one)."""
    mark = round((max(-1.0, min(1.0, value)) + 1.0) / 2.0 * (width - 1))
    return "".join("●" if i == mark else ("┊" if i == width // 2 else "·") for i in range(width))


def readout_markdown(readouts: Sequence[DeviceReadout], viewer: int, driver: int | None) -> str:
    """The device folder of one browser: which device, its axes live, its buttons, whom it acts for."""
    if driver is None:
        acts = "**Nobody drives**: the device does not move the robot. Its buttons still Stop."
    elif driver == viewer:
        acts = "Acts for **you** (you drive)."
    else:
        acts = f"Acts for browser #{driver}, which drives. Its buttons Stop from here too."
    parts = [acts]
    for r in readouts:
        parts += [
            "",
            f"**{r.kind}** {r.name} (`{r.path}`): {r.state}",
            "",
            "| axis | value | |",
            "|---|---|---|",
            *(f"| {label} | {value:+.2f} | {_bar(value)} |" for label, value in r.axes),
            "",
            f"Buttons held: {', '.join(r.buttons) or 'none'} (any button is **Stop**).",
            "",
            f"Now: {r.doing}.",
        ]
    return "\n".join(parts)
