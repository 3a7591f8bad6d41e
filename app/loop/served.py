"""What the server and its panels use of a control loop, whether it runs in a thread or a process."""

from __future__ import annotations

import queue
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from app.loop.rings import LoopRings, LoopStats
from app.loop.signals import LoopSignals
from hisar import commands as cmd
from hisar.calibration import CycleCalibration
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.teleop import TeleopReport


class ServedLoop(Protocol):
    """What the server and its panels use of a control loop: a ControlLoop (a thread of the server)
    or a ControlProcess (the loop in a process of its own) alike."""

    rate_hz: float
    priority: str
    calibration: CycleCalibration | None  # the moving cycle measured before the loop started
    signals: LoopSignals
    stalled: bool
    rings: LoopRings
    latest: TeleopReport | None
    refusals: queue.SimpleQueue[tuple[int, str]]
    monitor: InvariantMonitor | None
    error: BaseException | None
    cycles: int
    overruns: int
    paused: bool
    speed: float

    @property
    def geometry(self) -> Geometry: ...
    @property
    def port(self) -> NDArray[np.float64]: ...
    @property
    def running(self) -> bool: ...
    @property
    def recording(self) -> Path | None: ...
    @property
    def source_finished(self) -> bool: ...
    @property
    def replay_length(self) -> int | None: ...

    def start(self) -> None: ...
    def stop(self, timeout: float = 2.0) -> None: ...
    def submit(self, command: cmd.Command) -> None: ...
    def refresh(self) -> None: ...
    def settings(self) -> dict[str, Any]: ...
    def stats(self) -> LoopStats: ...
    def record(self, path: Path | str) -> None: ...
    def stop_recording(self) -> None: ...
    def record_picture(self, jpeg: bytes) -> None: ...
    def prepare_replay(self) -> None: ...
