"""A websocket fuzz test: malformed and random messages to the running server.

The fuzzing connection is the driving browser (it connects first), so its garbage reaches our GUI
callbacks: random bytes, text frames, random msgpack, and well-formed viser messages with garbage
values for every GUI element and for the gizmo. A second connection watches. The server must not be
disturbed: its control loop runs on without an error (how fast depends on the machine, not on the
fuzz: a loaded 2-core VM runs it at 40 % of its rate without any fuzz), every cycle is checked and
breaks no invariant, and the watcher is still served.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import math
import random
import time

import msgspec
import pytest
import websockets

from app.server import DemoConfig, DemoServer
from bench.wsclient import GIZMO, RawClient
from tests.waiting import until

pytestmark = pytest.mark.slow

GARBAGE = [math.nan, math.inf, -math.inf, 1e308, -1e308, "", "x" * 1000, None, [], {}, [1, 2], True, -1, 2**63]


def random_message(rng: random.Random, uuids: list[str], owner: str | None) -> bytes | str:
    # Malformed frames make viser drop the connection (the fuzzer reconnects): keep them rarer, so
    # that most messages reach our callbacks.
    kind = rng.randrange(3) if rng.random() < 0.05 else rng.randrange(3, 7)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    if kind == 1:
        return "not a binary frame " + str(rng.random())
    if kind == 2:
        return msgspec.msgpack.encode({rng.choice(["type", "x", ""]): rng.choice(GARBAGE[4:])})
    if kind == 3 and uuids:
        return msgspec.msgpack.encode(
            {"type": "GuiUpdateMessage", "uuid": rng.choice(uuids), "updates": {"value": rng.choice(GARBAGE)}}
        )
    if kind == 4 and uuids:  # a click or a hold on a real button, in a flood
        return msgspec.msgpack.encode(
            {"type": "GuiUpdateMessage", "uuid": rng.choice(uuids), "updates": {"value": True}}
        )
    if kind == 5:
        value = rng.choice([*GARBAGE[:5], 0.0, 0.5])
        return msgspec.msgpack.encode(
            {
                "type": "TransformControlsUpdateMessage",
                "name": GIZMO,
                "owner": owner or "",
                "wxyz": (value, 0.0, 0.0, 0.0),
                "position": (value, rng.choice(GARBAGE[:5]), 0.0),
            }
        )
    return msgspec.msgpack.encode({"type": rng.choice(["ViewerCameraMessage", "GuiUpdateMessage", "Bogus"])})


FUZZ_MESSAGES = 400  # at least: each reconnection costs a second's fraction, more on a loaded machine


async def fuzz(url: str, seconds: float, counts: dict[str, int]) -> None:
    """Send malformed messages for ``seconds``, and on until FUZZ_MESSAGES are sent (up to 3 x as long)."""
    rng = random.Random(20261213)
    start = time.monotonic()

    def going() -> bool:
        elapsed = time.monotonic() - start
        return elapsed < seconds or (counts["sent"] < FUZZ_MESSAGES and elapsed < 3 * seconds)

    uuids: list[str] = []
    while going():
        client = RawClient(url, "fuzzer", keep_frames=not uuids)
        await client.connect()
        receiver = asyncio.create_task(client.receive())
        await asyncio.sleep(1.0 if not uuids else 0.1)
        if not uuids:  # learn the GUI's ids (they stay the same names, new ids per connection)
            uuids = [m["uuid"] for f in client.frames for m in f.messages if "uuid" in m and "Gui" in m.get("type", "")]
        counts["connections"] += 1
        try:
            while going():
                # A server that dropped us may stop reading before it closes: do not wait on it.
                await asyncio.wait_for(client._ws.send(random_message(rng, uuids, client.gizmo_owner)), 0.5)  # type: ignore[union-attr]
                counts["sent"] += 1
                if counts["sent"] % 50 == 0:
                    await asyncio.sleep(0.01)
        except (websockets.ConnectionClosed, TimeoutError):
            counts["reconnects"] += 1  # the server may drop a client that sends garbage: connect again
        receiver.cancel()
        with contextlib.suppress(Exception):
            await asyncio.wait_for(client.close(), 0.2)


async def scenario(url: str, seconds: float, counts: dict[str, int]) -> RawClient:
    fuzzer = asyncio.create_task(fuzz(url, seconds, counts))
    await asyncio.sleep(0.5)
    watcher = RawClient(url, "watcher")
    await watcher.connect()
    receiver = asyncio.create_task(watcher.receive())
    await fuzzer
    await asyncio.sleep(0.5)
    receiver.cancel()
    await watcher.close()
    return watcher


def test_malformed_websocket_messages_do_not_disturb_the_server() -> None:
    demo = DemoServer(DemoConfig(port=0))
    demo.start()
    counts = {"sent": 0, "reconnects": 0, "connections": 0}
    try:
        until(lambda: demo.loop.latest is not None, "the loop never reported")
        before = demo.loop.latest.cycle
        # Its own thread and event loop: playwright's sync API may hold one on this thread already.
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            watcher = pool.submit(asyncio.run, scenario(f"ws://127.0.0.1:{demo.port}", 8.0, counts)).result()
        assert demo.loop.running and demo.loop.error is None
        end = time.perf_counter()
        assert watcher.bytes_per_second(end - 3.0, end - 0.5) > 1000  # still served while fuzzed
        demo.loop.refresh()
        after = demo.loop.latest.cycle
        assert after > before + 1, f"the loop did not run on through the fuzz: cycle {before} -> {after}"
        monitor = demo.loop.monitor  # the control process checks every cycle
        assert monitor is not None and monitor.steps == after + 1  # every cycle, none skipped
    finally:
        demo.stop()
    print(f"fuzz: {counts['sent']} messages, {counts['reconnects']} reconnects, {monitor.steps} cycles checked")
    assert counts["sent"] >= FUZZ_MESSAGES and counts["reconnects"] > 3
    assert not monitor.broken, monitor.broken
