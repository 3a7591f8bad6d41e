"""A raw viser client: the websocket protocol a browser speaks, without the browser.

Server to client, each websocket message is one window of viser messages (``viser.infra._infra.
_message_producer``)::

    [8 bytes] msgpack length, little-endian   [8 bytes] zstd length   [zstd(msgpack)]   [raw buffers]

where the msgpack map holds ``messages`` (dicts with a ``type``), ``timestampSec`` (the server's
``time.perf_counter()`` as the window was serialised: on Linux the system-wide monotonic clock, so a
client on the same machine can compare it with its own ``perf_counter``) and the binary buffer
lengths. Client to server, a message is plain msgpack of one dict with its ``type``. A connection
becomes a viser client (``on_client_connect``) with its first ``ViewerCameraMessage``.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import threading
import time
from collections.abc import Coroutine, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgspec
import numpy as np
import viser
import websockets
import zstandard
from numpy.typing import NDArray
from websockets.asyncio.client import ClientConnection
from websockets.typing import Subprotocol

from hisar.transforms import rotation_from_quat_wxyz

T = TypeVar("T")
SUBPROTOCOL = Subprotocol(f"viser-v{viser.__version__}")
GIZMO = "/gizmo"  # app.input.gizmo.GazeGizmo: each browser's transform controls
MOVING_PREFIXES = ("/robot/", "/camera")  # nodes app.scene.arm_view.ArmView moves with the arm
POSE_TYPES = ("SetPositionMessage", "SetOrientationMessage")


def ws_header_bytes(payload: int) -> int:
    """RFC 6455 header of an unmasked server frame carrying ``payload`` bytes."""
    return 2 if payload < 126 else 4 if payload < 65536 else 10


def camera_message() -> dict[str, Any]:
    """What a browser sends first (and whenever its camera moves)."""
    return {
        "type": "ViewerCameraMessage",
        "wxyz": (1.0, 0.0, 0.0, 0.0),
        "position": (0.15, 1.55, -0.3),
        "fov": 1.0,
        "near": 0.01,
        "far": 100.0,
        "image_height": 720,
        "image_width": 1280,
        "look_at": (-0.22, 0.3, -0.66),
        "up_direction": (0.0, 0.0, 1.0),
    }


@dataclass
class Frame:
    received: float  # client perf_counter
    sent: float  # server perf_counter (timestampSec)
    wire_bytes: int
    messages: list[dict[str, Any]]


@dataclass
class Trial:
    """One gizmo update and the first scene window that shows the arm moving in response."""

    sent: float  # client perf_counter just before the update left
    response_sent: float = float("nan")  # server perf_counter of the response window
    response_received: float = float("nan")  # client perf_counter


@dataclass
class RawClient:
    """One websocket connection that counts what it receives and, if asked, drags the gizmo."""

    url: str
    name: str
    keep_frames: bool = False
    frames: list[Frame] = field(default_factory=list)
    arrivals: list[tuple[float, int]] = field(default_factory=list)  # (received, wire bytes)
    gizmo_owner: str | None = None
    gizmo_position: NDArray[np.float64] | None = None
    gizmo_wxyz: NDArray[np.float64] | None = None
    last_motion: float = 0.0  # client time of the last window with an arm pose in it
    motion: list[float] = field(default_factory=list)  # client times of windows with an arm pose
    trials: list[Trial] = field(default_factory=list)
    _watching: Trial | None = None
    elements: dict[str, str] = field(default_factory=dict)  # GUI label -> uuid (the first of that label)
    values: dict[str, Any] = field(default_factory=dict)  # uuid -> the value the server last sent
    notifications: list[tuple[str, str]] = field(default_factory=list)  # (title, body), in arrival order
    owners: dict[str, str] = field(default_factory=dict)  # scene node -> the owner a click on it must echo
    _ws: ClientConnection | None = None
    _decompressor: zstandard.ZstdDecompressor = field(default_factory=zstandard.ZstdDecompressor)

    async def connect(self, **options: Any) -> None:
        """Open the websocket (``options`` go to ``websockets.connect``, e.g. ``origin``) and say hello."""
        self._ws = await websockets.connect(
            self.url, subprotocols=[SUBPROTOCOL], max_size=None, compression=None, open_timeout=20, **options
        )
        await self.send(camera_message())

    # -- the GUI, as a browser uses it ----------------------------------------------------------

    async def wait_for_element(self, label: str, timeout: float = 20.0) -> str:
        deadline = time.perf_counter() + timeout
        while label not in self.elements:
            assert time.perf_counter() < deadline, f"no GUI element {label!r} within {timeout} s"
            await asyncio.sleep(0.01)
        return self.elements[label]

    async def click(self, label: str) -> None:
        await self.set_value(label, True)

    async def set_value(self, label: str, value: Any) -> None:
        uuid = await self.wait_for_element(label)
        await self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    async def hold(self, label: str, hz: float = 10.0) -> None:
        """One hold message of a held button (a browser sends them at ``hz`` while it is held)."""
        uuid = await self.wait_for_element(label)
        await self.send({"type": "GuiButtonHoldMessage", "uuid": uuid, "frequency": hz})

    async def key(self, label: str) -> None:
        """A command's hotkey pressed: the browser sends this on its keydown and on every auto-repeat."""
        uuid = await self.wait_for_element(label)
        await self.send({"type": "CommandTriggerMessage", "uuid": uuid})

    def notified(self, title: str) -> bool:
        return any(t == title for t, _ in self.notifications)

    async def send(self, message: dict[str, Any]) -> None:
        assert self._ws is not None
        await self._ws.send(msgspec.msgpack.encode(message))

    async def close(self) -> None:
        if self._ws is not None:
            await self._ws.close()

    async def receive(self) -> None:
        """Read windows until the connection closes."""
        assert self._ws is not None
        try:
            async for raw in self._ws:
                now = time.perf_counter()
                assert isinstance(raw, bytes)
                self._handle(now, raw)
        except websockets.ConnectionClosed:
            pass

    def _handle(self, now: float, raw: bytes) -> None:
        size = len(raw)
        self.arrivals.append((now, size + ws_header_bytes(size)))
        inner_size = int.from_bytes(raw[:8], "little")
        compressed_size = int.from_bytes(raw[8:16], "little")
        inner = self._decompressor.decompress(raw[16 : 16 + compressed_size], max_output_size=inner_size)
        payload = msgspec.msgpack.decode(inner)
        messages: list[dict[str, Any]] = payload["messages"]
        moved = False
        for m in messages:
            kind, name = m.get("type"), m.get("name")
            props = m.get("props")
            if isinstance(name, str) and "owner" in m:
                self.owners.setdefault(name, m["owner"])
            if kind and kind.startswith("Gui") and isinstance(props, dict) and "label" in props:
                self.elements.setdefault(props["label"], m["uuid"])
                if "value" in m:
                    self.values[m["uuid"]] = m["value"]
            elif kind == "RegisterCommandMessage" and isinstance(props, dict):  # a command with its hotkey
                self.elements.setdefault(props["label"], m["uuid"])
            elif kind == "GuiUpdateMessage" and "value" in m.get("updates", {}):
                self.values[m["uuid"]] = m["updates"]["value"]
            elif kind in ("NotificationShowMessage", "NotificationUpdateMessage") and isinstance(props, dict):
                self.notifications.append((props.get("title", ""), props.get("body", "")))
            if name == GIZMO:
                if kind == "TransformControlsMessage":
                    self.gizmo_owner = m.get("owner", "")
                elif kind == "SetPositionMessage":
                    self.gizmo_position = np.asarray(m["position"], dtype=float)
                elif kind == "SetOrientationMessage":
                    self.gizmo_wxyz = np.asarray(m["wxyz"], dtype=float)
            elif kind in POSE_TYPES and isinstance(name, str) and name.startswith(MOVING_PREFIXES):
                moved = True
        if moved:
            self.last_motion = now
            self.motion.append(now)
            trial = self._watching
            if trial is not None and now > trial.sent:
                trial.response_sent, trial.response_received = float(payload["timestampSec"]), now
                self._watching = None
        if self.keep_frames:
            self.frames.append(Frame(now, float(payload["timestampSec"]), size, messages))

    def bytes_per_second(self, start: float, end: float) -> float:
        total = sum(b for t, b in self.arrivals if start <= t < end)
        return total / (end - start)

    # -- the driver: gizmo drags that start from rest, so the response is unambiguous -------------

    async def wait_until_still(self, quiet: float, timeout: float) -> bool:
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            now = time.perf_counter()
            if now - self.last_motion >= quiet and self.gizmo_position is not None and self.gizmo_wxyz is not None:
                return True
            await asyncio.sleep(0.01)
        return False

    async def drag(self, offset: Sequence[float], hold: float, response_timeout: float = 1.0) -> Trial:
        """Drag the gizmo by ``offset`` (m, in the gaze frame at rest), hold, release."""
        assert self.gizmo_position is not None and self.gizmo_wxyz is not None and self.gizmo_owner is not None
        rotation = rotation_from_quat_wxyz(self.gizmo_wxyz)
        target = self.gizmo_position + rotation @ np.asarray(offset, dtype=float)
        owner = self.gizmo_owner
        await self.send({"type": "TransformControlsDragStartMessage", "name": GIZMO, "owner": owner})
        await asyncio.sleep(0.02)  # a mouse-down comes before the first move
        trial = Trial(sent=time.perf_counter())
        self._watching = trial
        await self.send(
            {
                "type": "TransformControlsUpdateMessage",
                "name": GIZMO,
                "wxyz": tuple(float(v) for v in self.gizmo_wxyz),
                "position": tuple(float(v) for v in target),
                "owner": owner,
            }
        )
        deadline = trial.sent + response_timeout
        while self._watching is trial and time.perf_counter() < deadline:
            await asyncio.sleep(0.002)
        self._watching = None
        await asyncio.sleep(max(0.0, trial.sent + hold - time.perf_counter()))
        await self.send({"type": "TransformControlsDragEndMessage", "name": GIZMO, "owner": owner})
        self.trials.append(trial)
        return trial


