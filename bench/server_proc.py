"""The demo server, instrumented from outside, as a subprocess of the load and soak sections.

``python -m bench.server_proc --out FILE [--rate HZ] [--scene-hz HZ] [--detail] [--thread-loop]``
starts ``app.server.DemoServer(DemoConfig(port=0, ...))``, prints ``BENCH-READY <port> <control pid>``
and runs until a line ``stop`` (or EOF) on stdin, then writes FILE (JSON). Nothing in ``app`` or
``hisar`` is changed: instance attributes are wrapped to timestamp what passes through them (all with
the one monotonic ``time.perf_counter`` clock that the clients compare against):

* ``loop.submit``: when a gizmo command arrived from viser's callback pool;
* with ``--thread-loop`` (the loop as a thread of the server, the baseline) also ``teleop.submit``:
  when the loop thread took it off the queue, and ``teleop.cycle``: the start of every cycle;
* ``scene.update``, ``status.update_text`` and ``ClientControls.update``: when the
  publisher thread was busy (it shares the GIL with a loop thread);

and a sampler thread reads the loop's period and cycle-time ring buffers (a control process sends
their new rows with every answer), its cycle and overrun counters and the RSS of the server and of
its control process. All of that with ``--detail`` (the load test); without it (the soak)
only the counters and RSS, so that what the soak measures is the server's own memory.

Experiments (off by default; each changes how the server runs, so results carry the flag):
``--switch-interval S`` (``sys.setswitchinterval``), ``--spin`` (the loop busy-waits),
``--cpu-qos`` (hold ``/dev/cpu_dma_latency`` at 0 so idle vCPUs poll instead of halting) and
``--flush`` (``server.flush()`` after each scene update, skipping viser's 1/60 s batching window).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.loop import metronome as loop_timing
from app.loop.control_loop import ControlLoop
from app.loop.control_process import ControlProcess
from app.loop.rings import RingBuffer
from app.panel import controls as panel
from app.scene.arm_view import ArmFrame, ArmView
from app.server import DemoConfig, DemoServer
from hisar import commands as cmd

SAMPLE_PERIOD = 0.25  # s; the loop's rings hold STATS_WINDOW cycles (2 s at 1 kHz)
LEAN_SAMPLE_PERIOD = 2.0  # s, without --detail: counters and RSS only


def rss_bytes(pid: int | str = "self") -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


class RingReader:
    """Reads the entries a :class:`RingBuffer` gained since the last call."""

    def __init__(self, ring: RingBuffer, keep: bool = True) -> None:
        self.ring = ring
        self.keep = keep  # False: only count
        self.seen = 0
        self.lost = 0
        self.values: list[float] = []

    def drain(self) -> None:
        count, size = self.ring.count, len(self.ring.data)
        if not self.keep:
            self.seen = count
            return
        start = max(self.seen, count - size)
        self.lost += start - self.seen
        if count > start:
            idx = np.arange(start, count) % size
            self.values.extend(self.ring.data[idx, 0].tolist())
        self.seen = count


class SpinningTime:
    """Stands in for ``app.loop.metronome``'s ``time`` module so that the loop busy-waits (an experiment).

    On this VM an idle vCPU halts (cpuidle haltpoll, no guest polling); the cycle after a real sleep
    runs on cold caches and takes about twice as long. Spinning keeps the core awake, at the price of
    a core and of holding the GIL while waiting (the other threads get it at forced switches).
    """

    perf_counter = staticmethod(time.perf_counter)
    monotonic = staticmethod(time.monotonic)

    @staticmethod
    def sleep(seconds: float) -> None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            pass


def wrap(obj: Any, name: str, log: list[tuple[float, float]]) -> None:
    """Replace ``obj.name`` by a wrapper that logs (start, end) of each call."""
    inner = getattr(obj, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            log.append((start, time.perf_counter()))

    setattr(obj, name, timed)


class Instruments:
    """The wrappers and the sampler. ``detail=False`` (the soak) keeps no per-event records, so that
    the server's RSS is the server's: only the counters and RSS, every LEAN_SAMPLE_PERIOD."""

    def __init__(self, demo: DemoServer, detail: bool) -> None:
        self.demo = demo
        loop = demo.loop
        self.loop = loop
        self.detail = detail
        self.gizmo_arrived: list[tuple[float, str]] = []
        self.gizmo_taken: list[tuple[float, str]] = []
        self.cycle_starts: list[float] = []
        self.busy: dict[str, list[tuple[float, float]]] = {"scene": [], "sessions": [], "status": []}
        self.samples: list[dict[str, float]] = []
        self.periods = RingReader(loop.rings.periods, keep=detail)
        self.cycle_times = RingReader(loop.rings.cycle_times, keep=detail)
        self.flushed = False
        self._stop = threading.Event()
        self._sampler = threading.Thread(target=self._sample, name="bench-sampler", daemon=True)
        if detail:
            self._install()

    @property
    def control_pid(self) -> int | None:
        """The control process's pid (after start), None for a loop thread."""
        return self.loop.pid if isinstance(self.loop, ControlProcess) else None

    def _install(self) -> None:
        loop = self.loop
        submit = loop.submit

        def loop_submit(command: cmd.Command) -> None:
            if isinstance(command, cmd.GizmoTarget):
                self.gizmo_arrived.append((time.perf_counter(), command.phase))
            submit(command)

        loop.submit = loop_submit  # type: ignore[method-assign]
        if isinstance(loop, ControlLoop):
            self._install_in_loop(loop)
        session_update = panel.ClientControls.update
        sessions_log = self.busy["sessions"]

        def timed_session_update(session: panel.ClientControls, *args: Any) -> None:
            start = time.perf_counter()
            try:
                session_update(session, *args)
            finally:
                sessions_log.append((start, time.perf_counter()))

        panel.ClientControls.update = timed_session_update  # type: ignore[method-assign]

    def _install_in_loop(self, loop: ControlLoop) -> None:
        teleop_submit, cycle = loop.teleop.submit, loop.teleop.cycle
        starts = self.cycle_starts

        def taken(command: cmd.Command) -> str | None:
            if isinstance(command, cmd.GizmoTarget):
                self.gizmo_taken.append((time.perf_counter(), command.phase))
            return teleop_submit(command)

        def traced() -> Any:
            starts.append(time.perf_counter())
            return cycle()

        loop.teleop.submit = taken  # type: ignore[method-assign]
        loop.teleop.cycle = traced  # type: ignore[method-assign]

    def after_start(self, flush: bool = False) -> None:
        self.flushed = flush
        # Each browser's arm is its own (app.scene.arm_view): its updates are wrapped on the class, for this
        # process's one server.
        if flush:  # experiment: send each scene frame now instead of after viser's 1/60 s window
            show, server = ArmView.show, self.demo.server
            assert server is not None

            def show_and_flush(view: ArmView, frame: ArmFrame) -> bool:
                shown = show(view, frame)
                server.flush()
                return shown

            ArmView.show = show_and_flush  # type: ignore[method-assign]
        if self.detail:
            wrap(self.demo.scene, "frame", self.busy["scene"])  # the arm's kinematics, once per state
            wrap(ArmView, "show", self.busy["scene"])  # and each browser's nodes
            wrap(self.demo.status, "update_text", self.busy["status"])
        self._sampler.start()

    def _sample(self) -> None:
        while not self._stop.wait(SAMPLE_PERIOD if self.detail else LEAN_SAMPLE_PERIOD):
            self.periods.drain()
            self.cycle_times.drain()
            self.samples.append(
                {
                    "t": time.perf_counter(),
                    "cycles": self.loop.cycles,
                    "overruns": self.loop.overruns,
                    "periods_seen": self.periods.seen,
                    "rss": rss_bytes() + (rss_bytes(self.control_pid) if self.control_pid else 0),
                    "published": self.demo.published_frames,
                }
            )

    def stop(self) -> None:
        self._stop.set()
        self._sampler.join(2.0)
        self.periods.drain()
        self.cycle_times.drain()

    def result(self) -> dict[str, Any]:
        stats = self.loop.stats()
        return {
            "rate_hz": self.loop.rate_hz,
            "period": self.loop.period,
            "cycles": self.loop.cycles,
            "overruns": self.loop.overruns,
            "loop_error": repr(self.loop.error) if self.loop.error else None,
            "stats": {k: getattr(stats, k) for k in stats.__dataclass_fields__},
            "periods": self.periods.values,
            "periods_lost": self.periods.lost,
            "cycle_times": self.cycle_times.values,
            "cycle_times_lost": self.cycle_times.lost,
            "cycle_starts": self.cycle_starts,
            "samples": self.samples,
            "gizmo_arrived": self.gizmo_arrived,
            "gizmo_taken": self.gizmo_taken,
            "busy": self.busy,
            "switch_interval": sys.getswitchinterval(),
            "flush": self.flushed,
            "spin": loop_timing.time is SpinningTime,
            "loop_kind": "process" if self.control_pid else "thread",
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--scene-hz", type=float, default=30.0)
    parser.add_argument(
        "--detail", action="store_true", help="record every cycle, gizmo command and publisher call (load test)"
    )
    parser.add_argument(
        "--switch-interval", type=float, default=None, help="sys.setswitchinterval (an experiment; the app sets none)"
    )
    parser.add_argument(
        "--cpu-qos",
        action="store_true",
        help="experiment: hold /dev/cpu_dma_latency at 0 (idle vCPUs poll instead of halting; needs root)",
    )
    parser.add_argument("--spin", action="store_true", help="experiment: a loop thread busy-waits instead of sleeping")
    parser.add_argument(
        "--thread-loop", action="store_true", help="baseline: the control loop as a thread of the server process"
    )
    parser.add_argument(
        "--flush",
        action="store_true",
        help="experiment: a second server.flush() per scene update (the app flushes once)",
    )
    args = parser.parse_args(argv)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    if args.spin:
        loop_timing.time = SpinningTime  # type: ignore[assignment]
    qos_fd = None
    if args.cpu_qos:  # the kernel keeps the constraint while the file stays open
        qos_fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
        os.write(qos_fd, struct.pack("i", 0))
    demo = DemoServer(
        DemoConfig(port=0, rate_hz=args.rate, scene_hz=args.scene_hz, control_process=not args.thread_loop)
    )
    instruments = Instruments(demo, args.detail)
    demo.start()
    instruments.after_start(flush=args.flush)
    print(f"BENCH-READY {demo.port} {instruments.control_pid or 0}", flush=True)
    stop = threading.Event()

    def wait_for_stop() -> None:
        for line in sys.stdin:  # ends at EOF too: a parent that died stops us
            if line.strip() == "stop":
                break
        stop.set()

    threading.Thread(target=wait_for_stop, daemon=True).start()
    while not stop.wait(0.2) and demo.loop.running:
        pass
    instruments.stop()
    demo.stop()
    result = instruments.result()
    result["cpu_qos"] = qos_fd is not None
    if qos_fd is not None:
        os.close(qos_fd)
    args.out.write_text(json.dumps(result))
    return 1 if demo.loop.error else 0


if __name__ == "__main__":
    sys.exit(main())
