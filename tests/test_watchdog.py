"""The server's watchdog thread (app/edge/watchdog.py) outlives a failure to tell the browsers."""

from __future__ import annotations

import time
from types import SimpleNamespace

from app.edge.watchdog import LoopWatchdog
from tests.waiting import until


def test_a_failing_status_update_does_not_end_the_watch() -> None:
    """Its status line is a viser update from its own thread, which can raise (viser's message
    buffer raced: "deque mutated during iteration", a CI run's publisher died of it). The next
    stall must still latch a protective stop."""
    stops: list[str] = []
    signals = SimpleNamespace(last_beat=time.perf_counter(), request_stop=stops.append)
    loop = SimpleNamespace(signals=signals, running=True, rate_hz=500.0, stalled=False)
    told: list[str] = []

    def on_state(text: str) -> None:
        told.append(text)
        if len(told) == 1:
            raise RuntimeError("deque mutated during iteration")

    watchdog = LoopWatchdog(loop, on_state, lambda reason: None, stop_after=0.05)
    watchdog.start()
    try:
        until(lambda: stops, "the first stall latched no stop")  # its status line raised
        signals.last_beat = time.perf_counter() + 3600.0  # beating again, far ahead
        until(lambda: watchdog.state == "ok", "the watchdog never saw the loop run again")
        signals.last_beat = time.perf_counter()  # silent from now on: a second stall
        until(lambda: len(stops) == 2, "the watch ended with the failed update")
        assert watchdog.stalls == 2 and watchdog._thread.is_alive()
    finally:
        watchdog.stop()
