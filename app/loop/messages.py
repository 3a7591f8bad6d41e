"""The messages of the pipe between the server and its control process, and the typed snapshot the
loop answers with (:class:`Readout`: a new readout is one field here and its ControlLoop namesake)."""

from __future__ import annotations

import dataclasses
import queue
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.loop.control_loop import ControlLoop
from hisar import commands as cmd
from hisar.calibration import CycleCalibration
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.robot import Kinematics
from hisar.teleop import TeleopReport


def for_the_server(report: TeleopReport) -> TeleopReport:
    """The report without what only the controller reads, which is most of its pickling time.

    Gone are the linearisation (``cycle_report.kinematics`` and ``.context``, None here: Jacobians and
    geometry) and the Jacobians after the step; the poses after it stay, and everything else.
    """
    cycle = report.cycle_report
    after = Kinematics(cycle.kinematics_after.q, cycle.kinematics_after.poses, {})
    lean = cycle._replace(kinematics=None, context=None, kinematics_after=after)
    return report._replace(cycle_report=lean)


# -- the pipe's messages, server to loop ------------------------------------------------------------


@dataclass(frozen=True)
class Submit:
    command: cmd.Command


@dataclass(frozen=True)
class Want:
    """Answer with a Readout after the next period's cycles."""


@dataclass(frozen=True)
class SetPaused:
    paused: bool


@dataclass(frozen=True)
class SetSpeed:
    speed: float


@dataclass(frozen=True)
class Record:
    path: str


@dataclass(frozen=True)
class StopRecording:
    pass


@dataclass(frozen=True)
class Picture:
    """The scope monitor's picture (JPEG), for a recording that keeps pictures (MCAP)."""

    jpeg: bytes


@dataclass(frozen=True)
class Shutdown:
    pass


ToLoop = Submit | Want | SetPaused | SetSpeed | Record | StopRecording | Picture | Shutdown


# -- loop to server ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Readout:
    """What the server mirrors of the loop, as of one answer; each field has a ControlLoop namesake.

    A new readout is a field here (and its attribute on ControlLoop): :meth:`of` reads it there, and
    ControlProcess sets its own attribute of the same name.
    """

    latest: TeleopReport | None
    refusals: tuple[tuple[int, str], ...]
    rows: dict[str, NDArray[np.float64]]  # the new rows of each of LoopRings
    cycles: int
    overruns: int
    settings: dict[str, Any]
    recording: Path | None
    paused: bool
    source_finished: bool
    monitor: InvariantMonitor | None

    @classmethod
    def of(cls, loop: ControlLoop, rows: dict[str, NDArray[np.float64]]) -> Readout:
        refusals = []
        while True:
            try:
                refusals.append(loop.refusals.get_nowait())
            except queue.Empty:
                break
        return cls(
            latest=for_the_server(loop.latest) if loop.latest is not None else None,
            refusals=tuple(refusals),
            rows=rows,
            cycles=loop.cycles,
            overruns=loop.overruns,
            settings=loop.settings(),
            recording=loop.recording,
            paused=loop.paused,
            source_finished=loop.source_finished,
            monitor=dataclasses.replace(loop.monitor, last=None) if loop.monitor else None,  # (no report kept)
        )


@dataclass(frozen=True)
class Ready:
    geometry: Geometry
    port: NDArray[np.float64]
    rate_hz: float
    replay_length: int | None
    priority: str
    readout: Readout
    calibration: CycleCalibration | None = None  # the cycle measured before the loop started


@dataclass(frozen=True)
class Answer:
    readout: Readout


@dataclass(frozen=True)
class Failed:
    reason: str


@dataclass(frozen=True)
class Stopped:
    pass


FromLoop = Ready | Answer | Failed | Stopped
