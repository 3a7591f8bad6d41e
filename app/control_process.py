"""The control loop in a process of its own, so that nothing the server does can delay a cycle.

In one process the loop thread shares the GIL with viser's event loop and the scene publisher: at
1 kHz with three clients a fifth of the cycles overran and the period jitter p99 was 3 ms
(bench/load.py). Here a child process runs the very same :class:`ControlLoop` on its main thread,
spinning through its periods while the arm moves (see ``ControlLoop.busy_wait``), and the server
talks to it through one pipe:

* server → loop: commands (queued for the next cycle exactly as on the thread), replay pacing,
  recording requests, stop, and "want": a request for the latest state;
* loop → server: one answer per "want", after a cycle: the latest report, refusals and the trace
  rows (traces and timings) since the last answer, the operator settings.

The loop never waits for the server: it answers only what was asked, at most once per period, and
it stops by itself when the server's end of the pipe goes away.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import logging
import math
import multiprocessing as mp
import os
import queue
import select
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.loop import ControlLoop, LoopRings, LoopSignals, LoopStats, timing_stats
from hisar import commands as cmd
from hisar.arm import DEFAULT_ARM
from hisar.control.controller import DEFAULT_SOLVER
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.replay import SessionPlayer, scripted_simulation, teleop_for
from hisar.robot import Kinematics
from hisar.script import ScriptRunner, load_script
from hisar.session import read_session
from hisar.simulation import SimulationOptions
from hisar.teleop import Teleoperator, TeleopReport

log = logging.getLogger("hisar.demo")

# On a virtual machine a vCPU that sleeps is halted, and the cycle after a sleep runs about twice as
# slowly, with a long tail (measured at 1 kHz on the 2-core development VM, loop alone: sleeping
# 0.7 % overruns, cycle median 335 µs; spinning 0.02 %, 142 µs). So while the arm moves the control
# process spins through its periods and keeps one core busy, like any real-time loop (at rest it
# sleeps). On a single core spinning would starve the server: it spins only the last part of a period.
SINGLE_CORE_BUSY_WAIT_S = 3e-4


def default_busy_wait() -> float:
    """Seconds to spin before each deadline: the whole period, unless this process has one core."""
    return math.inf if len(os.sched_getaffinity(0)) >= 2 else SINGLE_CORE_BUSY_WAIT_S


# Niceness of the control process, where permitted (root, or CAP_SYS_NICE): at −10 the scheduler
# gives it about nine times the share of a normal process on a contended core.
# Not real time (SCHED_FIFO), though it was measured: with a software-rendering Chromium on the same
# 2 cores, arm moving, it overran 0.04–0.17 % of cycles where nice −10 overran 3.6–6.5 % (Chromium
# raises its GPU process to −8). But the kernel throttles a real-time task that runs more than 95 %
# of a second (a 50 ms stall every second when it spins through whole periods), and the sleep it then
# needs in each period cost, with 3 raw clients at 1 kHz, 0.53–0.66 % overruns and stalls of up to
# 36 ms, against 0.03 % and 3 ms for nice −10 spinning (bench/, on the development VM).
CONTROL_NICENESS = -10
START_TIMEOUT_S = 60.0  # the child imports pinocchio and builds its model
ANSWER_TIMEOUT_S = 0.05  # a refresh waits at most this long for the loop's answer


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
        return loop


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
class Shutdown:
    pass


ToLoop = Submit | Want | SetPaused | SetSpeed | Record | StopRecording | Shutdown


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


class _Answerer:
    """In the child: reads the server's messages once per period and answers its requests."""

    def __init__(self, loop: ControlLoop, conn: Connection) -> None:
        self.loop = loop
        self.conn = conn
        self._wanted = False
        self._sent_rows = dict.fromkeys(LoopRings.names(), 0)
        # Connection.poll builds a selector per call (~40 µs, every period); one poll object is ~1 µs.
        self._poller = select.poll()
        self._poller.register(conn.fileno(), select.POLLIN)
        # One entry per message the server sends.
        self._handlers: dict[type, Callable[[Any], None]] = {
            Submit: lambda m: loop.submit(m.command),
            Want: lambda m: setattr(self, "_wanted", True),
            SetPaused: lambda m: setattr(loop, "paused", bool(m.paused)),
            SetSpeed: lambda m: setattr(loop, "speed", float(m.speed)),
            Record: lambda m: loop.record(m.path),
            StopRecording: lambda m: loop.stop_recording(),
            Shutdown: lambda m: loop.request_stop(),
        }

    def _readable(self) -> bool:
        return bool(self._poller.poll(0))

    def __call__(self) -> None:
        try:
            while self._readable():
                message = self.conn.recv()
                self._handlers[type(message)](message)
            if self._wanted:
                self.conn.send(Answer(self.readout()))
                self._wanted = False
        except (EOFError, OSError):  # the server is gone: nobody can watch or stop the robot any more
            self.loop.request_stop()

    def readout(self) -> Readout:
        rows = {}
        for name in LoopRings.names():
            ring = getattr(self.loop.rings, name)
            rows[name] = ring.latest(ring.count - self._sent_rows[name])
            self._sent_rows[name] = ring.count
        return Readout.of(self.loop, rows)


