"""The control loop: teleoperator, controller, plant and estimator at a fixed rate.

It runs on a thread of its own (``start``), or on the main thread of a control process
(``run_here``, see :mod:`app.control_process`, the server's default). Commands only enqueue; the
loop is the single writer of robot state. Deadlines sit
on a fixed grid (start + k·period) taken from the monotonic clock, so the rate does not drift; a
cycle that ends past the next deadline is an overrun, and the loop then skips to the next future
deadline instead of running a burst of late cycles. The plant always steps by the nominal period,
so a stall never turns into a catch-up jump.
"""

from __future__ import annotations

import ctypes
import dataclasses
import multiprocessing as mp
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.replay import CommandSource, SessionPlayer
from hisar.session import SessionHeader, SessionWriter
from hisar.simulation import HOLDING_STILL, STAGES
from hisar.teleop import Teleoperator, TeleopReport
from hisar.weights import PAPER_WEIGHTS

STATS_WINDOW = 2048  # cycles kept for the timing statistics
STAGE_WINDOW = 8192  # moving cycles, and idle ones, whose stages are kept (LoopRings.stages_moving, _idle)
# One cycle of the loop, stage by stage: its commands, the motion's step (the task), the simulation's
# stages (hisar.simulation.STAGES), the report, the loop's own bookkeeping (traces, invariant monitor).
# The rings keep each cycle's boundaries (perf_counter, s); the headless summary and the bench read them.
LOOP_STAGES = ("commands", "motion", *STAGES, "report", "bookkeeping")
# A flood of commands (a stuck key, a hostile client) must not stall a cycle: beyond this many in one
# cycle, repeatable ones (holds, drag updates, speed) are dropped. Stops, releases and mode changes never are.
MAX_COMMANDS_PER_CYCLE = 64
HISTORY_SECONDS = 10.0  # of per-cycle traces kept for the plots
SPIN_AFTER_MOTION_S = 2.0  # a loop with busy_wait spins from the first cycle that moves until this long after the last


STOP_REASON_BYTES = 160


class LoopSignals:
    """Shared memory between the server and the loop, past every queue and pipe.

    The server raises a stop (``request_stop``: any browser's Stop button, the watchdog's protective
    stop); the loop takes it at the start of its next cycle, before any queued command. The loop
    beats once per period (``beat``); the server's watchdog reads the time of the last beat. Works
    the same between threads and, passed at the process's start, between processes (the clock is
    CLOCK_MONOTONIC, system-wide on Linux).
    """

    def __init__(self) -> None:
        self._stops = mp.RawValue(ctypes.c_int64, 0)
        self._reason = mp.RawArray(ctypes.c_char, STOP_REASON_BYTES)
        self._beat = mp.RawValue(ctypes.c_double, 0.0)
        self._lock = threading.Lock()  # writers of a stop (the event loop, the watchdog) are server threads

    def __getstate__(self) -> dict[str, Any]:  # to the control process: the shared memory, not the lock
        return {k: v for k, v in self.__dict__.items() if k != "_lock"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def request_stop(self, reason: str) -> None:
        with self._lock:
            self._reason.value = reason.encode("utf-8")[: STOP_REASON_BYTES - 1]
            self._stops.value += 1

    @property
    def stops(self) -> int:
        return self._stops.value

    @property
    def stop_reason(self) -> str:
        return self._reason.value.decode("utf-8", "replace")

    def beat(self, now: float) -> None:
        self._beat.value = now

    @property
    def last_beat(self) -> float:
        return self._beat.value


class RingBuffer:
    """Fixed-size numpy ring of rows; one writer (the loop), readers take copies."""

    def __init__(self, size: int, width: int = 1) -> None:
        self.data = np.full((size, width), np.nan)
        self.count = 0

    def push(self, values: float | NDArray[np.float64]) -> None:
        self.data[self.count % len(self.data)] = values
        self.count += 1

    def extend(self, rows: NDArray[np.float64]) -> None:
        for row in rows[-len(self.data) :]:
            self.push(row)

    def latest(self, n: int | None = None) -> NDArray[np.float64]:
        """The last n rows (all held, by default), oldest first."""
        size = len(self.data)
        n = min(self.count, size if n is None else n)
        end = self.count % size
        idx = (np.arange(end - n, end)) % size
        return self.data[idx].copy()


@dataclass(frozen=True)
class LoopRings:
    """The loop's per-cycle traces and timings: written by the loop, their new rows copied to the
    server with each answer of a control process (a new trace is one field here)."""

    periods: RingBuffer  # s from one period's start to the next
    cycle_times: RingBuffer  # s of the cycles run in a period
    qp_times: RingBuffer  # s of each solve (NaN for a cycle at rest, which solves nothing)
    tracking: RingBuffer  # the gaze tracking error (m, rad: 6), for the plots (and their H, M, L rows)
    stages_moving: RingBuffer  # the boundaries of LOOP_STAGES (s) in the cycles that solved a QP
    stages_idle: RingBuffer  # ... and in those at rest (no QP: a median over both says little)
    fulcrum: RingBuffer  # the fulcrum's motion per cycle (m: 3), for the plots

    @classmethod
    def for_rate(cls, rate_hz: float) -> LoopRings:
        history = int(HISTORY_SECONDS * rate_hz)
        timing = {name: RingBuffer(STATS_WINDOW) for name in ("periods", "cycle_times", "qp_times")}
        stages = {name: RingBuffer(STAGE_WINDOW, len(LOOP_STAGES) + 1) for name in ("stages_moving", "stages_idle")}
        return cls(**timing, tracking=RingBuffer(history, 6), **stages, fulcrum=RingBuffer(history, 3))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))


