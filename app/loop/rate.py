"""Whether the loop holds the rate asked for: the start-up check, and the status row's warning.

Before a loop runs its process measures the moving cycle (hisar.calibration.CycleCalibration); a
second after it starts, the server compares it with the rate asked for, and says so in the log and
the page where it cannot be held, with the rate it can (the log also gives the loop's first second).
Later the status panel's rate row turns to a warning while more than OVERRUN_WARNING of the recent
periods overran.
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


def start_verdict(calibration: CycleCalibration | None, rate_hz: float) -> str | None:
    """What to tell the user when this machine's cycle cannot hold ``rate_hz`` (None: it can, or it was
    not measured). The loop's first seconds do not decide it: a page loading beside it makes them
    overrun on any machine; the rate row warns of overruns as they happen."""
    if calibration is None or calibration.holds_hz >= rate_hz:
        return None
    return (
        f"this machine cannot hold {rate_hz:.0f} Hz: about {calibration.holds_hz:.0f} Hz "
        f"({calibration.describe()}); start with --rate {calibration.holds_hz:.0f} or less"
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
        verdict = start_verdict(calibration, loop.rate_hz)
        stats = loop.stats()
        first = f"first second: {stats.rate_hz:.0f} Hz, {100 * stats.recent_overruns:.1f} % overruns"
        if verdict is None:
            log.info(
                "the loop holds %.0f Hz (%s; %s)", loop.rate_hz, calibration.describe() if calibration else "", first
            )
            return
        log.warning("%s (%s)", verdict, first)
        self.show(verdict)
