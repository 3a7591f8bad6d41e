"""A hostile watcher in a process of its own: it floods the server with GUI messages for a while.

``python -m bench.flood ws://127.0.0.1:8080 --seconds 5`` alternates the client's own Mode buttons
("Zoom", "Pan") as fast as it can, as the hardening issue's repro did; it prints how many it sent.
A process of its own, so that the flood does not share the server's interpreter (and GIL) in a test.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import time

from bench.wsclient import RawClient


async def flood_mode_buttons(url: str, seconds: float) -> int:
    client = RawClient(url, "flooder")
    await client.connect()
    receiver = asyncio.create_task(client.receive())
    mode = await client.wait_for_element("Mode", timeout=30.0)
    sent = 0
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        for value in ("Zoom", "Pan"):
            await client.send({"type": "GuiUpdateMessage", "uuid": mode, "updates": {"value": value}})
            sent += 1
        await asyncio.sleep(0)  # let the receiver read, or the server's sends back up
    told = client.notified("Too many messages")
    receiver.cancel()
    await client.close()
    return sent if told else -sent  # negative: the server never said it dropped any


def _run(url: str, seconds: float) -> None:
    print(f"flood: sent {asyncio.run(flood_mode_buttons(url, seconds))}")


def start_flood(url: str, seconds: float) -> mp.process.BaseProcess:
    """The flood in a child process (bounded by ``seconds``; terminate it sooner if you like)."""
    process = mp.get_context("spawn").Process(target=_run, args=(url, seconds), daemon=True)
    process.start()
    return process


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    print(asyncio.run(flood_mode_buttons(args.url, args.seconds)))


if __name__ == "__main__":
    main()