@dataclass(frozen=True)
class LoopStats:
    """Timing figures over the last STATS_WINDOW cycles (seconds unless noted)."""

    cycles: int
    overruns: int
    rate_hz: float  # loop periods actually run per second (1 / mean period)
    period_median: float
    period_p99: float
    jitter_p99: float  # |period − nominal|
    cycle_median: float
    cycle_p99: float
    qp_median: float
    qp_p99: float


def stage_times(marks: RingBuffer) -> dict[str, NDArray[np.float64]]:
    """Each of LOOP_STAGES' durations (s) over the cycles a stages ring holds, and the whole "cycle"."""
    rows = marks.latest()
    durations = np.diff(rows, axis=1)
    return {
        **{name: durations[:, i] for i, name in enumerate(LOOP_STAGES)},
        "cycle": rows[:, -1] - rows[:, 0],
    }


def timing_stats(rings: LoopRings, cycles: int, overruns: int, nominal_period: float) -> LoopStats:
    """LoopStats from a loop's timing rings (a ControlLoop's, or the copies a ControlProcess keeps)."""
    periods = rings.periods.latest()[:, 0]
    cycle_times = rings.cycle_times.latest()[:, 0]
    qps = rings.qp_times.latest()[:, 0]

    def pct(x: NDArray[np.float64], p: float) -> float:
        x = x[np.isfinite(x)]
        return float(np.percentile(x, p)) if x.size else float("nan")

    median_period = pct(periods, 50)
    finite = periods[np.isfinite(periods)]
    mean_period = float(finite.mean()) if finite.size else float("nan")
    return LoopStats(
        cycles=cycles,
        overruns=overruns,
        # Periods actually run per second: the mean, not the median, so that lost cycles show.
        rate_hz=1.0 / mean_period if mean_period > 0 else float("nan"),
        period_median=median_period,
        period_p99=pct(periods, 99),
        jitter_p99=pct(np.abs(periods - nominal_period), 99),
        cycle_median=pct(cycle_times, 50),
        cycle_p99=pct(cycle_times, 99),
        qp_median=pct(qps, 50),
        qp_p99=pct(qps, 99),
    )


