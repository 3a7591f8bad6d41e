"""The message gate: what each browser may send, checked before viser runs any handler.

viser (1.1.1) gives no hook for this. It accepts every websocket whatever its ``Origin``, serves any
``Host``, applies a ``GuiUpdateMessage`` to any property of any element it names (``update_cb`` too),
buffers uploads of any size, and runs every client's callbacks first come, first served on one event
loop and one thread pool. So the gate is put at viser's two narrowest points (app/edge/viser_hooks.py):
the websocket handshake, where :meth:`MessageGate.check_request` refuses a request whose ``Host`` is
not an address this server answers to, or an upgrade whose ``Origin`` is not this server's page, and
:meth:`MessageGate.answer` answers the few plain requests of our own (:meth:`MessageGate.add_route`: a
click on the scope monitor's image map, a latency stamp's echo), for this server's host and from its
own page only; and the per-connection message consumer, where :meth:`MessageGate.admit` judges each
message before viser dispatches it.

The rules, in order: a Stop button press is acted on at once, on the event loop, and goes no
further (no callback queue can delay it); uploads, forms and share requests are refused; a
client over its message budget has the rest dropped (and is told, alone) and its socket is read
no faster than a few times its budget; a GUI update may carry
only a ``value``, for an element the client may use, of the element's own type and range; a
watcher's messages to driver-only elements and the gizmo are dropped.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import viser
from viser import _messages as vm

from app.edge import viser_hooks
from app.edge.delay import NO_DELAY, InjectedDelay
from app.edge.viser_hooks import install_hooks

__all__ = ["MessageGate", "allowed_hosts", "install_hooks", "value_refusal"]

log = logging.getLogger("hisar.demo")

# A browser sends at most ~60 camera updates, ~20 GUI messages and ~60 drag updates per second; a
# client beyond this budget is flooding, and the rest of its second is dropped.
MESSAGES_PER_SECOND = 200.0
MESSAGE_BURST = 400.0
# A flooding client's socket is read no faster than this (after a burst): what is read beyond the
# budget is dropped, and the rest waits in TCP, costing the event loop nothing.
READS_PER_SECOND = 4 * MESSAGES_PER_SECOND
READ_BURST_S = 0.5
NOTICE_INTERVAL_S = 2.0  # a client is told of its dropped messages at most this often
MAX_TEXT_LENGTH = 256

# Messages no control of ours needs: uploads (no element takes files), forms, viser's share tunnel.
REFUSED_TYPES = (
    vm.FileTransferStartUpload,
    vm.FileTransferPart,
    vm.GuiFormSubmitMessage,
    vm.GuiFormDirtyMessage,
    vm.ShareUrlRequest,
    vm.ShareUrlDisconnect,
)
# The gizmo's messages: a watcher's are dropped (its gizmo is hidden; these would be forged).
GIZMO_TYPES = (
    vm.TransformControlsUpdateMessage,
    vm.TransformControlsDragStartMessage,
    vm.TransformControlsDragEndMessage,
)
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")


@dataclass
class _Budget:
    """A token bucket of messages per second for one client."""

    tokens: float = MESSAGE_BURST
    updated: float = field(default_factory=time.monotonic)
    dropped: int = 0
    told: float = 0.0
    read_at: float = 0.0  # when the next read is due (pacing)

    def take(self, now: float) -> bool:
        self.tokens = min(MESSAGE_BURST, self.tokens + (now - self.updated) * MESSAGES_PER_SECOND)
        self.updated = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        self.dropped += 1
        return False


def allowed_hosts(host: str, extra: Iterable[str] = ()) -> frozenset[str]:
    """The host names a request may carry: the address listened on, loopback names for a loopback
    server, and the names given for a proxy. A server on every interface (0.0.0.0 or ::) answers
    to the names given only, plus loopback: a DNS-rebound name is never one of them."""
    names = {host.strip("[]").lower(), *(name.strip("[]").lower() for name in extra)}
    if host in LOOPBACK_NAMES or host in ("0.0.0.0", "::", ""):
        names.update(LOOPBACK_NAMES)
    names.discard("0.0.0.0")
    names.discard("::")
    return frozenset(names)


def _host_name(value: str) -> str:
    """``Host`` header or URL netloc without its port: 'localhost:8080' -> 'localhost', '[::1]:80' -> '::1'."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1 : value.find("]")] if "]" in value else value
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


