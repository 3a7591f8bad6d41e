"""The registry of a browser's input devices: a new device is one module of this room and one line here.

Each entry is made for every browser that connects, in this order, from its BrowserInputs (the
page, the seam, the gate, the mode the panels show: app/input/device.py); the browser's panel then
calls the device's hooks. The gaze gizmo and the jog buttons are not here: they are parts of the
overview and of the panel's layout (app/panel/controls.py, app/panel/motion.py). A gamepad or a
3D mouse is read on the server's machine (app/input/gamepad.py), from the paths on the command line.
"""

from __future__ import annotations

from collections.abc import Callable

from app.input.device import BrowserDevice, BrowserInputs
from app.input.instrument_gizmo import InstrumentGizmo
from app.input.keyboard import KeyboardControls

BROWSER_DEVICES: dict[str, Callable[[BrowserInputs], BrowserDevice]] = {
    "keyboard": KeyboardControls,
    "instrument tip": InstrumentGizmo,
}