AUTOGROUP = Path("/proc/self/autogroup")


def _own_scheduling_group() -> bool:
    """A session, and so a scheduling group, of its own, at the loop's niceness.

    With autogroup scheduling (Linux's default: /proc/sys/kernel/sched_autogroup_enabled), niceness
    ranks a process only within its session; between sessions the CPU is shared evenly. So a loop at
    nice -10 in the server's session got no more than any other session's share: with a browser
    rendering in software and other sessions busy it went 100 ms without a cycle, several times a
    minute (bench/ and the watchdog's log, on the 2-core development VM). In a session of its own,
    whose group has the loop's niceness, it is preferred over every other session.
    """
    if not AUTOGROUP.exists():
        return False
    with contextlib.suppress(OSError):
        os.setsid()  # (the server still stops it; if the server dies, the closed pipe does)
        AUTOGROUP.write_text(str(CONTROL_NICENESS))
        return True
    return False


def _raise_priority() -> str:
    """Be preferred when a core is contended (measured: the longest stall at 1 kHz, 9 ms → 2 ms)."""
    group = _own_scheduling_group()
    with contextlib.suppress(OSError):  # an unprivileged user may not: the loop runs at normal priority
        os.setpriority(os.PRIO_PROCESS, 0, CONTROL_NICENESS)
        return f"a process of its own, nice {CONTROL_NICENESS}" + (", its own scheduling group" if group else "")
    return "a process of its own, normal priority (lowering its niceness was not permitted)"


def _child_main(
    recipe: LoopRecipe, conn: Connection, busy_wait: float, prepare_replay: bool, signals: LoopSignals
) -> None:
    # Ctrl-C, and a supervisor's SIGTERM, reach the whole process group; the server stops us.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
    priority = _raise_priority()
    try:
        loop = recipe.build(busy_wait)
        loop.signals = signals  # the server's Stop and watchdog, past the pipe
        if prepare_replay:
            loop.prepare_replay()
    except Exception as error:
        conn.send(Failed(f"{type(error).__name__}: {error}"))
        return
    # The model, the solver and the imports are millions of objects that live as long as the process:
    # frozen, the collector never scans them again (a full collection took 27 ms in a cycle before).
    gc.collect()
    gc.freeze()
    answerer = _Answerer(loop, conn)
    conn.send(Ready(loop.geometry, loop.port, loop.rate_hz, loop.replay_length, priority, answerer.readout()))
    loop.service = answerer
    try:
        loop.run_here()
    except BaseException as error:
        with contextlib.suppress(OSError):
            conn.send(Failed(f"{type(error).__name__}: {error}"))
    finally:
        loop.close_recording()
        with contextlib.suppress(OSError):
            conn.send(Stopped())


