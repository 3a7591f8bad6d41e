"""One browser's latency row: what it waits from its input to the picture and the scene that show it.

The row (its own folder, "Latency") says p50 / p95 in ms of the two kinds the meter times
(app.edge.latency): from an input's message arriving to the page fetching the 1-pixel echo of the
first monitor picture, and of the first scene update, made from a state after it. The monitor's
pictures carry their echo themselves (app.monitor.scope_monitor); the scene's goes in this row's own
HTML, set in the same batch as the scene update that shows the arm (so the page fetches it as it
puts that update on screen). With ``--delay-ms`` a line above the row says the delay is injected.

Which inputs count: a jog's first hold in a direction (its renewals only keep a motion going), each
drag update of the gaze gizmo, and a click that centres a point.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import viser

from app.edge.latency import LatencyMeter, echo_image
from hisar import commands as cmd

ROW_HZ = 2.0  # the row's text at most this often (a re-render of the panel each time)


def injected_line(delay_s: float) -> str:
    """The page's notice of an injected delay ("" without one)."""
    if delay_s <= 0:
        return ""
    return f"**{delay_s * 1e3:.0f} ms delay injected each way** (`--delay-ms`): a study of teleoperation under delay"


class LatencyRow:
    """A browser's latency meter and the panel row that shows it."""

    def __init__(
        self,
        client: viser.ClientHandle,
        token: str,
        delay_s: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.meter = LatencyMeter(clock)
        self.token = token  # the browser's echo token (its monitor's: app.edge.latency.Echoes knows it)
        self.delay_s = delay_s
        self._clock = clock
        self._held: tuple[float, ...] | None = None  # the direction of the jog held now
        self._text = "input → monitor / scene: –"
        self._stamp: str | None = None  # the last scene stamp, kept in the row (a re-render fetches it again: 404)
        self._shown_at = -1e9
        # Under an injected delay the folder is at the top: the person must know the study's condition.
        with client.gui.add_folder("Latency", order=-0.5 if delay_s > 0 else 2.8):
            if delay_s > 0:
                client.gui.add_markdown(injected_line(delay_s))
            self.row = client.gui.add_html(self._html())

    def input(self, command: cmd.Command, arrived: float | None) -> None:
        """A command of this browser's that passed the seam; ``arrived``: when its message came, before
        any injected delay (the gate's note; None: now)."""
        if isinstance(command, cmd.Jog):
            direction = tuple(command.direction) if command.phase == "hold" else None
            new = direction is not None and direction != self._held
            self._held = direction
            if not new:
                return
        elif isinstance(command, cmd.GizmoTarget):
            if command.phase != "update":
                return
        elif not isinstance(command, cmd.CentreOn):
            return
        now = self._clock()
        self.meter.input(now if arrived is None else min(arrived, now), now)

    def scene_sent(self, state_read: float | None = None) -> None:
        """A scene update of a state read at ``state_read`` (default: now) goes to the page in this batch:
        its echo with it."""
        stamp = self.meter.stamp("scene", self._clock() if state_read is None else state_read)
        if stamp is not None:
            self._stamp = stamp
            self.row.content = self._html()

    def show(self) -> None:
        """The row's figures, when they changed (publisher thread, at most ROW_HZ)."""
        now = self._clock()
        if now - self._shown_at < 1.0 / ROW_HZ:
            return
        self._shown_at = now
        text = "input → " + self.meter.row(self.delay_s)
        if text != self._text:
            self._text = text
            self.row.content = self._html()

    def _html(self) -> str:
        echo = echo_image(self.token, self._stamp) if self._stamp else ""
        return f'<div style="font-size:0.85em;padding:0 0.5em">{echo}{self._text}</div>'
