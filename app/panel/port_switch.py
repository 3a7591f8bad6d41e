"""One browser's switch between the plant's port models (issue 13, item 1): the driver's choice."""

from __future__ import annotations

from collections.abc import Callable

import viser

from hisar import commands as cmd
from hisar.port import PORT_MODELS
from hisar.simulation import CycleReport

PORT_HINT = (
    "The simulated patient's port, which the controller never reads: ideal, a fixed point (the paper's "
    "model); compliant, an abdominal wall the instrument drags. The new port starts where the pivot is, at rest."
)


class PortSwitch:
    """One browser's "Port: ideal | compliant" dropdown: the driver's, sent as a :class:`SetPortModel`.

    ``submit`` hands a command to the input seam and says whether it passed (only the driver's do).
    The dropdown follows the model in force, as the cycle reports give it (another browser may switch).
    """

    def __init__(self, gui: viser.GuiApi, submit: Callable[[cmd.Command], bool], model: str) -> None:
        self._submit = submit
        self._in_force = model  # as last reported
        self.dropdown = gui.add_dropdown("Port", PORT_MODELS, initial_value=model, hint=PORT_HINT)
        self.dropdown.on_update(self._chosen)

    def _chosen(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # our own update (following the model in force)
        model = self.dropdown.value
        if model == self._in_force or self._submit(cmd.SetPortModel(model)):
            return
        self.dropdown.value = self._in_force  # refused: show what is in force

    def enable(self, driving: bool) -> None:
        self.dropdown.disabled = not driving

    def show(self, cycle: CycleReport) -> None:
        """Follow a change of the model in force (only a change: a choice on its way is not undone)."""
        model = cycle.plant.port_model
        if model != self._in_force:
            self._in_force = model
            self.dropdown.value = model
