"""The weights in the real server, over viser's own protocol: the driver edits them while driving,
watchers see them, bad values are refused visibly and never reach the loop."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from test_hardening import demo

from app.panel.plots import plot_data
from app.server import DemoServer
from bench.wsclient import RawClient, run
from hisar.weights import PAPER_WEIGHTS, Weights
from tests.waiting import SETTLE_S

__all__ = ["demo"]  # test_hardening's server (its recordings in tmp_path)

pytestmark = pytest.mark.slow


async def connected(server: DemoServer, name: str) -> tuple[RawClient, asyncio.Task]:
    client = RawClient(f"ws://127.0.0.1:{server.port}", name)
    await client.connect()
    receiver = asyncio.create_task(client.receive())
    await client.wait_for_element("Reset to the paper's weights", timeout=30.0)
    return client, receiver


async def eventually(condition, timeout: float = SETTLE_S) -> None:  # type: ignore[no-untyped-def]
    deadline = asyncio.get_running_loop().time() + timeout
    while not condition():
        assert asyncio.get_running_loop().time() < deadline, "not within the time allowed"
        await asyncio.sleep(0.01)


def in_force(server: DemoServer) -> Weights:
    return Weights.from_json(server.loop.settings()["weights"])


def test_the_driver_changes_the_weights_while_driving_and_bad_values_are_refused(demo: DemoServer) -> None:
    async def scenario() -> None:
        driver, r1 = await connected(demo, "driver")
        watcher, r2 = await connected(demo, "watcher")
        assert in_force(demo) == PAPER_WEIGHTS
        # While a pan is held, L goes up: the loop takes it between cycles and keeps solving.
        for _ in range(5):
            await driver.hold("→ Right")
            await asyncio.sleep(0.1)
        await driver.set_value("L (low)", 0.2)
        for _ in range(5):
            await driver.hold("→ Right")
            await asyncio.sleep(0.1)
        await driver.click("→ Right")
        await eventually(lambda: in_force(demo).L == 0.2)
        assert demo.loop.latest is not None and demo.loop.latest.cycle_report.qp.ok
        # Every browser shows the weights in force; a watcher cannot change them.
        watcher_l = watcher.elements["L (low)"]
        await eventually(lambda: watcher.values.get(watcher_l) == 0.2)
        await watcher.set_value("L (low)", 0.5)
        await watcher.click("Reset to the paper's weights")
        # Negative, zero, NaN, huge: the gate refuses each, with a notice; the loop never sees them.
        cycles = demo.loop.cycles
        for bad in (-0.01, 0.0, math.nan, 1e9):
            await driver.set_value("L (low)", bad)
        await driver.set_value("Joint smoothness", -1.0)
        await asyncio.sleep(0.5)
        assert in_force(demo) == Weights(L=0.2)
        assert driver.notified("Value refused") and watcher.notified("You are watching")
        assert demo.gate is not None and demo.gate.counts["value"] == 5
        assert demo.loop.cycles > cycles and demo.loop.running
        assert "L 0.2" in demo.status.text.content
        # The trade-off plot got the pan's H and L rows.
        data = plot_data(demo.loop)
        assert data is not None
        _, h_rows, l_rows = data.task_rows
        assert np.nanmax(h_rows) > 0 and np.nanmax(l_rows) > 0
        # Back to the paper's, for every browser.
        await driver.click("Reset to the paper's weights")
        await eventually(lambda: in_force(demo) == PAPER_WEIGHTS)
        await eventually(lambda: watcher.values.get(watcher_l) == PAPER_WEIGHTS.L)
        for client, receiver in ((driver, r1), (watcher, r2)):
            receiver.cancel()
            await client.close()

    run(scenario())