class ServedLoop(Protocol):
    """What the server and its panels use of a control loop: a ControlLoop (a thread of the server)
    or a ControlProcess (the loop in a process of its own) alike."""

    rate_hz: float
    priority: str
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
    def prepare_replay(self) -> None: ...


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
        if not busy_wait >= 0:
            raise ValueError(f"busy_wait must be ≥ 0 s, got {busy_wait}")
        self.teleop = teleop
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / rate_hz
        self.on_cycle = on_cycle
        # While the arm moves, the last ``busy_wait`` seconds before each deadline are spun rather
        # than slept: a vCPU that halted in a sleep wakes late and runs the next cycle slowly. Only
        # for a loop with a core of its own (app.control_process); in a thread, spinning would hold
        # the GIL from the server. At rest the loop sleeps: nothing needs precise timing then.
        self.busy_wait = float(busy_wait)
        self._spin_until = -np.inf  # perf_counter time until which the loop spins
        # Called once per period after the cycles (the control process answers the server here).
        self.service: Callable[[], None] | None = None
        # The server's watchdog: the invariants checked on every cycle, shown in the status panel.
        self.monitor: InvariantMonitor | None = None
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
        # Replay pacing: cycles per period (2.0 = twice real time) and pause.
        self.speed = 1.0
        self.paused = False
        self._budget = 0.0  # cycles owed at the replay speed
        self.recorder: SessionWriter | None = None
        self._record_start = 0
        self._recording_request: tuple[str, Path | None] | None = None
        self.signals = LoopSignals()
        self.stalled = False  # the server's watchdog sets it (see app.watchdog); a thread loop ignores it
        self._stops_taken = 0
        # The dead-man in seconds (a late loop must not stretch it): when the last hold signal of the
        # motion in progress arrived, on this clock. Only a timed loop has a clock that means anything.
        self._timed = False
        self._held_at: dict[str, float] = {}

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
        self._recording_request = ("start", Path(path))

    def stop_recording(self) -> None:
        self._recording_request = ("stop", None)

    @property
    def recording(self) -> Path | None:
        """The file recorded to (until it is closed, at the next cycle after a stop), or about to be."""
        if self._recording_request is not None:
            action, path = self._recording_request
            if action == "start":
                return path
        return self.recorder.path if self.recorder is not None else None

    def close_recording(self) -> None:
        if self.recorder is not None:
            self.recorder.close(self.teleop.cycle_index - self._record_start - 1)  # the last cycle run
            self.recorder = None

    def _handle_recording_request(self) -> None:
        request, self._recording_request = self._recording_request, None
        if request is None:
            return
        action, path = request
        self.close_recording()
        if action == "start" and path is not None:
            teleop = self.teleop
            sim = teleop.sim
            if not sim.replayable:  # a session file holds the ideal port's state, exact readings, Fig. 3's λ̂
                self.refusals.put((teleop.cycle_index, "recording needs the ideal port, exact readings, two-line λ̂"))
                return
            teleop.end_motion()
            header = SessionHeader(
                rate_hz=self.rate_hz,
                solver=sim.controller.solver,
                geometry=sim.geometry,
                port=sim.plant.port,
                state=sim.snapshot(),
                settings=teleop.settings(),
            )
            try:
                self.recorder = SessionWriter(path, header)
            except OSError as error:  # an unwritable place must not stop the robot's loop
                self.refusals.put((teleop.cycle_index, f"cannot record to {path}: {error.strerror or error}"))
                return
            self._record_start = teleop.cycle_index
            if teleop.weights != PAPER_WEIGHTS:  # (a reader that predates live weights then refuses the file)
                self.recorder.command(0, cmd.SetWeights(teleop.weights))

    def _apply(self, command: cmd.Command) -> None:
        if self._timed:
            if isinstance(command, cmd.Jog) and command.phase == "hold":
                self._held_at["jog"] = time.perf_counter()
            elif isinstance(command, cmd.GizmoTarget) and command.phase != "end":
                self._held_at["drag"] = time.perf_counter()
        if self.recorder is not None:
            self.recorder.command(self.teleop.cycle_index - self._record_start, command)
        refusal = self.teleop.submit(command)
        if refusal:
            self.refusals.put((self.teleop.cycle_index, refusal))

    def _take_commands(self) -> None:
        if self.signals.stops != self._stops_taken:  # first: no queued command can come before a Stop
            self._stops_taken = self.signals.stops
            if isinstance(self.source, SessionPlayer):
                self.paused = True  # a replay is only watched: Stop pauses it, and the recording stays intact
            else:
                self._apply(cmd.Stop(self.signals.stop_reason))
        if self._recording_request is not None:
            self._handle_recording_request()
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
            self.refusals.put((self.teleop.cycle_index, f"too many commands: {dropped} dropped in one cycle"))
        if self._timed and self.source is None:  # a script's or a replay's holds cannot get lost
            self._dead_man()

    def _dead_man(self) -> None:
        """End a jog or drag whose hold signal has not arrived for its timeout, in seconds."""
        held = self.teleop.held_motion
        if held is None:
            return
        limits = self.teleop.limits
        timeout = limits.hold_timeout if held == "jog" else limits.drag_timeout
        if time.perf_counter() - self._held_at.get(held, -np.inf) > timeout:
            self._apply(cmd.HoldLost(held))  # type: ignore[arg-type]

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
        if self.recorder is not None:
            cycle = report.cycle_report
            self.recorder.cycle_done(report.cycle - self._record_start, cycle.q, cycle.estimator.lambda_hat)
        cycle = report.cycle_report
        moving = cycle.qp.detail != HOLDING_STILL
        rings = self.rings
        rings.qp_times.push(cycle.qp.solve_time if moving else np.nan)  # only cycles that solved
        if moving:
            self._spin_until = reported + SPIN_AFTER_MOTION_S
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

    def _wait_until(self, deadline: float) -> None:
        clock = time.perf_counter
        remaining = deadline - clock()
        busy_wait = self.busy_wait if deadline < self._spin_until else 0.0
        if remaining > busy_wait:
            time.sleep(remaining - busy_wait)
        while clock() < deadline:
            pass

    def run_here(self) -> None:
        """Run the timed loop on the calling thread until stopped (the control process's main thread)."""
        self._run()

    def _run(self) -> None:
        clock = time.perf_counter  # monotonic, highest resolution
        start = clock()
        deadline = start
        last_start = None
        self._timed = True
        self._held_at = dict.fromkeys(("jog", "drag"), start)  # a motion restored from a snapshot
        try:
            while not self._stop.is_set():
                self._wait_until(deadline)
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
