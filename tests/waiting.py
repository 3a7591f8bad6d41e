"""How long a test waits for what it waits for: the deadlines in one place, and the polls that use them.

A test's verdict must not depend on the machine's speed or load (a 2-core VM running browsers beside
the suite ran the control loop at 40 % of its rate, and a page took 27 s to show its panel). So a test
waits for a condition, not for a time: a poll returns as soon as the condition holds (the suite is no
slower on a fast machine), and the deadline only decides when a test gives up, generously. A test
may still sleep and then assert that something did NOT happen: slowness cannot make that pass wrongly.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

# A change to reach where it happens: a command to the control loop, a motion to come to rest (Home
# from far takes seconds of loop time, three times as long with the loop at a third of its rate), a
# click to reach the server, a frame of the status panel.
SETTLE_S = 60.0
# A page's first content: viser's first camera message comes after a software-rendered first frame.
FIRST_CONTENT_S = 120.0
STEP_S = 0.01  # how often a poll looks


def until(condition: Callable[[], object], what: str, timeout: float = SETTLE_S, step: float = STEP_S) -> float:
    """Wait until ``condition()`` is true; the seconds it took (fails with ``what`` after ``timeout``)."""
    began = time.monotonic()
    while not condition():
        assert time.monotonic() - began < timeout, f"{what} (not within {timeout:.0f} s)"
        time.sleep(step)
    return time.monotonic() - began


async def eventually(
    condition: Callable[[], object], what: str, timeout: float = SETTLE_S, step: float = STEP_S
) -> float:
    """:func:`until` on an event loop."""
    began = time.monotonic()
    while not condition():
        assert time.monotonic() - began < timeout, f"{what} (not within {timeout:.0f} s)"
        await asyncio.sleep(step)
    return time.monotonic() - began
