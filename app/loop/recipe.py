"""What loop to run, in a form that crosses a process boundary: the control process builds it."""

from __future__ import annotations

from dataclasses import dataclass, field

from app.loop.control_loop import ControlLoop
from hisar.arm import DEFAULT_ARM
from hisar.calibration import ensure_ready
from hisar.control.controller import DEFAULT_SOLVER
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.replay import SessionPlayer, scripted_simulation, teleop_for
from hisar.script import ScriptRunner, load_script
from hisar.session import read_session
from hisar.simulation import SimulationOptions
from hisar.teleop import Teleoperator


@dataclass(frozen=True)
class LoopRecipe:
    """What loop to run, in a form that crosses a process boundary (the child builds it)."""

    rate_hz: float
    solver: str = DEFAULT_SOLVER
    replay: str | None = None  # a recorded session to replay
    script: str | None = None  # a script to run
    record: str | None = None  # record from the first cycle to this file
    stop_when_source_ends: bool = False
    options: SimulationOptions = field(default_factory=SimulationOptions)  # port model, encoder noise, estimators
    arm: str = DEFAULT_ARM  # hisar.arm.ARMS; a replay takes the recorded one

    def check(self) -> None:
        """Read the files it names, raising their format errors (SessionFormatError, ScriptError)."""
        if self.replay:
            read_session(self.replay)
        if self.script:
            load_script(self.script)

    def build(self, busy_wait: float = 0.0) -> ControlLoop:
        """The loop, with its command source and, as the server's watchdog, an invariant monitor."""
        if self.replay:
            session = read_session(self.replay)
            loop = ControlLoop(teleop_for(session.header), session.header.rate_hz, busy_wait=busy_wait)
            loop.source = SessionPlayer(session)
        else:
            steps = load_script(self.script) if self.script else []
            sim = scripted_simulation(steps, Geometry.for_arm(self.arm), 1.0 / self.rate_hz, self.solver, self.options)
            loop = ControlLoop(Teleoperator(sim), self.rate_hz, busy_wait=busy_wait)
            if self.script:
                loop.source = ScriptRunner(steps, self.rate_hz)
        loop.stop_when_source_ends = self.stop_when_source_ends and loop.source is not None
        if self.record:
            loop.record(self.record)
        loop.monitor = InvariantMonitor()
        # Before the loop's first cycle: the kernels compiled or loaded, on a scratch teleoperator
        # (a first cycle that compiled them would stall for seconds, and the watchdog would stop it).
        ensure_ready(loop.geometry)
        return loop
