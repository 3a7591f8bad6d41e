"""Control ownership: one browser drives, the others watch.

The first browser to connect drives (unless a control token is set: then only a browser that
entered it may). Any other browser may take control; taking it, or the driver leaving, stops the
robot (a latched stop, so that the new driver resumes deliberately).

Wrong tokens are throttled for everyone at once (a guesser can reconnect as a new browser): after
``FREE_FAILURES`` wrong tokens, each next attempt waits twice as long as the one before, up to
``MAX_BACKOFF_S``; the right token resets the count.
"""

from __future__ import annotations

import hmac
import threading
import time
from collections.abc import Callable

FREE_FAILURES = 3
FIRST_BACKOFF_S = 1.0
MAX_BACKOFF_S = 60.0


class TokenThrottle:
    """Exponential backoff after repeated wrong tokens, per client and overall."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.failures = 0  # overall, since the last right token
        self._next_attempt = 0.0
        self._per_client: dict[int, int] = {}

    def wait(self, client_id: int) -> float:
        """Seconds until ``client_id`` may try again (0: now)."""
        return max(0.0, self._next_attempt - self.clock())

    def failed(self, client_id: int) -> None:
        self.failures += 1
        count = self._per_client[client_id] = self._per_client.get(client_id, 0) + 1
        worst = max(self.failures, count)
        if worst >= FREE_FAILURES:
            backoff = min(MAX_BACKOFF_S, FIRST_BACKOFF_S * 2.0 ** (worst - FREE_FAILURES))
            self._next_attempt = self.clock() + backoff

    def succeeded(self) -> None:
        self.failures = 0
        self._next_attempt = 0.0
        self._per_client.clear()


class ControlOwnership:
    """Who drives. Thread-safe; the message gate and the input seam ask :meth:`may_drive`."""

    def __init__(
        self,
        token: str | None = None,
        on_change: Callable[[int | None, int | None], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        if token is not None and not token.strip():
            raise ValueError("the control token must not be empty")
        self.token = token
        self._token_bytes = token.encode("utf-8") if token is not None else None
        self._driver: int | None = None
        self._lock = threading.Lock()
        self._on_change = on_change  # (previous driver, new driver)
        self.throttle = TokenThrottle(clock)

    @property
    def driver(self) -> int | None:
        return self._driver

    def may_drive(self, client_id: int) -> bool:
        return self._driver == client_id

    def connected(self, client_id: int) -> None:
        """A new browser drives if nobody does and no token is needed."""
        if self.token is None:
            with self._lock:
                if self._driver is not None:
                    return
                self._driver = client_id
            self._changed(None, client_id)

    def request(self, client_id: int, token: str | None = None) -> str | None:
        """Take control; returns why not, or None."""
        if self._token_bytes is not None:
            with self._lock:
                wait = self.throttle.wait(client_id)
                if wait > 0:
                    return f"too many wrong tokens: try again in {wait:.0f} s"
                given = (token or "").encode("utf-8", "surrogatepass")
                if not hmac.compare_digest(given, self._token_bytes):  # bytes: any Unicode token compares
                    self.throttle.failed(client_id)
                    return "wrong control token"
                self.throttle.succeeded()
        with self._lock:
            previous = self._driver
            if previous == client_id:
                return None
            self._driver = client_id
        self._changed(previous, client_id)
        return None

    def disconnected(self, client_id: int) -> None:
        with self._lock:
            if self._driver != client_id:
                return
            self._driver = None
        self._changed(client_id, None)

    def _changed(self, previous: int | None, new: int | None) -> None:
        if self._on_change is not None:
            self._on_change(previous, new)
