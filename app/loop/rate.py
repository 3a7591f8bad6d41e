"""Whether the loop holds the rate asked for: the start-up check, and the status row's warning.

Before a loop runs its process measures the moving cycle (hisar.calibration.CycleCalibration); a
second after it starts, the server compares that and the loop's first second with the rate asked for,
and says so in the log and the page where it cannot be held, with the rate it can. Later the status
panel's rate row turns to a warning while more than OVERRUN_WARNING of the recent periods overran.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from app.loop.rings import LoopStats
from app.loop.served import ServedLoop
from hisar.calibration import CycleCalibration

log = logging.getLogger("hisar.demo")

OVERRUN_WARNING = 0.01  # of the recent periods: above this the rate row warns
START_CHECK_S = 1.0  # the loop's first second, then the check


def start_verdict(calibration: CycleCalibration | None, stats: LoopStats, rate_hz: float) -> str | None:
    """What to tell the user when the loop cannot hold ``rate_hz`` on this machine (None: it can)."""
    holds = calibration.holds_hz if calibration is not None else rate_hz
    missed = stats.recent_overruns > OVERRUN_WARNING
    if holds >= rate_hz and not missed:
        return None
    measured = calibration.describe() if calibration is not None else "no cycle measured at start"
    first = f"first second: {stats.rate_hz:.0f} Hz, {100 * stats.recent_overruns:.1f} % overruns"
    can = f"about {min(holds, rate_hz):.0f} Hz" if holds < rate_hz else f"not {rate_hz:.0f} Hz now"
    return (
        f"this machine cannot hold {rate_hz:.0f} Hz: it holds {can} ({measured}; {first}); "
        "start with --rate to ask for less"
    )


def rate_row(stats: LoopStats, nominal_hz: float, overruns: str) -> str:
    """The status table's rate row: a warning while the recent periods overrun."""
    text = f"{stats.rate_hz:.0f} Hz of {nominal_hz:.0f}, {overruns}"
    if stats.recent_overruns > OVERRUN_WARNING:
        return f"| ⚠ rate | **{text}: {100 * stats.recent_overruns:.1f} % of recent cycles overran** |"
    return f"| rate | {text} |"


class StartRateCheck:
    """The truth at start: START_CHECK_S after it is made, where the loop cannot hold the rate asked
    for, the log and ``show`` (the page's status panel) say so; otherwise the log says what it holds."""

    def __init__(self, loop: ServedLoop, show: Callable[[str], None]) -> None:
        self.loop, self.show = loop, show
        self._timer = threading.Timer(START_CHECK_S, self._check)
        self._timer.daemon = True
        self._timer.start()

    def cancel(self) -> None:
        self._timer.cancel()

    def _check(self) -> None:
        loop, calibration = self.loop, self.loop.calibration
        verdict = start_verdict(calibration, loop.stats(), loop.rate_hz)
        if verdict is None:
            log.info("the loop holds %.0f Hz (%s)", loop.rate_hz, calibration.describe() if calibration else "")
            return
        log.warning(verdict)
        self.show(verdict)
