"""The gizmo at the gaze frame: drag it to move the view (a browser's own, the driver's).

A drag is a held control (app/input/held.py) without a click: its start and each update say "still
held" (a ``GizmoTarget`` with the gizmo's pose), its end releases it; updates that stop arriving end
the drag at the loop's dead-man (``DRAG_TIMEOUT_S``, hisar/hold.py). viser reports the phase of each
message (start, update, end), and the callback is a coroutine: viser awaits it in message order.
Between drags the panel's publisher puts the gizmo back on the gaze frame (``snap``).
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from app.input.held import HeldControl
from hisar import commands as cmd
from hisar.modes import Mode, mode_spec

GIZMO_NAME = "/gizmo"  # per browser


def gizmo_handles(mode: Mode | str) -> tuple[tuple[bool, bool, bool], bool]:
    """The gizmo's handles for a mode: the axes of its DOF, and rotation rings if it turns."""
    spec = mode_spec(mode)
    axes = {d % 3 for d in spec.dofs}
    return (0 in axes, 1 in axes, 2 in axes), not spec.linear


class GazeGizmo(HeldControl):
    """One browser's transform controls at the gaze frame, as a held control of the seam."""

    def __init__(self, client: viser.ClientHandle, submit: Callable[[cmd.Command], bool], mode: Mode) -> None:
        super().__init__(submit)
        axes, rotations = gizmo_handles(mode)
        self.handle = client.scene.add_transform_controls(
            GIZMO_NAME,
            scale=0.05,
            line_width=2.0,
            active_axes=axes,
            disable_rotations=not rotations,
            disable_sliders=True,
            depth_test=False,
            visible=False,
        )
        self.handle.on_update(self._moved)
        self.dragging = False
        self.snap = True  # put the gizmo back on the gaze frame at the next publish
        self._phase = "start"

    def hold_command(self) -> cmd.Command:
        return self._target(self._phase)

    def release_command(self) -> cmd.Command:
        return self._target("end")

    def _target(self, phase: str) -> cmd.GizmoTarget:
        return cmd.GizmoTarget(tuple(self.handle.position), tuple(self.handle.wxyz), phase)  # type: ignore[arg-type]

    async def _moved(self, event: viser.TransformControlsEvent) -> None:
        self.dragging = event.phase != "end"
        self._phase = event.phase
        if self.dragging:
            self.hold()
        else:
            self.snap = True  # released: back to the actual gaze pose, moved or not
            self.release()

    def show_mode(self, mode: Mode) -> None:
        axes, rotations = gizmo_handles(mode)
        self.handle.active_axes = axes
        self.handle.disable_rotations = not rotations
