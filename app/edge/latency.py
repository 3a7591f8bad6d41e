"""Each browser's end-to-end latency, timed with stamps its page echoes, and a delay to inject.

One input's timeline, on the server's clock (``time.monotonic``):

- ``t_in``: the input's message arrives from the page (before any injected delay);
- the seam hands it to the control loop (after the delay), whose next cycle applies it;
- the first monitor picture and the first scene update made from a state read after that leave for
  the page, each stamped: the picture's HTML (or a hidden GUI element sent with the scene update, in
  the same batch) carries a 1-pixel image whose URL is the stamp (``ECHO_PATH`` + token + ``?`` +
  stamp), which the browser fetches as it puts the HTML in the page. The page runs no script of ours;
- ``t_echo``: that fetch arrives; the latency is ``t_echo - t_in``: what the person waits, less the
  page's own trip up (under a millisecond on one machine, more over a network: an upper bound then).

:class:`LatencyMeter` keeps one browser's stamps and samples, and its p50 and p95 per kind
("picture", "scene"). :class:`DelayLine` holds messages for a fixed time, in order, for
``--delay-ms`` (each way: the page's messages before viser reads them, and the server's before they
leave).
"""

from __future__ import annotations

import asyncio
import collections
import itertools
import math
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

ECHO_PATH = "/latency-echo/"  # + the browser's token + "?" + the stamp: answered 204 by the gate
KINDS = ("picture", "scene")
WINDOW = 64  # samples kept per kind for the percentiles
PENDING_S = 10.0  # an input nothing showed within this long is forgotten (refused, or no motion)
APPLY_MARGIN_S = 0.040  # a state the server got this long after an input reached the loop shows it (a
# scene period and some cycles: conservative, a latency is overestimated by up to a picture rather than under)


@dataclass
class _Kind:
    pending: list[float] = field(default_factory=list)  # t_in of inputs not yet shown, oldest first
    handed: list[float] = field(default_factory=list)  # when each reached the loop (after the delay)
    stamps: dict[str, tuple[float, list[float]]] = field(default_factory=dict)  # stamp -> (sent, inputs)
    samples: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=WINDOW))


class LatencyMeter:
    """One browser's latencies: :meth:`input`, then :meth:`stamp` for what is sent, :meth:`echo` for what came back."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._kinds = {kind: _Kind() for kind in KINDS}
        self._ids = itertools.count(1)
        # Inputs come on viser's pool, stamps from the publisher and the feed, echoes on the event loop.
        self._lock = threading.Lock()

    def input(self, arrived: float, handed: float | None = None) -> None:
        """An input that should show (a jog's first hold, a drag's start, a click...): when its message
        arrived, and when it reached the loop (``handed``, after an injected delay; default: now)."""
        handed = self.clock() if handed is None else handed
        with self._lock:
            for kind in self._kinds.values():
                kind.pending.append(arrived)
                kind.handed.append(handed)

    def stamp(self, kind: str, state_read: float) -> str | None:
        """The stamp for a ``kind`` about to be sent, made from a state read at ``state_read``; None
        when it shows no input waiting (no echo needed)."""
        k = self._kinds[kind]
        now = self.clock()
        with self._lock:
            self._expire(k, now)
            shown = [i for i, handed in enumerate(k.handed) if handed + APPLY_MARGIN_S <= state_read]
            if not shown:
                return None
            stamp = f"{kind[0]}{next(self._ids)}"
            k.stamps[stamp] = (now, [k.pending[i] for i in shown])
            for i in reversed(shown):
                del k.pending[i], k.handed[i]
            return stamp

    def echo(self, stamp: str, at: float | None = None) -> bool:
        """The page showed what ``stamp`` was sent with; False for a stamp this meter did not give."""
        at = self.clock() if at is None else at
        with self._lock:
            for k in self._kinds.values():
                entry = k.stamps.pop(stamp, None)
                if entry is not None:
                    k.samples.extend(at - arrived for arrived in entry[1])
                    return True
            return False

    def _expire(self, k: _Kind, now: float) -> None:
        while k.pending and now - k.pending[0] > PENDING_S:
            k.pending.pop(0)
            k.handed.pop(0)
        for stamp in [s for s, (sent, _) in k.stamps.items() if now - sent > PENDING_S]:
            del k.stamps[stamp]

    def percentiles(self, kind: str) -> tuple[float, float, int]:
        """(p50, p95, samples) in seconds; NaN without samples."""
        with self._lock:
            samples = sorted(self._kinds[kind].samples)
        if not samples:
            return math.nan, math.nan, 0
        return _percentile(samples, 50), _percentile(samples, 95), len(samples)

    def row(self, delay_s: float = 0.0) -> str:
        """The panel's latency row: p50 / p95 to the monitor's picture and to the scene, in ms."""
        parts = []
        for kind, label in (("picture", "monitor"), ("scene", "scene")):
            p50, p95, n = self.percentiles(kind)
            parts.append(f"{label} {p50 * 1e3:.0f} / {p95 * 1e3:.0f} ms" if n else f"{label} –")
        injected = f" (+{delay_s * 1e3:.0f} ms each way injected)" if delay_s > 0 else ""
        return "p50 / p95: " + ", ".join(parts) + injected


def echo_image(token: str, stamp: str) -> str:
    """The 1-pixel image whose fetch is a stamp's echo (in a picture's or a row's HTML)."""
    return f'<img src="{ECHO_PATH}{token}?{stamp}" width="1" height="1" alt="" style="position:absolute;opacity:0">'


class Echoes:
    """The gate's route for the pages' echoes (``MessageGate.add_route(ECHO_PATH, echoes)``): each
    browser's token names its meter; the request is answered 204 (the 1-pixel image stays empty)."""

    def __init__(self) -> None:
        self._meters: dict[str, LatencyMeter] = {}

    def add(self, token: str, meter: LatencyMeter) -> None:
        self._meters[token] = meter

    def remove(self, token: str) -> None:
        self._meters.pop(token, None)

    def __call__(self, token: str, stamp: str) -> int:
        meter = self._meters.get(token)
        return 204 if meter is not None and meter.echo(stamp) else 404


def _percentile(ordered: list[float], q: float) -> float:
    """Linear interpolation between closest ranks (numpy's default)."""
    position = (len(ordered) - 1) * q / 100
    low = math.floor(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


class DelayLine:
    """Delivers what is put in ``delay_s`` later, in the order it was put, on the running event loop."""

    def __init__(self, delay_s: float, deliver: Callable[[Any], Awaitable[None] | None]) -> None:
        if not (math.isfinite(delay_s) and delay_s >= 0):
            raise ValueError(f"a delay must be finite and ≥ 0 s, got {delay_s}")
        self.delay_s = delay_s
        self._deliver = deliver
        self._queue: collections.deque[tuple[float, Any]] = collections.deque()
        self._wake = asyncio.Event()
        self._task: asyncio.Task[None] | None = None

    def put(self, item: Any) -> None:
        loop = asyncio.get_running_loop()
        self._queue.append((loop.time() + self.delay_s, item))
        self._wake.set()
        if self._task is None or self._task.done():
            self._task = loop.create_task(self._run())

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            if not self._queue:
                self._wake.clear()
                await self._wake.wait()
                continue
            due, item = self._queue[0]
            if (wait := due - loop.time()) > 0:
                await asyncio.sleep(wait)
                continue
            self._queue.popleft()
            try:
                result = self._deliver(item)
                if result is not None:
                    await result
            except Exception:  # a connection closed meanwhile: the rest has nowhere to go
                self._queue.clear()
                return

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
