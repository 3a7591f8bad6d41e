"""How the control loop waits for its next deadline: it sleeps, or while the arm moves it spins.

A vCPU that halted in a sleep wakes late and runs the next cycle slowly, so while the arm moves the
last ``busy_wait`` seconds before each deadline are spun rather than slept. Only for a loop with a
core of its own (app/loop/control_process.py); in a thread, spinning would hold the GIL from the
server. At rest the loop sleeps: nothing needs precise timing then.
"""

from __future__ import annotations

import math
import time

SPIN_AFTER_MOTION_S = 2.0  # a loop with busy_wait spins from the first cycle that moves until this long after the last


class Metronome:
    """Waits until a deadline on ``time.perf_counter``, spinning its last ``busy_wait`` seconds while moving."""

    def __init__(self, busy_wait: float = 0.0) -> None:
        if not busy_wait >= 0:
            raise ValueError(f"busy_wait must be ≥ 0 s, got {busy_wait}")
        self.busy_wait = float(busy_wait)
        self._spin_until = -math.inf  # perf_counter time until which the loop spins

    def moved(self, now: float) -> None:
        """A cycle moved the arm (at ``now``, perf_counter s): spin through the periods for a while."""
        self._spin_until = now + SPIN_AFTER_MOTION_S

    def wait_until(self, deadline: float) -> None:
        clock = time.perf_counter
        remaining = deadline - clock()
        busy_wait = self.busy_wait if deadline < self._spin_until else 0.0
        if remaining > busy_wait:
            time.sleep(remaining - busy_wait)
        while clock() < deadline:
            pass
