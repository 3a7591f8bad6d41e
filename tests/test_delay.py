"""--delay-ms's mechanism (app.edge.delay): a delay each way on a browser's messages, through the real server."""

from __future__ import annotations

import asyncio

import pytest

from app.edge.delay import InjectedDelay
from bench.wsclient import RawClient, run
from tests.test_hardening import connected, start
from tests.waiting import SETTLE_S

pytestmark = pytest.mark.slow


def test_a_delay_is_for_one_browser_or_all() -> None:
    assert InjectedDelay(0.15).for_client(3) == 0.15
    assert InjectedDelay(0.15, client_id=3).for_client(3) == 0.15
    assert InjectedDelay(0.15, client_id=3).for_client(4) == 0.0
    assert InjectedDelay().for_client(3) == 0.0
    for bad in (-0.01, 11.0, float("nan")):
        with pytest.raises(ValueError):
            InjectedDelay(bad)


def test_a_150_ms_delay_each_way_makes_a_drag_s_round_trip_at_least_300_ms() -> None:
    """The drag's message waits 150 ms before viser reads it, the scene update 150 ms before it leaves:
    the first window that shows the arm moving comes at least 300 ms after the drag was sent."""
    # (the watchdog after a second, as in the page tests: a loaded machine's 100 ms stall latches a
    # protective stop, and then no drag moves the arm, for a reason this test is not about)
    server = start(watchdog_stop_s=1.0)
    server.gate.delay = InjectedDelay(0.150)
    try:

        async def scenario() -> list[float]:
            client, receiver = await connected(server, "delayed")
            round_trips = []
            try:
                for offset in ((0.004, 0, 0), (-0.004, 0, 0)):
                    assert await client.wait_until_still(quiet=0.5, timeout=30.0)
                    trial = await client.drag(offset, hold=0.4, response_timeout=SETTLE_S)
                    assert trial.response_received == trial.response_received, "the arm never moved"
                    round_trips.append(trial.response_received - trial.sent)
            finally:
                await client.close()
                receiver.cancel()
            return round_trips

        round_trips = run(scenario())
    finally:
        server.stop()
    assert min(round_trips) >= 0.300, round_trips


def test_without_a_delay_the_hooks_change_nothing() -> None:
    server = start()
    try:

        async def scenario() -> RawClient:
            client, receiver = await connected(server, "plain")
            await asyncio.sleep(0.2)
            await client.close()
            receiver.cancel()
            return client

        client = run(scenario())
    finally:
        server.stop()
    assert "Stop" in client.elements and server.gate.delay.seconds == 0
