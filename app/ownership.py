"""Control ownership: one browser drives, the others watch.

The first browser to connect drives (unless a control token is set: then only a browser that
entered it may). Any other browser may take control; taking it, or the driver leaving, stops the
robot (a latched stop, so that the new driver resumes deliberately).
"""

from __future__ import annotations

import hmac
import threading
from collections.abc import Callable


class ControlOwnership:
    """Who drives. Thread-safe; GUI callbacks ask :meth:`may_drive` before queueing a command."""

    def __init__(self, token: str | None = None, on_change: Callable[[int | None, int | None], None] | None = None):
        if token is not None and not token.strip():
            raise ValueError("the control token must not be empty")
        self.token = token
        self._driver: int | None = None
        self._lock = threading.Lock()
        self._on_change = on_change  # (previous driver, new driver)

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
        if self.token is not None and not (token is not None and hmac.compare_digest(token, self.token)):
            return "wrong control token"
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
