"""Exercise the control cycle before the robot's loop starts: the kernels compiled, the cycle timed.

The first cycle that reaches a kernel (hisar.jit) compiles it, or loads it from numba's cache: a
second or more the first time after a change, tens of milliseconds after that. A loop that did this
on the robot's first cycles would stall, and the server's watchdog would stop it. So a process that is
about to run the loop first runs a scratch teleoperator (its own simulation, never the robot's)
through a jog in each view mode, with the horizon kept and at rest: every kernel of the cycle is
then ready, and the cycle's time is measured on the way (what the start-up check reports).
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar.geometry import Geometry
from hisar.modes import BUILT_IN
from hisar.monitor import InvariantMonitor
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator

_READY: set[str] = set()  # the arms whose cycle this process has exercised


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
    _READY.add(teleop.sim.geometry.arm)
    return np.array(times)


def ensure_ready(geometry: Geometry | None = None) -> None:
    """:func:`exercise` once per process and arm: the kernels compiled (or loaded) before a loop runs."""
    if (geometry or Geometry()).arm not in _READY:
        exercise(geometry)
