"""The control loop in a process of its own, so that nothing the server does can delay a cycle.

In one process the loop thread shares the GIL with viser's event loop and the scene publisher: at
1 kHz with three clients a fifth of the cycles overran and the period jitter p99 was 3 ms
(bench/load.py). Here a child process runs the very same :class:`ControlLoop` on its main thread,
spinning through its periods while the arm moves (app/loop/metronome.py), and the server talks
to it through one pipe (app/loop/messages.py; the child's side is app/loop/child.py):

* server → loop: commands (queued for the next cycle exactly as on the thread), replay pacing,
  recording requests, stop, and "want": a request for the latest state;
* loop → server: one answer per "want", after a cycle: the latest report, refusals and the trace
  rows (traces and timings) since the last answer, the operator settings.

The loop never waits for the server: it answers only what was asked, at most once per period, and
it stops by itself when the server's end of the pipe goes away.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.loop.child import child_main
from app.loop.messages import (
    Answer,
    Failed,
    Picture,
    Readout,
    Ready,
    Record,
    SetPaused,
    SetSpeed,
    Shutdown,
    Stopped,
    StopRecording,
    Submit,
    ToLoop,
    Want,
)
from app.loop.recipe import LoopRecipe
from app.loop.rings import LoopRings, LoopStats, timing_stats
from app.loop.signals import LoopSignals
from hisar import commands as cmd
from hisar.calibration import CycleCalibration
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.teleop import TeleopReport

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


START_TIMEOUT_S = 60.0  # the child imports pinocchio and builds its model
ANSWER_TIMEOUT_S = 0.05  # a refresh waits at most this long for the loop's answer
EXIT_CODE_TIMEOUT_S = 5.0  # a child gone (its pipe closed) is reaped by then, whatever the load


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
        self.calibration: CycleCalibration | None = None  # the child's cycle, measured before its loop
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
            target=child_main,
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
        self.calibration = ready.calibration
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

    def record_picture(self, jpeg: bytes) -> None:
        self._send(Picture(jpeg))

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
            self.error = RuntimeError(f"the control process died (exit code {exit_code(self._process)})")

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


def exit_code(process: mp.process.BaseProcess, timeout: float = EXIT_CODE_TIMEOUT_S) -> int | None:
    """A gone child's exit code (None if it is still alive after ``timeout``).

    ``join`` alone is not enough: another thread's ``running`` (``is_alive``: the watchdog asks every
    few ms) may have reaped the child a moment before, and until it stores the code multiprocessing
    answers None here (its ``waitpid`` finds no child). So look again until the code is there."""
    deadline = time.monotonic() + timeout
    process.join(timeout)
    while process.exitcode is None and time.monotonic() < deadline:
        process.join(0.01)
    return process.exitcode
