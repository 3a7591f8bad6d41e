"""What a browser's input device is given, and what its panel tells it (app/input/devices.py lists them).

A device hands plain commands to the seam, which decides whose pass (the driver's; Stop from
anyone), and moves the arm while held on a HeldControl (app/input/held.py); ownership, the
dead-man, recording and replay are the seam's and the loop's, never the device's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import viser

from app.edge.gate import MessageGate
from app.input.seam import InputSeam
from hisar import commands as cmd
from hisar.modes import Mode
from hisar.teleop import TeleopReport


@dataclass(frozen=True)
class BrowserInputs:
    """What a browser's device is given when the browser connects."""

    client: viser.ClientHandle
    seam: InputSeam
    gate: MessageGate | None  # (None in tests without one): what each browser may send
    current_mode: Callable[[], Mode]  # the mode the panels show
    on_mode: Callable[[Mode], None]  # a mode chosen on the device: every panel shows it
    on_hold: Callable[[bool], None]  # a hold began or ended (the browser's camera stays put meanwhile)

    @property
    def source(self) -> int:
        return self.client.client_id

    def submit(self, command: cmd.Command) -> bool:
        """Hand a command to the seam as this browser's; whether it passed."""
        return self.seam.submit(self.source, command)


class BrowserDevice:
    """A device of one browser, made from its :class:`BrowserInputs`; each hook is optional."""

    def __init__(self, given: BrowserInputs) -> None:
        self.given = given

    def enable(self, driving: bool) -> None:
        """Whether this browser drives the robot now (not a watcher, not a replay, not through the scope)."""

    def show(self, report: TeleopReport) -> None:
        """Each new state of the loop (publisher thread)."""

    def close(self) -> None:
        """The browser left."""
