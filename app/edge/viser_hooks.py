"""The message gate's hooks in viser's module namespace, and which gate judges which port.

viser (1.1.1) gives no hook of its own, so the gate (app/edge/gate.py) is put at viser's two
narrowest points, in viser's namespace only (private points: pyproject pins viser < 1.2):

* the websocket handshake (``process_request`` of viser's ``websockets.serve`` call): the gate's
  :meth:`~app.edge.gate.MessageGate.check_request` refuses a request with 403 before viser sees a
  connection, and its :meth:`~app.edge.gate.MessageGate.answer` answers the few plain requests of ours;
* the per-connection message consumer (``viser.infra._infra._message_consumer``): each message is
  judged by the gate's ``admit`` before viser dispatches it, after ``--delay-ms`` (app.edge.delay).

A port without a gate (another viser server in the process) passes through unchanged. The same
install puts app.edge.viser_buffer's thread-safe event into viser's message buffers.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import websockets
import websockets.asyncio.server
from viser.infra import _infra

from app.edge import viser_buffer
from app.edge.delay import delay_incoming, install_hook

log = logging.getLogger("hisar.demo")

_GATES: dict[int, Any] = {}  # port -> its MessageGate
_GATES_LOCK = threading.Lock()
_INSTALLED = False
_original_consumer = _infra._message_consumer


def register(port: int, gate: Any) -> None:
    """``gate`` judges every connection to ``port`` from now on (the hooks go in first)."""
    _install_hooks()
    with _GATES_LOCK:
        _GATES[port] = gate


def unregister(port: int, gate: Any) -> None:
    with _GATES_LOCK:
        if _GATES.get(port) is gate:
            del _GATES[port]


def gate_for(connection: Any) -> Any:
    """The gate of the port a connection came to, or None."""
    try:
        port = connection.local_address[1]
    except (AttributeError, IndexError, TypeError, OSError):
        return None
    return _GATES.get(port)


async def _gated_consumer(websocket: Any, handle_message: Callable[[Any], None], message_class: type) -> None:
    gate = gate_for(websocket)
    if gate is None:
        await _original_consumer(websocket, handle_message, message_class)
        return
    if gate.server is None:  # a connection before the server is up: refused
        await websocket.close(1013, "starting")
        return
    live = gate.server._websock_server._live_connections
    client_id = next((cid for cid, conn in list(live.items()) if conn is websocket), None)

    def handle(item: tuple[float, Any]) -> None:
        arrived, message = item
        gate.arrived[client_id] = arrived  # when it came, before any injected delay (app.edge.latency)
        handle_message(message)

    deliver = delay_incoming(gate.delay.for_client(client_id), handle)  # --delay-ms (app.edge.delay)
    while True:
        raw = await websocket.recv()
        assert isinstance(raw, bytes)
        message = message_class.deserialize(raw)
        if client_id is not None and gate.admit(client_id, message):
            deliver((time.monotonic(), message))
        # Yield after every message (recv() returns without yielding while frames are buffered, so a
        # flooding client would hold the event loop), and read a flooding client no faster than a few
        # times its budget: its socket waits meanwhile, and TCP slows the flood down at its source.
        await asyncio.sleep(gate.pace(client_id) if client_id is not None else 0.0)


def _gated_serve(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
    def checked(connection: Any, request: Any) -> Any:
        gate = gate_for(connection)
        if gate is not None:
            refusal = gate.check_request(request.headers)
            if refusal is not None:
                gate._drop("handshake")
                log.warning("refused a request: %s", refusal)
                return connection.respond(403, refusal + "\n")
            answer = gate.answer(request.path, request.headers)
            if answer is not None:
                return connection.respond(answer[0], answer[1])
        return process_request(connection, request) if process_request is not None else None

    return websockets.asyncio.server.serve(handler, *args, process_request=checked, **kwargs)


class _Namespace:
    """A module seen through a few replaced attributes (for viser's ``websockets`` name only)."""

    def __init__(self, real: Any, **replaced: Any) -> None:
        self._real = real
        self.__dict__.update(replaced)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real, name)


def _install_hooks() -> None:
    """Replace viser's consumer, its producer (app.edge.delay) and its ``websockets`` name, once."""
    global _INSTALLED
    with _GATES_LOCK:
        if _INSTALLED:
            return
        _infra._message_consumer = _gated_consumer
        install_hook(gate_for)
        server_module = _Namespace(websockets.asyncio.server, serve=_gated_serve)
        _infra.websockets = _Namespace(websockets, asyncio=_Namespace(websockets.asyncio, server=server_module))
        viser_buffer.install()  # (not a gate's hook: viser's buffers filled from our threads, safely)
        _INSTALLED = True


def install_hooks() -> None:
    """Put the hooks in place before a ViserServer starts (its handshake check needs them then)."""
    _install_hooks()