def run(coroutine: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run`` on a thread of its own: a loop already running on this thread (playwright's
    sync API keeps one while a browser is open) forbids ``asyncio.run`` here."""
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, coroutine).result()


@contextlib.contextmanager
def browser_in_background(url: str, name: str = "browser", ready: str = "Stop") -> Iterator[RawClient]:
    """A raw client connected and reading on a thread of its own, from its panel's ``ready`` element on
    to the end of the ``with`` block: a browser for a server whose scene is drawn per browser."""
    client = RawClient(url, name)
    connected, stop = threading.Event(), threading.Event()
    failure: list[BaseException] = []

    async def session() -> None:
        await client.connect()
        receiver = asyncio.create_task(client.receive())
        try:
            await client.wait_for_element(ready, timeout=30.0)
            connected.set()
            while not stop.is_set():
                await asyncio.sleep(0.05)
        finally:
            receiver.cancel()
            await client.close()

    def main() -> None:
        try:
            asyncio.run(session())
        except BaseException as error:  # (raised in the caller's thread)
            failure.append(error)
            connected.set()

    thread = threading.Thread(target=main, name=f"raw-{name}", daemon=True)
    thread.start()
    connected.wait(40.0)
    if failure:
        raise failure[0]
    try:
        yield client
    finally:
        stop.set()
        thread.join(10.0)
