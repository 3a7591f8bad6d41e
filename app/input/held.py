"""Press, hold and release: the one way every input moves the arm while a person holds it.

A held control renews a hold command while it is held and ends it with a release; the loop's
dead-man ends a motion whose holds stop arriving (hisar/hold.py has the times). Each device says
only which commands it sends (``hold_command``, ``release_command``) and turns its own events into
:meth:`HeldControl.hold` and :meth:`HeldControl.release`; the rules live here, once:

* a press is a click until it is held: with ``click_repeats`` > 0 its first hold message is one
  small step (the hold and its release at once), and motion goes on only from that repeat on (a
  button from its second repeat, a key from its first); with 0 (a stick, a drag) it moves at once;
* hold messages further apart than ``press_gap_s`` belong to two presses (the first one's release
  never came);
* a release is sent only for a hold that passed the seam and was not released yet: a click's step
  has released itself, a refused press has nothing to end.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import ClassVar

from hisar import commands as cmd


class HeldControl:
    """One control's press, hold and release, handed to ``submit`` (the input seam, for its source).

    ``submit(command)`` says whether the seam passed the command (only the driver's pass).
    """

    click_repeats: ClassVar[int] = 0  # the repeat of a press from which it moves (0: no click, at once)
    press_gap_s: ClassVar[float] = math.inf  # hold messages further apart than this: a new press

    def __init__(self, submit: Callable[[cmd.Command], bool], clock: Callable[[], float] = time.monotonic) -> None:
        self.submit = submit
        self.clock = clock
        self.count = 0  # hold messages of the press in progress
        self.holding = False  # a hold of this press passed the seam, and its release is owed
        self._last = -math.inf

    def hold_command(self) -> cmd.Command:
        """The command that says "still held" (a jog's hold, a drag's update)."""
        raise NotImplementedError

    def release_command(self) -> cmd.Command:
        """The command that ends the hold (a jog's release, a drag's end)."""
        raise NotImplementedError

    def hold(self) -> bool:
        """One hold message of the press: its click first, then the hold. Whether the seam passed it
        (a repeat still inside the click sends nothing and counts as passed)."""
        now = self.clock()
        if now - self._last > self.press_gap_s:
            self.count, self.holding = 0, False
        self.count += 1
        self._last = now
        if self.count == 1 and self.click_repeats > 0:
            if not self.submit(self.hold_command()):
                return False
            self.submit(self.release_command())  # a click: one small step
            return True
        if self.count <= self.click_repeats:
            return True
        passed = self.submit(self.hold_command())
        self.holding = self.holding or passed
        return passed

    def release(self) -> None:
        """The press ended (a button's click, a key's silence, a stick back at centre, a drag's end)."""
        holding = self.holding
        self.forget()
        if holding:
            self.submit(self.release_command())

    def forget(self) -> None:
        """End the press without a release: the loop ended its motion itself (a Stop, a handover)."""
        self.count, self.holding, self._last = 0, False, -math.inf
