"""One browser's "No-go regions" folder: the driver places a sphere the scope must not enter (issue 22).

"Pick the centre" on, a click on tissue (in the 3D scene, or on the monitor's picture) picks the
sphere's centre instead of centring it in the image (app.server routes the click here); the radius
slider sets its size, "Add sphere" sends one plain-data command, hisar.commands.AddNoGo, through the
input seam (the driver's only; recorded with a session), "Clear all" sends ClearNoGo. What the loop
refuses (a sphere around the scope, a ninth region) it says as every refusal is said
(app.panel.notices); what this folder refuses before sending (no centre yet, a radius out of range)
it says in a notification to this browser.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import viser

from hisar import commands as cmd
from hisar.nogo import MAX_SIZE, MIN_SIZE
from hisar.render import NOGO_COLOR

Point = tuple[float, float, float]  # in {b}, m
RADIUS_MM = (2, 50, 15)  # the slider's min, max and first value; hisar.nogo allows 1-250 mm
PICKED_NODE = "/nogo_picked"  # the picked centre, in this browser's own scene


class NoGoFolder:
    """The folder's controls, built in the caller's panel; enabled for the driving browser only."""

    def __init__(
        self,
        client: viser.ClientHandle,
        submit: Callable[[cmd.Command], bool],
        notify: Callable[[str, str], None],
    ) -> None:
        self.client = client
        self._submit = submit
        self._notify = notify
        self._lock = threading.Lock()
        self.centre: Point | None = None
        gui = client.gui
        with gui.add_folder("No-go regions", order=1.7):
            self.pick = gui.add_checkbox(
                "Pick the centre", initial_value=False, hint="On: a click on tissue picks the sphere's centre"
            )
            self.centre_text = gui.add_markdown("Centre: none (turn on *Pick the centre*, click on tissue)")
            low, high, first = RADIUS_MM
            self.radius = gui.add_slider("Radius (mm)", min=low, max=high, step=1, initial_value=first)
            self.add = gui.add_button("Add sphere", hint="A sphere the scope must not enter")
            self.add.on_click(lambda _: self._add())
            self.clear = gui.add_button("Clear all", hint="Remove every no-go region")
            self.clear.on_click(lambda _: self._submit(cmd.ClearNoGo()))

    @property
    def handles(self) -> tuple[viser.GuiInputHandle, ...]:
        return (self.pick, self.radius, self.add, self.clear)

    def enable(self, robot: bool) -> None:
        """Enabled for the browser that drives the robot; a watcher's picking is turned off."""
        for handle in self.handles:
            handle.disabled = not robot
        if not robot:
            self.pick.value = False

    @property
    def picking(self) -> bool:
        """Whether this browser's next click on tissue picks the centre (rather than centring it)."""
        return bool(self.pick.value) and not self.pick.disabled

    def picked(self, point: Point) -> None:
        """A click on tissue at ``point`` (m in {b}): the centre of the next sphere (viser's thread)."""
        with self._lock:
            self.centre = point
            x, y, z = (round(v * 1e3) for v in point)
            self.centre_text.content = f"Centre: ({x}, {y}, {z}) mm, on the tissue clicked"
            self.client.scene.add_icosphere(PICKED_NODE, 0.003, NOGO_COLOR, cast_shadow=False, position=point)

    def _add(self) -> None:
        with self._lock:
            centre = self.centre
        if centre is None:
            self._notify("No centre for the sphere", "Turn on 'Pick the centre' and click on tissue first.")
            return
        radius = float(self.radius.value) * 1e-3
        if not (math.isfinite(radius) and MIN_SIZE <= radius <= MAX_SIZE):
            self._notify(
                "Radius refused", f"A no-go sphere's radius is {MIN_SIZE * 1e3:.0f} to {MAX_SIZE * 1e3:.0f} mm."
            )
            return
        if self._submit(cmd.AddNoGo("sphere", centre, (radius,))):
            self.pick.value = False  # sent: the next click on tissue centres it again (the centre is kept)