class MessageGate:
    """One server's rules for incoming messages (install with :meth:`install` once its port is known).

    ``may_drive(client_id)`` says who drives; ``on_stop(client_id)`` is called on the event loop for
    every Stop press; ``notify(client_id, title, body)`` tells one client why its message was dropped.
    """

    def __init__(
        self,
        server: viser.ViserServer | None,
        may_drive: Callable[[int], bool],
        on_stop: Callable[[int], None],
        notify: Callable[[int, str, str], None],
        hosts: frozenset[str],
        on_watcher: Callable[[int], None] | None = None,
    ) -> None:
        self.server = server  # set once it exists: the handshake check comes before it
        self.may_drive = may_drive
        self.on_stop = on_stop
        self.notify = notify
        self.on_watcher = on_watcher  # told when a watcher's message is dropped (it says why, rate-limited)
        self.hosts = hosts
        self._stop_buttons: set[str] = set()
        self._open_to_all: set[str] = set()  # elements a watcher may use (Take control, its own view)
        self._budgets: dict[int, _Budget] = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}  # what was dropped, by reason (tests and the log read it)
        self.port: int | None = None
        self._routes: dict[str, Callable[[str, str], int]] = {}
        self.delay: InjectedDelay = NO_DELAY  # --delay-ms, each way (app.edge.delay)
        self.arrived: dict[int | None, float] = {}  # each client's last admitted message: when it came

    # -- which elements are whose -----------------------------------------------------------

    def stop_button(self, handle: viser.GuiButtonHandle) -> None:
        """A Stop button: its presses are acted on by the gate itself, ahead of everything."""
        self._stop_buttons.add(handle._impl.uuid)

    def open_to_all(self, *handles: Any) -> None:
        """Elements a watcher may use too: they change nothing shared (Take control is throttled)."""
        self._open_to_all.update(handle._impl.uuid for handle in handles)

    # -- the handshake ----------------------------------------------------------------------

    def check_request(self, headers: Any) -> str | None:
        """Why a request (page or websocket upgrade) is refused, or None."""
        host = _host_name(headers.get("Host", ""))
        if host not in self.hosts:
            return f"this server does not answer to the host {host!r}"
        origin = headers.get("Origin")
        # Browsers send Origin on every websocket; a tool on this machine may omit it. Our page's
        # origin is the host and port the browser asked for (Host), whatever port a proxy or a
        # container maps: another page on the same machine (another port) is another origin.
        if headers.get("Upgrade", "").lower() == "websocket" and origin is not None:
            parts = urlsplit(origin)
            same = parts.netloc.lower() == headers.get("Host", "").strip().lower()
            if parts.scheme not in ("http", "https") or not same:
                return f"websocket from another page ({origin}) refused"
        return None

    def add_route(self, prefix: str, handler: Callable[[str, str], int]) -> None:
        """Answer plain requests for paths under ``prefix``: ``handler(rest of the path, query)`` gives
        the HTTP status (it runs on viser's event loop: it must be quick)."""
        self._routes[prefix] = handler

    def answer(self, path: str, headers: Any) -> tuple[int, str] | None:
        """The status and text for a request of ours (its host already checked), or None (viser's)."""
        parts = urlsplit(path)
        prefix = next((p for p in self._routes if parts.path.startswith(p)), None)
        if prefix is None:
            return None
        # A link followed from our own page says same-origin; a request another page makes does not
        # (a browser that sends no Sec-Fetch-Site still needs the token, which only our page has).
        site = headers.get("Sec-Fetch-Site")
        if site is not None and site != "same-origin":
            self._drop("cross-site request")
            return 403, f"a request from another page ({site}) refused"
        try:
            status = self._routes[prefix](parts.path[len(prefix) :], parts.query)
        except Exception:  # a handler's fault is a refusal, never the server's end
            log.exception("request %s failed", parts.path)
            return 500, "failed"
        return status, ""

    # -- messages ---------------------------------------------------------------------------

    def admit(self, client_id: int, message: Any) -> bool:
        """Whether viser may dispatch ``message`` from ``client_id`` (Stop presses are handled here)."""
        kind = type(message)
        if kind is vm.GuiUpdateMessage and message.uuid in self._stop_buttons:
            self.on_stop(client_id)
            return False
        if isinstance(message, REFUSED_TYPES):
            if kind is vm.FileTransferStartUpload:
                self._tell(client_id, "Upload refused", "This page takes no files.")
            return self._drop("refused type")
        now = time.monotonic()
        with self._lock:
            budget = self._budgets.setdefault(client_id, _Budget())
            admitted = budget.take(now)
            tell = not admitted and now - budget.told > NOTICE_INTERVAL_S
            if tell:
                budget.told, dropped, budget.dropped = now, budget.dropped, 0
        if not admitted:
            if tell:
                self._tell(client_id, "Too many messages", f"{dropped} messages from this page dropped.")
            return self._drop("over budget")
        if isinstance(message, GIZMO_TYPES):
            return self.may_drive(client_id) or self._watcher(client_id)
        if kind is vm.GuiUpdateMessage:
            return self._admit_update(client_id, message)
        if kind in (vm.GuiButtonHoldMessage, vm.CommandTriggerMessage):
            return message.uuid in self._open_to_all or self.may_drive(client_id) or self._watcher(client_id)
        return True

    def _watcher(self, client_id: int) -> bool:
        if self.on_watcher is not None:
            self.on_watcher(client_id)
        return self._drop("watcher")

    def _admit_update(self, client_id: int, message: vm.GuiUpdateMessage) -> bool:
        if set(message.updates) != {"value"}:
            return self._drop("property")  # a browser only ever sends a value: the rest is forged
        handle = self._element(client_id, message.uuid)
        if handle is None:
            return self._drop("unknown element")
        if message.uuid not in self._open_to_all and not self.may_drive(client_id):
            return self._watcher(client_id)
        refusal = value_refusal(handle, message.updates["value"])
        if refusal is not None:
            label = getattr(handle, "label", "a control")
            self._tell(client_id, "Value refused", f"{label}: {refusal}")
            return self._drop("value")
        return True

    def _element(self, client_id: int, uuid: str) -> Any:
        """The shared element, or this client's own, that ``uuid`` names (None for another client's)."""
        if self.server is None:
            return None
        handle = self.server.gui._gui_input_handle_from_uuid.get(uuid)
        if handle is None:
            client = self.server.get_clients().get(client_id)
            if client is not None:
                handle = client.gui._gui_input_handle_from_uuid.get(uuid)
        return handle

    def pace(self, client_id: int) -> float:
        """Seconds to wait before reading ``client_id``'s next message: at most READS_PER_SECOND after a burst."""
        with self._lock:
            budget = self._budgets.setdefault(client_id, _Budget())
            now = time.monotonic()
            budget.read_at = max(budget.read_at, now - READ_BURST_S) + 1.0 / READS_PER_SECOND
            return max(0.0, budget.read_at - now)

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._budgets.pop(client_id, None)
        self.arrived.pop(client_id, None)

    def _drop(self, reason: str) -> bool:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        return False

    def _tell(self, client_id: int, title: str, body: str) -> None:
        self.counts[f"told: {title}"] = self.counts.get(f"told: {title}", 0) + 1
        try:
            self.notify(client_id, title, body)
        except Exception:  # a client that left meanwhile
            log.debug("could not notify client %s", client_id, exc_info=True)

    # -- installation -----------------------------------------------------------------------

    def install(self, port: int) -> None:
        """Judge every connection to ``port`` from now on (app.edge.viser_hooks)."""
        self.port = port
        viser_hooks.register(port, self)

    def uninstall(self) -> None:
        if self.port is not None:
            viser_hooks.unregister(self.port, self)


def value_refusal(handle: Any, value: Any) -> str | None:
    """Why ``value`` is not one this element can take, or None (the element's own type and range)."""
    if isinstance(handle, viser.GuiButtonHandle):
        return None if isinstance(value, bool) else f"{value!r} is not a click"
    if isinstance(handle, viser.GuiCheckboxHandle):
        return None if isinstance(value, bool) else f"{value!r} is not true or false"
    if isinstance(handle, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return f"{value!r} is not a number"
        low, high = handle.min, handle.max
        if (low is not None and value < low) or (high is not None and value > high):
            return f"{value} is outside {low}–{high}"
        return None
    if isinstance(handle, (viser.GuiDropdownHandle, viser.GuiButtonGroupHandle)):
        return None if isinstance(value, str) and value in handle.options else f"{value!r} is not one of the choices"
    if isinstance(handle, viser.GuiTextHandle):
        if not isinstance(value, str):
            return f"{value!r} is not text"
        return None if len(value) <= MAX_TEXT_LENGTH else f"longer than {MAX_TEXT_LENGTH} characters"
    return f"{type(handle).__name__} takes no input here"