class ControlProcess:
    """The server's handle on a control loop running in a child process (a ServedLoop, as ControlLoop).

    Between answers it mirrors the loop: each field of the last :class:`Readout` is an attribute of
    the same name here (``recording``, ``paused`` and the rings' rows are kept as the loop has them).
    """

    def __init__(self, recipe: LoopRecipe, busy_wait: float | None = None) -> None:
        self.recipe = recipe
        self.busy_wait = default_busy_wait() if busy_wait is None else busy_wait
        self._context = mp.get_context("spawn")  # a fresh interpreter: no threads, locks or GIL shared
        self._conn, self._child_conn = self._context.Pipe()
        self._process: mp.process.BaseProcess | None = None
        # A Connection is not thread-safe: GUI callbacks send concurrently, the publisher receives.
        self._send_lock = threading.Lock()
        self._receive_lock = threading.Lock()
        self._prepare_replay = False
        self.signals = LoopSignals()
        # Set by the server's watchdog while the child does not beat: sending would fill the pipe
        # and block the sender (a GUI callback, the publisher) until the child wakes.
        self.stalled = False
        self._want_outstanding = False
        self._stopped = False
        self.error: BaseException | None = None
        self.refusals: queue.SimpleQueue[tuple[int, str]] = queue.SimpleQueue()
        self._speed = 1.0
        self.replay_length: int | None = None
        self.priority = "not started"  # what the scheduler granted the child
        self.geometry: Geometry = Geometry()
        self.port: NDArray[np.float64] = self.geometry.port
        # The mirror of the last Readout.
        self.latest: TeleopReport | None = None
        self.cycles = self.overruns = 0
        self._settings: dict[str, Any] = {}
        self._recording: Path | None = None
        self._paused = False
        self.source_finished = False
        self.monitor: InvariantMonitor | None = None  # the child's, as of the last answer
        # Answers come one per Want, in order. A field set here (paused, recording) is not mirrored
        # from an answer to a Want sent before it: that answer may predate the change.
        self._wants = self._answers = 0
        self._set_at_want: dict[str, int] = {}
        self._set_rate(recipe.rate_hz)
        # One entry per message the loop sends.
        self._handlers: dict[type, Callable[[Any], None]] = {
            Answer: self._answered,
            Failed: lambda m: setattr(self, "error", RuntimeError(m.reason)),
            Stopped: lambda m: setattr(self, "_stopped", True),
        }

    def _set_rate(self, rate_hz: float) -> None:
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.rings = LoopRings.for_rate(self.rate_hz)

    # -- life -------------------------------------------------------------------------------

    def prepare_replay(self) -> None:
        """As ControlLoop.prepare_replay, done by the child before its loop starts."""
        if self._process is not None:
            raise RuntimeError("prepare_replay must come before start")
        self._prepare_replay = True
        self._paused = True

    def start(self) -> None:
        """Start the child and wait until its loop runs (raises if it could not be built)."""
        self._process = self._context.Process(
            target=_child_main,
            args=(self.recipe, self._child_conn, self.busy_wait, self._prepare_replay, self.signals),
            name="hisar-control",
            daemon=True,
        )
        self._process.start()
        self._child_conn.close()  # the child holds its end; ours closing tells us when it is gone
        if not self._conn.poll(START_TIMEOUT_S):
            self._process.kill()
            raise RuntimeError(f"the control process did not start within {START_TIMEOUT_S:.0f} s")
        ready = self._conn.recv()
        if not isinstance(ready, Ready):
            self._process.join(2.0)
            raise RuntimeError(f"the control process could not start: {getattr(ready, 'reason', ready)}")
        self.geometry, self.port = ready.geometry, ready.port
        self.replay_length, self.priority = ready.replay_length, ready.priority
        log.info("control loop at %.0f Hz in process %d, %s", ready.rate_hz, self._process.pid, self.priority)
        if ready.rate_hz != self.rate_hz:  # a replay runs at its recording's rate
            self._set_rate(ready.rate_hz)
        self._mirror(ready.readout)

    def stop(self, timeout: float = 2.0) -> None:
        if self._process is None:
            return
        self._send(Shutdown())
        self._process.join(timeout)
        if self._process.is_alive():
            log.warning("the control process did not stop within %.1f s; killing it", timeout)
            self._process.kill()
            self._process.join(timeout)
        self._stopped = True

    def wait(self, timeout: float | None = None) -> bool:
        if self._process is None:
            return True
        self._process.join(timeout)
        return not self._process.is_alive()

    @property
    def running(self) -> bool:
        return self._process is not None and self._process.is_alive() and not self._stopped

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    # -- what the GUI sends -----------------------------------------------------------------

    def _send(self, message: ToLoop) -> bool:
        """Whether it was sent. If the child is gone, ``running`` says so and the server shuts down."""
        if self.stalled and not isinstance(message, Shutdown):
            return False  # a protective stop is latched; nothing queued now could run before it
        with self._send_lock:
            try:
                self._conn.send(message)
            except OSError:
                return False
        return True

    def submit(self, command: cmd.Command) -> None:
        self._send(Submit(command))

    def record(self, path: Path | str) -> None:
        self._send(Record(str(path)))
        self._recording = Path(path)  # shown at once; a later answer says whether it started
        self._set_at_want["recording"] = self._wants

    def stop_recording(self) -> None:
        self._send(StopRecording())  # ``recording`` is None once an answer says the file is closed
        self._set_at_want["recording"] = self._wants

    @property
    def recording(self) -> Path | None:
        return self._recording

    @property
    def paused(self) -> bool:
        return self._paused

    @paused.setter
    def paused(self, value: bool) -> None:
        self._paused = bool(value)
        self._send(SetPaused(self._paused))
        self._set_at_want["paused"] = self._wants

    @property
    def speed(self) -> float:
        return self._speed

    @speed.setter
    def speed(self, value: float) -> None:
        self._speed = float(value)
        self._send(SetSpeed(self._speed))

    # -- what the server reads --------------------------------------------------------------

    def refresh(self) -> None:
        """Fetch the loop's latest state (the publisher calls this before each frame)."""
        with self._receive_lock:
            if self._stopped:
                return
            try:
                if not self._want_outstanding:
                    self._want_outstanding = self._send(Want())
                    self._wants += self._want_outstanding
                if not self._conn.poll(ANSWER_TIMEOUT_S):
                    return  # the answer comes with a later refresh
                while self._conn.poll():
                    message = self._conn.recv()
                    self._handlers[type(message)](message)
            except (EOFError, OSError):  # the child is gone without saying "stopped": it died
                self._died()

    def _died(self) -> None:
        self._stopped = True
        if self.error is None and self._process is not None:
            self._process.join(1.0)
            self.error = RuntimeError(f"the control process died (exit code {self._process.exitcode})")

    def _answered(self, answer: Answer) -> None:
        self._want_outstanding = False
        self._answers += 1
        self._mirror(answer.readout)

    def _mirror(self, readout: Readout) -> None:
        for entry in dataclasses.fields(readout):
            name, value = entry.name, getattr(readout, entry.name)
            if name == "refusals":
                for refusal in value:
                    self.refusals.put(refusal)
            elif name == "rows":
                for ring, rows in value.items():
                    getattr(self.rings, ring).extend(rows)
            elif self._answers > self._set_at_want.get(name, -1):
                # (settings, recording and paused have read-only views or setters that send: set behind them)
                setattr(self, _MIRRORED.get(name, name), value)

    def stats(self) -> LoopStats:
        return timing_stats(self.rings, self.cycles, self.overruns, self.period)

    def settings(self) -> dict[str, Any]:
        return dict(self._settings)


_MIRRORED = {"settings": "_settings", "recording": "_recording", "paused": "_paused"}
