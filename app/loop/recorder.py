"""A loop's session recording: asked for from any thread, started and stopped by the loop itself
between two cycles (from rest: the motion in progress ends), so that a recording replays exactly."""

from __future__ import annotations

import collections
from collections.abc import Callable
from pathlib import Path

from hisar import commands as cmd
from hisar.session import SessionHeader, SessionWriter
from hisar.teleop import Teleoperator, TeleopReport
from hisar.weights import PAPER_WEIGHTS

PICTURES_QUEUED = 4  # (a picture comes every 40 ms or more; a cycle takes them all)


class LoopRecorder:
    """The session file a loop writes to, if any: its commands and each cycle's checkpoint."""

    def __init__(self) -> None:
        self.writer: SessionWriter | None = None
        self._start = 0  # the teleoperator's cycle of the recording's first cycle
        self._request: tuple[str, Path | None] | None = None
        # The monitor's pictures, from the server's threads or its pipe: written between two cycles.
        self._pictures: collections.deque[bytes] = collections.deque(maxlen=PICTURES_QUEUED)

    def request_start(self, path: Path | str) -> None:
        self._request = ("start", Path(path))

    def request_stop(self) -> None:
        self._request = ("stop", None)

    @property
    def path(self) -> Path | None:
        """The file recorded to (until it is closed, at the next cycle after a stop), or about to be."""
        if self._request is not None:
            action, path = self._request
            if action == "start":
                return path
        return self.writer.path if self.writer is not None else None

    @property
    def pending(self) -> bool:
        return self._request is not None

    def close(self, teleop: Teleoperator) -> None:
        if self.writer is not None:
            self.writer.close(teleop.cycle_index - self._start - 1)  # the last cycle run
            self.writer = None

    def take_request(self, teleop: Teleoperator, rate_hz: float, refuse: Callable[[str], None]) -> None:
        """Start or stop as asked (the loop calls this before a cycle's commands)."""
        request, self._request = self._request, None
        if request is None:
            return
        action, path = request
        self.close(teleop)
        if action != "start" or path is None:
            return
        sim = teleop.sim
        if not sim.replayable:  # a session file holds the ideal port's state, exact readings, Fig. 3's λ̂
            refuse("recording needs the ideal port, exact readings, two-line λ̂")
            return
        teleop.end_motion()
        header = SessionHeader(
            rate_hz=rate_hz,
            solver=sim.controller.solver,
            geometry=sim.geometry,
            port=sim.plant.port,
            state=sim.snapshot(),
            settings=teleop.settings(),
        )
        try:
            self.writer = SessionWriter(path, header)
        except OSError as error:  # an unwritable place must not stop the robot's loop
            refuse(f"cannot record to {path}: {error.strerror or error}")
            return
        self._start = teleop.cycle_index
        if teleop.weights != PAPER_WEIGHTS:  # (a reader that predates live weights then refuses the file)
            self.writer.command(0, cmd.SetWeights(teleop.weights))

    def command(self, teleop: Teleoperator, command: cmd.Command) -> None:
        if self.writer is not None:
            self.writer.command(teleop.cycle_index - self._start, command)

    def picture(self, jpeg: bytes) -> None:
        if self.writer is not None:
            self._pictures.append(jpeg)

    def cycle_done(self, report: TeleopReport) -> None:
        if self.writer is not None:
            while self._pictures:
                self.writer.picture(report.cycle - self._start, self._pictures.popleft())
            cycle = report.cycle_report
            tissue = report.tissue.distance if report.tissue is not None else None
            at = report.cycle - self._start
            self.writer.cycle_done(at, cycle.q, cycle.estimator.lambda_hat, tissue, report=report)
