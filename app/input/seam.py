"""The input seam: every command from a person reaches the control loop through here.

A source (a browser's buttons and gizmo today; a keyboard, gamepad or 3D mouse tomorrow) names
itself by its client id and hands over plain commands (``hisar.commands``): a hold signal is a
``Jog(direction, "hold")`` renewed while held, its end a ``"release"``; an analog velocity is a jog
direction with entries in [-1, 1], scaled by the speed setting. The seam decides, in one place:

* Stop passes from anyone, on the loop's shared signals, ahead of every queued command;
* a release or a drag's end passes from anyone (it only ever ends motion);
* everything else passes from the driver only, and never into a replay (it is watched, not driven).

What the seam passes is what the loop applies and records, so a replay is exact. Scripts and
recorded sessions are command sources inside the loop itself (``ControlLoop.source``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from app.edge.ownership import ControlOwnership
from hisar import commands as cmd

WATCH_NOTICE_INTERVAL_S = 2.0


def ends_motion_only(command: cmd.Command) -> bool:
    """A command that can only ever stop something: anyone may send it."""
    if isinstance(command, cmd.Jog):
        return command.phase == "release"
    if isinstance(command, cmd.GizmoTarget):
        return command.phase == "end"
    return False


class InputSeam:
    """Ownership, the replay rule and the Stop fast path for every source of commands."""

    def __init__(
        self,
        loop: Any,
        ownership: ControlOwnership,
        notify: Callable[[int, str, str], None],
        replay: bool = False,
    ) -> None:
        self.loop = loop
        self.ownership = ownership
        self.notify = notify  # (client id, title, text): tells one source why it was refused
        self.replay = replay
        self._last_notice: dict[int, float] = {}
        self.held_at = -1e9  # monotonic s of the driver's last hold or release (a jog, a drag): the page is there
        self.on_input: Callable[[int, cmd.Command], None] | None = None  # told each command that passed (latency)

    def stop(self, source: int, reason: str | None = None) -> None:
        """Halt now, from any source: past the command queue, on the loop's shared signals."""
        self.loop.signals.request_stop(reason or f"Stop pressed in browser #{source}")

    def submit(self, source: int, command: cmd.Command) -> bool:
        """Pass ``command`` from ``source`` to the loop if it may; otherwise say why (rate-limited)."""
        if isinstance(command, cmd.Stop):
            self.stop(source, command.reason)
            return True
        if isinstance(command, (cmd.Jog, cmd.GizmoTarget)) and self.ownership.may_drive(source):
            self.held_at = time.monotonic()
        if not ends_motion_only(command) and (self.replay or not self.ownership.may_drive(source)):
            self.refuse_watcher(source)
            return False
        self.loop.submit(command)
        if self.on_input is not None:
            self.on_input(source, command)
        return True

    def refuse_watcher(self, source: int) -> None:
        """Tell a watcher (at most every few seconds) why its control did nothing."""
        if self.replay and self.ownership.may_drive(source):
            self._refuse(source, "This is a replay", "A recorded session is watched: it cannot be driven.")
        else:
            self._refuse(source, "You are watching", "Another browser drives. Press Take control to drive.")

    def _refuse(self, source: int, title: str, text: str) -> None:
        now = time.monotonic()
        if now - self._last_notice.get(source, -1e9) > WATCH_NOTICE_INTERVAL_S:
            self._last_notice[source] = now
            self.notify(source, title, text)

    def forget(self, source: int) -> None:
        self._last_notice.pop(source, None)
