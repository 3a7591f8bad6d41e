"""Replaying a session file: the same commands at the same cycles give the same states.

:func:`teleop_for` rebuilds the teleoperator a session started from; :class:`SessionPlayer` is the
control loop's command source during a replay; :func:`replay_headless` runs a whole session as fast
as it can and compares every checkpoint bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hisar import commands as cmd
from hisar.geometry import Geometry
from hisar.script import ScriptSetup, Step
from hisar.session import Session, SessionHeader
from hisar.simulation import Simulation, SimulationOptions
from hisar.teleop import Teleoperator, TeleopReport


def teleop_for(header: SessionHeader) -> Teleoperator:
    sim = Simulation.from_snapshot(header.state, header.geometry, 1.0 / header.rate_hz, header.solver, header.port)
    teleop = Teleoperator(sim)
    teleop.apply_settings(header.settings)
    return teleop


class CommandSource(Protocol):
    """A script or a recorded session: the commands to apply at the start of each cycle."""

    finished: bool

    def commands(self, cycle: int, teleop: Teleoperator) -> list[cmd.Command]: ...


class SessionPlayer:
    """Command source: at each cycle, the commands the recorded loop applied at that cycle."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self._by_cycle: dict[int, list[cmd.Command]] = defaultdict(list)
        for cycle, command in session.commands:
            self._by_cycle[cycle].append(command)
        self.last_cycle = session.last_cycle
        self.finished = False

    def commands(self, cycle: int, teleop: Teleoperator) -> list[cmd.Command]:
        if cycle >= self.last_cycle:
            self.finished = True  # this is the last cycle the recording ran
        return self._by_cycle.get(cycle, [])


@dataclass
class ReplayResult:
    cycles: int = 0
    checkpoints_compared: int = 0
    mismatches: list[str] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return not self.mismatches and self.checkpoints_compared > 0


def scripted_simulation(
    steps: list[Step], geometry: Geometry, dt: float, solver: str, options: SimulationOptions | None = None
) -> Simulation:
    """The simulation a script runs in: the geometry's arm, with the script's trocar, start pose and tissue
    clearance if it sets them."""
    setup = ScriptSetup.of(steps)
    options = options or SimulationOptions()
    if setup.clearance is not None:
        options = dataclasses.replace(options, tissue_clearance=setup.clearance or None)
    return options.simulation(dt, solver, geometry=geometry, port=setup.port, q0=setup.q0(geometry))


def run_offline(
    teleop: Teleoperator,
    source: CommandSource,
    max_cycles: int,
    on_cycle: Callable[[TeleopReport], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Run cycles as fast as possible until the source is finished (or max_cycles); returns the count."""
    for cycle in range(max_cycles):
        for command in source.commands(cycle, teleop):
            teleop.submit(command)
        report = teleop.cycle()
        if on_cycle is not None:
            on_cycle(report)
        if progress is not None:
            progress(cycle + 1, max_cycles)
        if source.finished:
            return cycle + 1
    return max_cycles


def replay_headless(
    session: Session,
    on_cycle: Callable[[TeleopReport], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ReplayResult:
    """Run the session's commands through a fresh teleoperator; compare each checkpoint exactly."""
    checkpoints = {cycle: (q, lam) for cycle, q, lam in session.checkpoints}
    result = ReplayResult()

    def compare(report: TeleopReport) -> None:
        if on_cycle is not None:
            on_cycle(report)
        if report.cycle in checkpoints:
            q, lam = checkpoints[report.cycle]
            result.checkpoints_compared += 1
            if not (np.array_equal(report.cycle_report.q, q) and report.cycle_report.estimator.lambda_hat == lam):
                worst = float(np.max(np.abs(report.cycle_report.q - q)))
                result.mismatches.append(f"cycle {report.cycle}: q differs by up to {worst:.3g} rad")

    player = SessionPlayer(session)
    result.cycles = run_offline(teleop_for(session.header), player, player.last_cycle + 1, compare, progress)
    return result
