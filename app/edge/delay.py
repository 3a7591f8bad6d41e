"""``--delay-ms N``: N milliseconds added each way to one browser's messages, or every browser's.

For studies of teleoperation under delay (Xu et al., 2014: up to ~200 ms is ideal, ~300 ms still
safe). Each way is a :class:`app.edge.latency.DelayLine`, so messages keep their order and their rate:

- the page's messages: held after the gate admits them (app.edge.viser_hooks's consumer), before viser runs any
  handler. A Stop press is not delayed: the gate acts on it at once, as always (a safety rule, not a
  channel to study);
- the server's messages: held before they leave, in viser's producer (``_infra._message_producer``,
  wrapped here as the gate wraps its consumer): both of a browser's producers, its own messages and
  the broadcast ones, share one line, in the order viser sent them.

The echo a latency stamp brings back (app.edge.latency, a plain request the gate answers) is not delayed:
it only says when the page showed the picture.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from viser.infra import _infra

from app.edge.latency import DelayLine


@dataclass(frozen=True)
class InjectedDelay:
    """The delay each way, for one browser (``client_id``) or every browser (None)."""

    seconds: float = 0.0
    client_id: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.seconds) and 0 <= self.seconds <= 10):
            raise ValueError(f"an injected delay is between 0 and 10 s, got {self.seconds}")

    def for_client(self, client_id: int | None) -> float:
        if client_id is None or self.seconds == 0:
            return 0.0
        return self.seconds if self.client_id in (None, client_id) else 0.0


NO_DELAY = InjectedDelay()


def delay_incoming(seconds: float, handle: Callable[[Any], None]) -> Callable[[Any], None]:
    """What the gate's consumer calls with each message it admits: ``handle`` itself, or a line to it."""
    return handle if seconds <= 0 else DelayLine(seconds, handle).put


class _DelayedSocket:
    """A connection whose ``send`` goes through a delay line (everything else is the connection's)."""

    def __init__(self, connection: Any, seconds: float) -> None:
        self._connection = connection
        self._line = DelayLine(seconds, connection.send)

    async def send(self, data: Any) -> None:
        self._line.put(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._connection, name)


_delayed: weakref.WeakKeyDictionary[Any, _DelayedSocket] = weakref.WeakKeyDictionary()
_original_producer = _infra._message_producer
_gate_for: Callable[[Any], Any] = lambda connection: None  # noqa: E731  (install_hook sets the gate's)


async def _delaying_producer(websocket: Any, buffer: Any, client_id: int, *args: Any, **kwargs: Any) -> None:
    gate = _gate_for(websocket)
    seconds = gate.delay.for_client(client_id) if gate is not None else 0.0
    if seconds > 0:
        socket = _delayed.get(websocket)
        if socket is None:
            socket = _delayed[websocket] = _DelayedSocket(websocket, seconds)
        websocket = socket
    await _original_producer(websocket, buffer, client_id, *args, **kwargs)


def install_hook(gate_for: Callable[[Any], Any]) -> None:
    """Wrap viser's producer; ``gate_for(connection)`` finds a connection's gate, whose ``delay`` says
    how long (app.edge.viser_hooks calls this, before a server starts)."""
    global _gate_for
    _gate_for = gate_for
    _infra._message_producer = _delaying_producer
