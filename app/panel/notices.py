"""What every browser is told of a refusal: a notification, and the last one in the status panel.

A lost hold (the dead-man stopped a jog or a drag) is told only if the page stays silent for
``LOST_GRACE_S`` more (hisar/hold.py): a page that renders in software can stall a second between
two hold messages, and its next hold or its release says it is there. The arm stopped at the
dead-man either way; only the warning waits for the signal to be really lost.
"""

from __future__ import annotations

import queue
import time

import viser

from app.input.seam import InputSeam
from app.loop.served import ServedLoop
from app.panel.status import StatusPanel
from hisar.hold import HOLD_ECHO_S, LOST_GRACE_S
from hisar.teleop import DRAG_LOST, HOLD_LOST

REFUSAL_SHOWN_S = 6.0  # how long the last refusal stays in the status panel
NOTICE_REPEAT_S = 3.0  # the same notification is not shown again within this time


class RefusalNotices:
    """Reads the loop's refusals (publisher thread) and tells every browser."""

    def __init__(self, server: viser.ViserServer, loop: ServedLoop, seam: InputSeam, status: StatusPanel) -> None:
        self.server = server
        self.loop = loop
        self.seam = seam
        self.status = status
        self._shown_at = 0.0
        self._recent: dict[str, float] = {}
        self._lost_holds: list[tuple[float, str]] = []  # (when read, text): lost holds not told yet

    def show(self) -> None:
        """Notify every browser of each new refusal; keep the last one in the status for a while."""
        now = time.monotonic()
        while True:
            try:
                _, text = self.loop.refusals.get_nowait()
            except queue.Empty:
                break
            if text in (HOLD_LOST, DRAG_LOST):
                self._lost_holds.append((now, text))
            else:
                self._tell(text)
        still_lost = []
        for at, text in self._lost_holds:
            if self.seam.held_at > at - HOLD_ECHO_S:
                continue  # the page's hold or release came after all: it was late, not gone
            if now - at < LOST_GRACE_S:
                still_lost.append((at, text))
            else:
                self._tell(text)
        self._lost_holds = still_lost
        if self._shown_at and time.perf_counter() - self._shown_at > REFUSAL_SHOWN_S:
            self.status.show_refusal("")
            self._shown_at = 0.0

    def _tell(self, text: str) -> None:
        now = time.perf_counter()
        if now - self._recent.get(text, -1e9) < NOTICE_REPEAT_S:
            return  # the same message again: the status panel already shows it
        self._recent = {t: at for t, at in self._recent.items() if now - at < NOTICE_REPEAT_S}
        self._recent[text] = now
        title = "Motion stopped" if text in (HOLD_LOST, DRAG_LOST) else "Motion refused"  # a lost hold
        for client in list(self.server.get_clients().values()):
            client.add_notification(title, text, auto_close_seconds=4.0, color="orange")
        self.status.show_refusal(text)
        self._shown_at = time.perf_counter()
