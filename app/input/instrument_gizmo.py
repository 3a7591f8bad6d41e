"""Drag the second instrument's tip (issue 13, item 4): a translation gizmo of one browser, the driver's.

Each update of the drag becomes a :class:`hisar.commands.MoveInstrument` through the input seam (which
passes only the driver's), with the instrument's own port unchanged: the shaft turns about its port
as the tip moves. Between drags the publisher puts the gizmo back on the tip the loop reports.
"""

from __future__ import annotations

import threading

import numpy as np
import viser

from app.input.device import BrowserDevice, BrowserInputs
from hisar import commands as cmd
from hisar.follow import Instrument
from hisar.teleop import TeleopReport

GIZMO_NAME = "/instrument2_gizmo"  # per browser, beside the scene's /instrument2
GIZMO_SCALE = 0.04  # m, the handles' size


class InstrumentGizmo(BrowserDevice):
    """One browser's handle on the instrument's tip; hidden while the run has no second instrument."""

    def __init__(self, given: BrowserInputs) -> None:
        super().__init__(given)
        client = given.client
        self._submit = given.submit
        self._lock = threading.Lock()
        self.enabled = False  # this browser drives the robot
        self.dragging = False
        self._instrument: Instrument | None = None  # as last reported by the loop
        self.gizmo = client.scene.add_transform_controls(
            GIZMO_NAME,
            scale=GIZMO_SCALE,
            line_width=2.0,
            disable_rotations=True,
            disable_sliders=True,
            depth_test=False,
            visible=False,
        )
        self.gizmo.on_update(self._moved)

    def enable(self, enabled: bool) -> None:
        """Whether this browser may drag it (the driver's, not in a replay or through the scope)."""
        with self._lock:
            self.enabled = enabled
            self.gizmo.visible = enabled and self._instrument is not None

    async def _moved(self, event: viser.TransformControlsEvent) -> None:
        # A coroutine, as the other gizmo's: viser awaits it in message order.
        self.dragging = event.phase != "end"
        instrument = self._instrument
        if instrument is not None:
            tip = tuple(float(v) for v in self.gizmo.position)
            self._submit(cmd.MoveInstrument(instrument.port, tip))  # type: ignore[arg-type]

    def show(self, report: TeleopReport) -> None:
        """The loop's instrument (publisher thread): shown on its tip unless being dragged."""
        instrument = report.instrument
        with self._lock:
            if instrument != self._instrument:
                self.gizmo.visible = self.enabled and instrument is not None
            self._instrument = instrument
            moved = instrument is not None and not np.allclose(self.gizmo.position, instrument.tip, rtol=0, atol=1e-9)
            if moved and not self.dragging:
                self.gizmo.position = instrument.tip  # type: ignore[union-attr]
