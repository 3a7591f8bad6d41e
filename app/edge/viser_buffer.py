"""viser's message buffers made safe to fill from our threads (viser 1.1.1; pyproject pins < 1.2).

The publisher, the watchdog and the monitors update the scene and the panels from threads of their
own, and each update pushes a message into viser's buffer, which raises the buffer's
``asyncio.Event`` right there (so that synchronous code reads the flag at once) and then again on
the event loop (``call_soon_threadsafe``). An ``asyncio.Event`` is not thread-safe: set from another
thread while the loop adds a waiter, it raised "deque mutated during iteration" in a CI run and
killed the publisher; and a waiter that comes between the flag and the wake-up is never woken
(the loop's own ``set`` finds the flag up and does nothing), which freezes that browser's stream,
whose consumer waits on the event with no timeout.

:class:`LoopSafeEvent` takes the buffer's place: from another thread ``set`` only raises the flag;
on the loop it wakes every waiter, even when the flag is up already.
"""

from __future__ import annotations

import asyncio
from typing import Any

from viser.infra._async_message_buffer import AsyncMessageBuffer


class LoopSafeEvent(asyncio.Event):
    """An asyncio.Event of ``loop`` that any thread may set (its waiters are woken on the loop only)."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self._owner = loop

    def set(self) -> None:
        try:
            on_loop = asyncio.get_running_loop() is self._owner
        except RuntimeError:  # no loop runs in this thread
            on_loop = False
        self._value = True
        if on_loop:
            for waiter in self._waiters:  # type: ignore[attr-defined]
                if not waiter.done():
                    waiter.set_result(True)


_original_init = AsyncMessageBuffer.__init__


def _init_with_loop_safe_event(self: Any, *args: Any, **kwargs: Any) -> None:
    _original_init(self, *args, **kwargs)
    self.message_event = LoopSafeEvent(self.event_loop)


def install() -> None:
    """Every message buffer viser makes from now on wakes its consumer safely (idempotent)."""
    AsyncMessageBuffer.__init__ = _init_with_loop_safe_event  # type: ignore[method-assign]
