"""Exercise the control cycle before the robot's loop starts: the kernels compiled, the cycle timed.

The first cycle that reaches a kernel (hisar.jit) compiles it, or loads it from numba's cache: a
second or more the first time after a change, tens of milliseconds after that. A loop that did this
on the robot's first cycles would stall, and the server's watchdog would stop it. So a process that is
about to run the loop first runs a scratch teleoperator (its own simulation, never the robot's)
through a jog in each view mode, with the horizon kept and at rest: every kernel of the cycle is
then ready, and the moving cycle's time is measured on the way (:class:`CycleCalibration`: the rate
this machine can hold, which the server's start-up check compares with the rate asked for).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar.geometry import Geometry
from hisar.modes import BUILT_IN
from hisar.monitor import InvariantMonitor
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator

# A served loop's cycle is the teleoperator's plus its own bookkeeping (commands, report, rings):
# measured stage medians while moving, 46 of 197 µs (headless pan-square at 1 kHz, 2026-12-20).
LOOP_OVERHEAD = 1.3


class CycleCalibration(NamedTuple):
    """The teleoperator's moving cycle as measured before the loop starts (s)."""

    cycles: int
    median: float
    p99: float

    @property
    def holds_hz(self) -> float:
        """The highest rate (Hz, rounded down to 10) at which 99 % of cycles fit their period, with the
        loop's own bookkeeping (LOOP_OVERHEAD) added."""
        return 10.0 * math.floor(0.1 / (LOOP_OVERHEAD * self.p99)) if self.p99 > 0 else math.inf

    def describe(self) -> str:
        return f"moving cycle {self.median * 1e6:.0f} µs median, {self.p99 * 1e6:.0f} µs p99 at start"


_READY: dict[str, CycleCalibration] = {}  # per arm: the cycle this process has exercised


def exercise(geometry: Geometry | None = None, dt: float = 1e-3, cycles_per_mode: int = 60) -> NDArray[np.float64]:
    """Run a scratch teleoperator through each view mode's first jog direction (and a rest) on
    ``geometry``'s arm at period ``dt``; the seconds each moving cycle took, in order."""
    teleop = Teleoperator(Simulation(geometry, dt=dt))
    monitor = InvariantMonitor()  # (the loop's watchdog runs kernels of its own)
    times = []
    clock = time.perf_counter
    for horizon in (False, True):
        teleop.submit(cmd.SetHorizon(horizon))
        for mode in BUILT_IN:
            teleop.submit(cmd.SetMode(mode))
            direction = next(iter(mode.spec.jog.values()))
            for i in range(cycles_per_mode):
                if i % 20 == 0:
                    teleop.submit(cmd.Jog(direction, "hold"))
                start = clock()
                monitor(teleop.cycle())
                times.append(clock() - start)
            teleop.submit(cmd.Jog(direction, "release"))
            for _ in range(5):  # at rest: the cycle without a QP
                monitor(teleop.cycle())
    return np.array(times)


def ensure_ready(geometry: Geometry | None = None) -> CycleCalibration:
    """:func:`exercise` once per process and arm: the kernels compiled (or loaded) before a loop runs.
    Its measure, from the second pass (the first compiles, or loads the cache)."""
    arm = (geometry or Geometry()).arm
    if arm not in _READY:
        exercise(geometry)
        times = exercise(geometry)
        _READY[arm] = CycleCalibration(len(times), float(np.median(times)), float(np.percentile(times, 99)))
    return _READY[arm]
