"""The control loop: teleoperator, controller, plant and estimator at a fixed rate.

It runs on a thread of its own (``start``), or on the main thread of a control process
(``run_here``, see app/loop/control_process.py, the server's default). Commands only enqueue;
the loop is the single writer of robot state. Deadlines sit on a fixed grid (start + k·period)
taken from the monotonic clock, so the rate does not drift; a cycle that ends past the next
deadline is an overrun, and the loop then skips to the next future deadline instead of running a
burst of late cycles. The plant always steps by the nominal period, so a stall never turns into a
catch-up jump.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.loop.dead_man import DeadMan
from app.loop.metronome import Metronome
from app.loop.recorder import LoopRecorder
from app.loop.rings import LoopRings, LoopStats, timing_stats
from app.loop.signals import LoopSignals
from hisar import commands as cmd
from hisar.calibration import CycleCalibration
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.replay import CommandSource, SessionPlayer
from hisar.simulation import HOLDING_STILL
from hisar.teleop import Teleoperator, TeleopReport

# A flood of commands (a stuck key, a hostile client) must not stall a cycle: beyond this many in one
# cycle, repeatable ones (holds, drag updates, speed) are dropped. Stops, releases and mode changes never are.
MAX_COMMANDS_PER_CYCLE = 64


def _droppable(command: cmd.Command) -> bool:
    if isinstance(command, cmd.Jog):
        return command.phase == "hold"
    if isinstance(command, cmd.GizmoTarget):
        return command.phase == "update"
    return isinstance(command, (cmd.SetSpeed, cmd.MoveInstrument))  # (a dragged tip sends a stream of them)


class ControlLoop:
    """Runs ``teleop.cycle()`` every 1/rate_hz seconds, on its own thread or the caller's."""

    def __init__(
        self,
        teleop: Teleoperator,
        rate_hz: float,
        on_cycle: Callable[[TeleopReport], None] | None = None,
        busy_wait: float = 0.0,
    ):
        if not 1 <= rate_hz <= 5000:
            raise ValueError(f"rate must be between 1 and 5000 Hz, got {rate_hz}")
        self.teleop = teleop
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / rate_hz
        self.on_cycle = on_cycle
        self.metronome = Metronome(busy_wait)  # sleeps to each deadline, or spins while the arm moves
        # Called once per period after the cycles (the control process answers the server here).
        self.service: Callable[[], None] | None = None
        # The server's watchdog: the invariants checked on every cycle, shown in the status panel.
        self.monitor: InvariantMonitor | None = None
        self.calibration: CycleCalibration | None = None  # the cycle measured before the loop started
        self.priority = "a thread of the server"  # how the loop is scheduled, for the status panel
        self.commands: queue.SimpleQueue[cmd.Command] = queue.SimpleQueue()
        self.latest: TeleopReport | None = None
        self.refusals: queue.SimpleQueue[tuple[int, str]] = queue.SimpleQueue()
        self.overruns = 0
        self.cycles = 0
        self.rings = LoopRings.for_rate(rate_hz)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hisar-control-loop", daemon=True)
        self.error: BaseException | None = None
        # A script or a recorded session feeds commands too (applied before the queue's).
        self.source: CommandSource | None = None
        self.stop_when_source_ends = False
        self.pause_when_source_ends = False  # a replay in the browser holds its last state
        self.speed, self.paused = 1.0, False  # replay pacing: cycles per period (2.0: twice real time), pause
        self._budget = 0.0  # cycles owed at the replay speed
        self.recorder = LoopRecorder()
        self.signals = LoopSignals()
        self.stalled = False  # the server's watchdog sets it (app/edge/watchdog.py); a thread loop ignores it
        self._stops_taken = 0
        self._timed = False  # the dead-man counts seconds (a late loop must not stretch it): only a timed loop's
        self._dead_man = DeadMan()

    # -- interface for other threads --------------------------------------------------------

    def submit(self, command: cmd.Command) -> None:
        """Queue a command for the next cycle (thread-safe; never touches robot state)."""
        self.commands.put(command)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self.close_recording()

    def request_stop(self) -> None:
        """Ask the loop to stop after the cycle in progress (from any thread)."""
        self._stop.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the loop stops (e.g. its source ended); True if it did."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    # -- what the server reads (the same on a ControlProcess) -------------------------------

    def refresh(self) -> None:
        """Nothing to fetch: the loop thread's state is read directly (a ControlProcess fetches it)."""

    @property
    def geometry(self) -> Geometry:
        return self.teleop.sim.geometry

    @property
    def port(self) -> NDArray[np.float64]:
        return self.teleop.sim.plant.port

    def settings(self) -> dict[str, Any]:
        """The operator settings in force: mode, speed_fraction, horizon, ..."""
        return self.teleop.settings()

    @property
    def replay_length(self) -> int | None:
        """The last cycle of the session being replayed, if a session is."""
        return self.source.last_cycle if isinstance(self.source, SessionPlayer) else None

    @property
    def source_finished(self) -> bool:
        return self.source is not None and self.source.finished

    def prepare_replay(self) -> None:
        """A replay in the browser starts paused on its first cycle and holds its last state."""
        self.run_cycles(1)
        self.paused = True
        self.pause_when_source_ends = True

    def stats(self) -> LoopStats:
        return timing_stats(self.rings, self.cycles, self.overruns, self.period)

    # -- the loop ---------------------------------------------------------------------------

    def run_cycles(self, n: int) -> None:
        """Run n cycles now on the calling thread, without timing (tests, headless replays)."""
        for _ in range(n):
            self._cycle()

    def record(self, path: Path | str) -> None:
        """Start recording at the next cycle (from rest: the motion in progress ends)."""
        self.recorder.request_start(path)

    def stop_recording(self) -> None:
        self.recorder.request_stop()

    def record_picture(self, jpeg: bytes) -> None:
        """The scope monitor's picture (JPEG, any thread), for a recording that keeps pictures (MCAP)."""
        self.recorder.picture(jpeg)

    @property
    def recording(self) -> Path | None:
        """The file recorded to (until it is closed, at the next cycle after a stop), or about to be."""
        return self.recorder.path

    def close_recording(self) -> None:
        self.recorder.close(self.teleop)

    def _refuse(self, text: str) -> None:
        self.refusals.put((self.teleop.cycle_index, text))

    def _apply(self, command: cmd.Command) -> None:
        if self._timed:
            self._dead_man.heard(command)
        self.recorder.command(self.teleop, command)
        refusal = self.teleop.submit(command)
        if refusal:
            self._refuse(refusal)

    def _take_commands(self) -> None:
        if self.signals.stops != self._stops_taken:  # first: no queued command can come before a Stop
            self._stops_taken = self.signals.stops
            if isinstance(self.source, SessionPlayer):
                self.paused = True  # a replay is only watched: Stop pauses it, and the recording stays intact
            else:
                self._apply(cmd.Stop(self.signals.stop_reason))
        if self.recorder.pending:
            self.recorder.take_request(self.teleop, self.rate_hz, self._refuse)
        if self.source is not None:
            for command in self.source.commands(self.teleop.cycle_index, self.teleop):
                self._apply(command)
            if self.source.finished and self.stop_when_source_ends:
                self._stop.set()
            if self.source.finished and self.pause_when_source_ends:
                self.paused = True
        taken = dropped = 0
        for _ in range(self.commands.qsize()):  # what is queued now; later arrivals wait a cycle
            try:
                command = self.commands.get_nowait()
            except queue.Empty:
                break
            if taken >= MAX_COMMANDS_PER_CYCLE and _droppable(command):
                dropped += 1
                continue
            taken += 1
            self._apply(command)
        if dropped:
            self._refuse(f"too many commands: {dropped} dropped in one cycle")
        if self._timed and self.source is None:  # a script's or a replay's holds cannot get lost
            lost = self._dead_man.lost(self.teleop)
            if lost is not None:
                self._apply(lost)

    def _cycle(self) -> TeleopReport:
        clock = time.perf_counter
        started = clock()
        self._take_commands()
        taken = clock()
        report = self.teleop.cycle()
        reported = clock()
        if report.refusal and report.refusal != getattr(self.latest, "refusal", None):
            self.refusals.put((report.cycle, report.refusal))
        self.latest = report
        self.cycles += 1
        self.recorder.cycle_done(report)
        cycle = report.cycle_report
        moving = cycle.qp.detail != HOLDING_STILL
        rings = self.rings
        rings.qp_times.push(cycle.qp.solve_time if moving else np.nan)  # only cycles that solved
        if moving:
            self.metronome.moved(reported)
        rings.tracking.push(report.tracking_error)
        rings.fulcrum.push(report.fulcrum_motion)
        if self.on_cycle is not None:
            self.on_cycle(report)
        if self.monitor is not None:
            self.monitor(report)
        # The stages' boundaries (stage_times makes the durations when someone reads them).
        (rings.stages_moving if moving else rings.stages_idle).push((started, taken, *cycle.stamps, reported, clock()))
        return report

    def _paced_cycles(self) -> None:
        """One cycle per period, or as many as the replay speed asks for (none while paused)."""
        if self.paused:
            return
        self._budget += self.speed
        while self._budget >= 1.0 and not self._stop.is_set():
            self._budget -= 1.0
            self._cycle()

    def run_here(self) -> None:
        """Run the timed loop on the calling thread until stopped (the control process's main thread)."""
        self._run()

    def _run(self) -> None:
        clock = time.perf_counter  # monotonic, highest resolution
        start = clock()
        deadline = start
        last_start = None
        self._timed = True
        self._dead_man.start(start)  # a motion restored from a snapshot counts from now
        try:
            while not self._stop.is_set():
                self.metronome.wait_until(deadline)
                began = clock()
                self.signals.beat(began)
                if last_start is not None:
                    self.rings.periods.push(began - last_start)
                last_start = began
                self._paced_cycles()
                self.rings.cycle_times.push(clock() - began)
                if self.service is not None:
                    self.service()
                ended = clock()
                deadline += self.period
                if ended > deadline:
                    self.overruns += 1
                    missed = int((ended - deadline) / self.period) + 1
                    deadline += missed * self.period  # back on the grid, no burst of late cycles
        except BaseException as error:  # keep the reason; the server reports it and shuts down
            self.error = error
            raise
