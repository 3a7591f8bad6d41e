"""End-to-end latency seen by a client, with and without an injected delay (``--delay-ms``, app.edge.delay).

    python -m bench.latency [--drags 8] [--delay-ms 0 150]

A raw viser client (bench.wsclient: the browser's protocol without a browser, so no drawing time)
drags the gizmo from rest and times, on its own clock, the drag's message leaving to the first scene
window that shows the arm moving: the client's input, the gate, the control loop's cycle, the
publisher and the way back. With N ms injected each way it should grow by 2N. A real page adds its
drawing time (hundreds of ms where WebGL runs in software): the panel's latency row measures that
(app.edge.latency's stamps the page echoes).
"""

from __future__ import annotations

import argparse
import asyncio

import numpy as np

from app.edge.delay import InjectedDelay
from app.server import DemoConfig, DemoServer
from bench.wsclient import RawClient, run


def round_trips(delay_s: float, drags: int) -> list[float]:
    server = DemoServer(DemoConfig(port=0))
    server.start()
    server.gate.delay = InjectedDelay(delay_s)  # before the client connects: its lines are made then

    async def scenario() -> list[float]:
        client = RawClient(f"ws://127.0.0.1:{server.port}", "latency")
        await client.connect()
        receiver = asyncio.create_task(client.receive())
        await client.wait_for_element("Stop", timeout=30.0)
        times = []
        try:
            for k in range(drags):
                if not await client.wait_until_still(quiet=0.5, timeout=30.0):
                    break
                trial = await client.drag((0.004 * (-1) ** k, 0, 0), hold=0.4, response_timeout=5.0)
                if trial.response_received == trial.response_received:  # (NaN: the arm never moved)
                    times.append(trial.response_received - trial.sent)
        finally:
            await client.close()
            receiver.cancel()
        return times

    try:
        return run(scenario())
    finally:
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drags", type=int, default=8)
    parser.add_argument("--delay-ms", type=float, nargs="+", default=[0.0, 150.0])
    args = parser.parse_args()
    print("injected each way   drags   drag -> scene update: p50      p95")
    for delay_ms in args.delay_ms:
        times = np.array(round_trips(delay_ms / 1e3, args.drags)) * 1e3
        p50, p95 = (np.percentile(times, q) for q in (50, 95)) if len(times) else (np.nan, np.nan)
        print(f"{delay_ms:12.0f} ms   {len(times):5d}   {p50:24.0f} ms {p95:6.0f} ms")


if __name__ == "__main__":
    main()
