"""The server's watchdog on the control loop: a loop that stops beating is shown, then stopped.

The loop beats once per period (``LoopSignals.beat``). No beat for ``LATE_PERIODS`` periods: every
browser's status panel warns. No beat for ``STOP_AFTER_S``: a latched protective stop, raised through
the shared signals so that the loop takes it first thing when it wakes, and a notification to every
browser; until it beats again the server sends it nothing (the pipe would fill and block).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger("hisar.demo")

LATE_PERIODS = 3
STOP_AFTER_S = 0.1
POLL_S = 0.005
CLEAR_AFTER_S = 1.0  # a "late" warning stays this long after the last late beat


class LoopWatchdog:
    """Watches ``loop.signals.last_beat`` from a thread of its own."""

    def __init__(
        self,
        loop: Any,
        on_state: Callable[[str], None],
        on_stall: Callable[[str], None],
        clock: Callable[[], float] = time.perf_counter,
        stop_after: float = STOP_AFTER_S,
    ) -> None:
        if not stop_after > 0:
            raise ValueError(f"the watchdog's stop time must be positive, got {stop_after} s")
        self.loop = loop
        self.stop_after = stop_after
        self.on_state = on_state  # the status panel's line: "" while the loop beats
        self.on_stall = on_stall  # told once per stall, with the reason of the protective stop
        self.clock = clock
        self.state = "ok"  # "ok", "late", "stalled"
        self.stalls = 0
        self._late_at = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hisar-watchdog", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def check(self) -> None:
        """One look at the beat (the thread calls this every POLL_S)."""
        beat = self.loop.signals.last_beat
        if beat == 0.0 or not self.loop.running:
            return  # not started yet, or stopped: the server reports that itself
        silent = self.clock() - beat
        if silent >= self.stop_after:
            if self.state != "stalled":
                self.state = "stalled"
                self.stalls += 1
                reason = f"the control loop did not run for {silent * 1e3:.0f} ms"
                self.loop.signals.request_stop(f"protective stop: {reason}")
                self.loop.stalled = True
                log.error("watchdog: %s; protective stop latched", reason)
                self.on_state(f"⚠ **Control loop not running** ({reason}): protective stop latched.")
                self.on_stall(reason)
        elif silent >= LATE_PERIODS / self.loop.rate_hz:
            self._late_at = self.clock()
            if self.state == "ok":
                self.state = "late"
                self.on_state(f"⚠ **Control loop late**: no cycle for {silent * 1e3:.0f} ms.")
        elif self.state == "late" and self.clock() - self._late_at < CLEAR_AFTER_S:
            return  # keep the warning up a moment: a loop that is late now and then would make it flicker
        elif self.state != "ok":
            if self.state == "stalled":
                self.loop.stalled = False
                log.warning("watchdog: the control loop runs again; the stop stays latched until Resume")
                self.on_state("The control loop runs again; motion stays stopped until Resume.")
            else:
                self.on_state("")
            self.state = "ok"

    def _run(self) -> None:
        logged = -float("inf")
        while not self._stop.wait(POLL_S):
            try:
                self.check()
            except Exception:  # showing it to the browsers failed (viser, from this thread): watch on
                if time.monotonic() - logged >= 10.0:
                    logged = time.monotonic()
                    log.exception("watchdog: telling the browsers failed; the watch goes on")
