"""app.edge.viser_buffer: viser's message buffers, filled from our threads, wake their consumer."""

from __future__ import annotations

import asyncio
import threading

from viser.infra._async_message_buffer import AsyncMessageBuffer

from app.edge import viser_buffer
from app.edge.viser_hooks import install_hooks
from bench.wsclient import run  # (asyncio.run on a thread of its own: playwright keeps a loop on this one)


def set_from_another_thread(event: asyncio.Event) -> None:
    thread = threading.Thread(target=event.set)
    thread.start()
    thread.join()


def test_a_waiter_the_race_left_behind_is_woken_by_the_loop() -> None:
    """The freeze: viser's consumer checks the flag (down); another thread raises it and wakes the
    waiters it sees (none yet); the consumer then joins the waiters. The loop's own set (viser's
    call_soon_threadsafe) must wake it: a plain asyncio.Event finds the flag up and wakes nobody."""

    async def scenario() -> bool:
        loop = asyncio.get_running_loop()
        event = viser_buffer.LoopSafeEvent(loop)
        set_from_another_thread(event)
        assert event.is_set()  # the flag at once, for viser's synchronous readers
        left_behind = loop.create_future()
        event._waiters.append(left_behind)  # type: ignore[attr-defined]  (the race's end state)
        event.set()  # on the loop
        return bool(await asyncio.wait_for(left_behind, 1.0))

    assert run(scenario()) is True


def test_another_thread_never_touches_the_waiters() -> None:
    """Set from another thread while waiters come and go on the loop: no "deque mutated during
    iteration" (a CI run's publisher died of it), every waiter woken in the end."""

    async def scenario() -> int:
        loop = asyncio.get_running_loop()
        event = viser_buffer.LoopSafeEvent(loop)
        errors: list[BaseException] = []
        stop = threading.Event()

        def hammer() -> None:
            while not stop.is_set():
                try:
                    event.set()
                except BaseException as error:  # (what is asserted)
                    errors.append(error)

        thread = threading.Thread(target=hammer)
        thread.start()
        woken = 0
        try:
            for _ in range(2000):
                event.clear()
                waiters = [asyncio.ensure_future(event.wait()) for _ in range(3)]
                await asyncio.sleep(0)
                loop.call_soon_threadsafe(event.set)
                await asyncio.wait_for(asyncio.gather(*waiters), 1.0)
                woken += len(waiters)
        finally:
            stop.set()
            thread.join()
        assert not errors, errors[:1]
        return woken

    assert run(scenario()) == 6000


def test_viser_makes_its_buffers_with_it_once_the_hooks_are_in() -> None:
    install_hooks()
    loop = asyncio.new_event_loop()
    try:
        buffer = AsyncMessageBuffer(loop, persistent_messages=False)
        assert isinstance(buffer.message_event, viser_buffer.LoopSafeEvent)
    finally:
        loop.close()
