"""The control process's side: it builds the loop from its recipe, raises its own priority, runs the
loop on its main thread and answers the server's messages once per period (app/loop/control_process.py
is the server's side)."""

from __future__ import annotations

import contextlib
import gc
import os
import select
import signal
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from app.loop.control_loop import ControlLoop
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
    Want,
)
from app.loop.recipe import LoopRecipe
from app.loop.rings import LoopRings
from app.loop.signals import LoopSignals

# Niceness of the control process, where permitted (root, or CAP_SYS_NICE): at −10 the scheduler
# gives it about nine times the share of a normal process on a contended core.
# Not real time (SCHED_FIFO), though it was measured: with a software-rendering Chromium on the same
# 2 cores, arm moving, it overran 0.04–0.17 % of cycles where nice −10 overran 3.6–6.5 % (Chromium
# raises its GPU process to −8). But the kernel throttles a real-time task that runs more than 95 %
# of a second (a 50 ms stall every second when it spins through whole periods), and the sleep it then
# needs in each period cost, with 3 raw clients at 1 kHz, 0.53–0.66 % overruns and stalls of up to
# 36 ms, against 0.03 % and 3 ms for nice −10 spinning (bench/, on the development VM).
CONTROL_NICENESS = -10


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
            Picture: lambda m: loop.record_picture(m.jpeg),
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


def child_main(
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
    conn.send(
        Ready(
            loop.geometry, loop.port, loop.rate_hz, loop.replay_length, priority, answerer.readout(), loop.calibration
        )
    )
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
