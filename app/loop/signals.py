"""The loop's shared signals: a Stop and the loop's heartbeat, past every queue and pipe."""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import threading
from typing import Any

STOP_REASON_BYTES = 160


class LoopSignals:
    """Shared memory between the server and the loop, past every queue and pipe.

    The server raises a stop (``request_stop``: any browser's Stop button, the watchdog's protective
    stop); the loop takes it at the start of its next cycle, before any queued command. The loop
    beats once per period (``beat``); the server's watchdog reads the time of the last beat. Works
    the same between threads and, passed at the process's start, between processes (the clock is
    CLOCK_MONOTONIC, system-wide on Linux).
    """

    def __init__(self) -> None:
        self._stops = mp.RawValue(ctypes.c_int64, 0)
        self._reason = mp.RawArray(ctypes.c_char, STOP_REASON_BYTES)
        self._beat = mp.RawValue(ctypes.c_double, 0.0)
        self._lock = threading.Lock()  # writers of a stop (the event loop, the watchdog) are server threads

    def __getstate__(self) -> dict[str, Any]:  # to the control process: the shared memory, not the lock
        return {k: v for k, v in self.__dict__.items() if k != "_lock"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def request_stop(self, reason: str) -> None:
        with self._lock:
            self._reason.value = reason.encode("utf-8")[: STOP_REASON_BYTES - 1]
            self._stops.value += 1

    @property
    def stops(self) -> int:
        return self._stops.value

    @property
    def stop_reason(self) -> str:
        return self._reason.value.decode("utf-8", "replace")

    def beat(self, now: float) -> None:
        self._beat.value = now

    @property
    def last_beat(self) -> float:
        return self._beat.value
