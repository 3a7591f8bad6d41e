"""The driving scenario every offline section shares: jog each view mode back and forth from home.

Commands go through :class:`hisar.teleop.Teleoperator` exactly as the GUI's hold-to-move buttons
send them (a hold renewed well inside the dead-man timeout), so each cycle's task carries the small
per-cycle increment, ramp and smoothing term of real teleoperation. Each direction is followed by
its opposite, so the arm stays near home however many cycles run.
"""

from __future__ import annotations

from dataclasses import dataclass

from hisar import commands as cmd
from hisar.simulation import Simulation
from hisar.tasks import Mode
from hisar.teleop import Teleoperator

CONTROL_DT = 1e-3  # s: the 1 kHz loop that the load section runs
SEGMENT_S = 1.0  # s of jogging in one direction
HOLD_EVERY_S = 0.1  # s between hold messages (the GUI sends 10 Hz; the dead-man timeout is 0.4 s)


def jog_schedule(mode: Mode) -> tuple[tuple[int, ...], ...]:
    """Each DOF of the mode (ModeSpec.dofs) forwards then back: pan (1, 0), (-1, 0), (0, 1), (0, -1)."""
    n = len(mode.spec.dofs)
    units = [tuple(int(i == k) for i in range(n)) for k in range(n)]
    return tuple(d for unit in units for d in (unit, tuple(-v for v in unit)))


@dataclass
class JogDriver:
    """Submits this cycle's jog command (if any) to a teleoperator in ``mode``."""

    teleop: Teleoperator
    mode: Mode
    dt: float = CONTROL_DT

    def __post_init__(self) -> None:
        self.teleop.submit(cmd.SetMode(self.mode))
        self._segment = max(1, round(SEGMENT_S / self.dt))
        self._hold_every = max(1, round(HOLD_EVERY_S / self.dt))
        self._directions = jog_schedule(self.mode)

    def before_cycle(self, i: int) -> None:
        if i % self._hold_every == 0 or i % self._segment == 0:
            direction = self._directions[(i // self._segment) % len(self._directions)]
            self.teleop.submit(cmd.Jog(direction, "hold"))


def make_teleop(mode: Mode, solver: str | None = None, sim: Simulation | None = None) -> tuple[Teleoperator, JogDriver]:
    """A fresh simulation at home (1 kHz), its teleoperator and the jog driver for ``mode``."""
    if sim is None:
        sim = Simulation(dt=CONTROL_DT) if solver is None else Simulation(dt=CONTROL_DT, solver=solver)
    teleop = Teleoperator(sim)
    return teleop, JogDriver(teleop, mode, sim.dt)
