"""The loop's dead-man, in seconds: a jog or a drag whose hold signal stops arriving is ended.

The teleoperator counts its own dead-man in cycles (TeleopLimits.hold_timeout, drag_timeout: a
replay is exact); a loop that runs late must not stretch it, so the timed loop also measures the
time since the last hold signal on its clock and ends the motion with a ``HoldLost`` that the
session records. A script's or a replay's holds cannot get lost: they are not checked.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from hisar import commands as cmd
from hisar.teleop import Teleoperator


class DeadMan:
    """When the last hold signal of each held motion ("jog", "drag") arrived, on ``clock``."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.clock = clock
        self._held_at: dict[str, float] = {}

    def start(self, now: float) -> None:
        """The timed loop starts: a motion restored from a snapshot counts from now."""
        self._held_at = dict.fromkeys(("jog", "drag"), now)

    def heard(self, command: cmd.Command) -> None:
        if isinstance(command, cmd.Jog) and command.phase == "hold":
            self._held_at["jog"] = self.clock()
        elif isinstance(command, cmd.GizmoTarget) and command.phase != "end":
            self._held_at["drag"] = self.clock()

    def lost(self, teleop: Teleoperator) -> cmd.HoldLost | None:
        """The command that ends the held motion whose signal is late past its timeout, or None."""
        held = teleop.held_motion
        if held is None:
            return None
        timeout = teleop.limits.hold_timeout if held == "jog" else teleop.limits.drag_timeout
        if self.clock() - self._held_at.get(held, -math.inf) > timeout:
            return cmd.HoldLost(held)  # type: ignore[arg-type]
        return None
