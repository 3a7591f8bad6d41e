"""Sections 4-6: the real server at 1 kHz under raw websocket clients.

``load``: the server (:mod:`bench.server_proc`, a subprocess) with three raw clients
(:mod:`bench.wsclient`) receiving the scene at 30 Hz; one of them drags the gizmo over and over
from rest, like a surgeon nudging the view. Reported over the measurement window:

* the loop: overrun fraction, period jitter |period − nominal| p99, cycle time p99, and how many of
  the late wake-ups fell while the publisher thread was busy (GIL contention);
* latency, per drag: from the gizmo command reaching the server (``loop.submit``) to the scene window
  that first shows the arm moving leaving the server (its ``timestampSec``), and from the client's
  send to its receipt of that window;
* bandwidth per client (websocket payload plus frame headers, received; no compression negotiated).

``soak``: the same server with one dragging client for minutes, and its RSS.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import CpuMonitor, Row, percentile, summary
from bench.wsclient import RawClient

LOAD, LATENCY, BANDWIDTH, SOAK = "load", "latency", "bandwidth", "soak"
RATE_HZ = 1000.0
SCENE_HZ = 30.0
CLIENTS = 3
DRAG_OFFSET = 0.010  # m, along the gaze frame's x (pan): well inside the gizmo's reach
DRAG_HOLD = 0.35  # s from the update to the release
STILL_QUIET = 0.12  # s without an arm pose in the scene before the next drag starts from rest
SETTLE = 3.0  # s after the clients connect (initial scene, GUI) before measuring

OVERRUN_TARGET = 0.005
JITTER_TARGET_MS = 0.3
LATENCY_TARGET_MS = 40.0
BANDWIDTH_TARGET_KBS = 150.0
RSS_TARGET_MB = 5.0


@dataclass(frozen=True)
class ServerOptions:
    """How the benchmark's server runs. The defaults are the app's; anything else is an experiment
    (see bench.server_proc), named in the figures' notes."""

    rate_hz: float = RATE_HZ
    switch_interval: float | None = None
    flush: bool = False
    spin: bool = False
    cpu_qos: bool = False
    thread_loop: bool = False

    def arguments(self) -> list[str]:
        """bench.server_proc's command-line arguments for these options."""
        args = ["--rate", str(self.rate_hz)]
        if self.switch_interval is not None:
            args += ["--switch-interval", str(self.switch_interval)]
        flags = {"--flush": self.flush, "--spin": self.spin}
        flags |= {"--cpu-qos": self.cpu_qos, "--thread-loop": self.thread_loop}
        return args + [flag for flag, on in flags.items() if on]

    def experiments(self) -> list[str]:
        """What differs from the app, in words."""
        named = [f"switchinterval {self.switch_interval}"] if self.switch_interval is not None else []
        named += ["flush after each scene update"] if self.flush else []
        named += ["loop busy-waits"] if self.spin else []
        named += [f"loop at {self.rate_hz:g} Hz"] if self.rate_hz != RATE_HZ else []
        named += ["cpu_dma_latency 0"] if self.cpu_qos else []
        named += ["loop as a thread of the server (the design before the control process)"] if self.thread_loop else []
        return named


@dataclass
class ServerProcess:
    """``python -m bench.server_proc`` and how to talk to it."""

    proc: subprocess.Popen[str]
    port: int
    out: Path
    log: Path
    control_pid: int | None  # the server's control process (None: the loop is a thread)

    @classmethod
    def start(cls, detail: bool = False, options: ServerOptions = ServerOptions()) -> ServerProcess:
        folder = Path(tempfile.mkdtemp(prefix="hisar-bench-"))
        out, log = folder / "server.json", folder / "server.log"
        command = [sys.executable, "-m", "bench.server_proc", "--out", str(out), "--scene-hz", str(SCENE_HZ)]
        command += options.arguments() + (["--detail"] if detail else [])
        with open(log, "w") as log_file:
            proc = subprocess.Popen(
                command, stdin=subprocess.PIPE, stdout=log_file, stderr=subprocess.STDOUT, text=True
            )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            for line in log.read_text().splitlines():
                if line.startswith("BENCH-READY"):
                    _, port, control_pid = line.split()
                    return cls(proc, int(port), out, log, int(control_pid) or None)
            if proc.poll() is not None:
                break
            time.sleep(0.1)
        proc.kill()
        raise RuntimeError(f"the server did not start:\n{log.read_text()}")

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def stop(self) -> dict[str, Any]:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write("stop\n")
            self.proc.stdin.flush()
            self.proc.wait(30)
        except (subprocess.TimeoutExpired, BrokenPipeError):
            self.proc.kill()
            self.proc.wait(5)
        if not self.out.exists():
            raise RuntimeError(f"the server wrote no results:\n{self.log.read_text()}")
        return json.loads(self.out.read_text())


async def _session(url: str, clients: int, seconds: float) -> tuple[list[RawClient], float, float]:
    """Connect, settle, drag for ``seconds`` with client 0, disconnect. Returns the window."""
    peers = [RawClient(url, f"client{i}") for i in range(clients)]
    driver = peers[0]  # the first browser to connect drives (app.edge.ownership)
    await driver.connect()
    receivers = [asyncio.create_task(driver.receive())]
    if not await driver.wait_until_still(STILL_QUIET, 20.0):
        raise RuntimeError("the first client got no gizmo pose")
    for peer in peers[1:]:
        await peer.connect()
        receivers.append(asyncio.create_task(peer.receive()))
    await asyncio.sleep(SETTLE)
    if not await driver.wait_until_still(STILL_QUIET, 10.0):
        raise RuntimeError("the arm never came to rest (or no gizmo pose arrived)")
    start = time.perf_counter()
    sign = 1.0
    while time.perf_counter() - start < seconds:
        await driver.drag((sign * DRAG_OFFSET, 0.0, 0.0), DRAG_HOLD)
        sign = -sign
        await driver.wait_until_still(STILL_QUIET, 3.0)
    end = time.perf_counter()
    for peer in peers:
        await peer.close()
    await asyncio.gather(*receivers, return_exceptions=True)
    return peers, start, end


def _at(samples: list[dict[str, float]], t: float) -> dict[str, float]:
    """The first sampler record at or after t (the last one if none)."""
    return next((s for s in samples if s["t"] >= t), samples[-1])


def _loop_figures(server: dict[str, Any], start: float, end: float) -> dict[str, Any]:
    samples = server["samples"]
    first, last = _at(samples, start), _at(samples, end)
    cycles = last["cycles"] - first["cycles"]
    overruns = last["overruns"] - first["overruns"]
    lost = server["periods_lost"]
    periods = np.asarray(server["periods"][int(first["periods_seen"]) - lost : int(last["periods_seen"]) - lost])
    lost_times = server["cycle_times_lost"]
    cycle_times = np.asarray(
        server["cycle_times"][int(first["cycles"]) - lost_times : int(last["cycles"]) - lost_times]
    )
    nominal = server["period"]
    jitter = np.abs(periods - nominal)
    figures: dict[str, Any] = {
        "cycles": int(cycles),
        "overruns": int(overruns),
        "overrun_fraction": overruns / cycles if cycles else float("nan"),
        "rate_hz": 1.0 / float(np.median(periods)) if periods.size else float("nan"),
        "jitter_ms": summary(jitter, 1e3),
        "period_ms": summary(periods, 1e3),
        "cycle_us": summary(cycle_times, 1e6),
        "periods_lost": lost,
        "cycle_times_lost": lost_times,
        "loop_stats_last_window": server["stats"],
        "switch_interval": server["switch_interval"],
        "flush_experiment": server["flush"],
        "spin_experiment": server["spin"],
        "cpu_qos_experiment": server.get("cpu_qos", False),
    }
    starts = np.asarray(server["cycle_starts"])
    starts = starts[(starts >= start) & (starts <= end)]
    if starts.size > 2:
        figures["publisher"] = _publisher_overlap(server, starts, nominal, start, end)
    return figures


def _publisher_overlap(
    server: dict[str, Any], starts: np.ndarray, nominal: float, start: float, end: float
) -> dict[str, Any]:
    """Did late wake-ups coincide with the publisher thread's work? (Both need the GIL.)

    A late wake-up counts if the publisher was inside scene.update, a ClientControls.update or a
    status update at the moment the cycle was due. A heuristic: it shows correlation, and the
    publisher's duty cycle is what chance alone would give.
    """
    busy = sorted(tuple(b) for log in server["busy"].values() for b in log if b[1] >= start and b[0] <= end)
    intervals = np.asarray(busy) if busy else np.zeros((0, 2))
    duty = float(np.sum(intervals[:, 1] - intervals[:, 0]) / (end - start)) if len(intervals) else 0.0
    late = np.flatnonzero(np.diff(starts) > nominal + JITTER_TARGET_MS * 1e-3)
    overlapping = 0
    for k in late:
        due, began = starts[k] + nominal, starts[k + 1]
        i = np.searchsorted(intervals[:, 1], due) if len(intervals) else 0
        if i < len(intervals) and intervals[i, 0] < began:
            overlapping += 1
    frame = [b - a for a, b in server["busy"]["scene"] if a >= start and b <= end]
    sessions = [b - a for a, b in server["busy"]["sessions"] if a >= start and b <= end]
    return {
        "late_wakeups": int(late.size),
        "late_while_publisher_busy": overlapping,
        "publisher_duty": duty,
        "scene_update_ms": summary(frame, 1e3),
        "session_update_ms": summary(sessions, 1e3),
    }


def _latency_figures(driver: RawClient, server: dict[str, Any]) -> dict[str, Any]:
    arrived = [t for t, phase in server["gizmo_arrived"] if phase == "update"]
    taken = [t for t, phase in server["gizmo_taken"] if phase == "update"]
    at_server, at_client, queue, missing = [], [], [], 0
    for trial in driver.trials:
        if not np.isfinite(trial.response_received):
            missing += 1
            continue
        t_arrived = next((t for t in arrived if t >= trial.sent), None)
        t_taken = next((t for t in taken if t >= trial.sent), None)
        at_client.append(trial.response_received - trial.sent)
        if t_arrived is not None and t_arrived <= trial.response_sent:
            at_server.append(trial.response_sent - t_arrived)
            if t_taken is not None:
                queue.append(t_taken - t_arrived)
    return {
        "trials": len(driver.trials),
        "no_response": missing,
        "server_ms": summary(at_server, 1e3),
        "client_ms": summary(at_client, 1e3),
        "command_queue_ms": summary(queue, 1e3),
        "server_p50_ms": percentile(at_server, 50) * 1e3,
        "server_p95_ms": percentile(at_server, 95) * 1e3,
        "client_p50_ms": percentile(at_client, 50) * 1e3,
        "client_p95_ms": percentile(at_client, 95) * 1e3,
    }


def run_load(
    seconds: float, options: ServerOptions = ServerOptions(), baseline: bool = False
) -> tuple[list[Row], str, dict[str, Any]]:
    """The load section with the server run as ``options`` say.

    ``baseline``: then the same again with the loop as a thread of the server, for comparison.
    """
    rate_hz = options.rate_hz
    monitor = CpuMonitor()
    server_proc = ServerProcess.start(True, options)
    monitor.add(server_proc.proc.pid)
    if server_proc.control_pid:
        monitor.add(server_proc.control_pid)
    try:
        peers, start, end = asyncio.run(_session(server_proc.url, CLIENTS, seconds))
    finally:
        ours, others = monitor.cores()
        server = server_proc.stop()
    loop = _loop_figures(server, start, end)
    latency = _latency_figures(peers[0], server)
    bandwidth = [p.bytes_per_second(start, end) / 1e3 for p in peers]
    moving = sum(start <= t <= end for t in peers[0].motion) / ((end - start) * SCENE_HZ)
    data: dict[str, Any] = {
        "seconds": end - start,
        "clients": CLIENTS,
        "rate_hz": rate_hz,
        "scene_hz": SCENE_HZ,
        "cpu_cores": {"benchmark_and_server": ours, "other_processes": others},
        "loop": loop,
        "latency": latency,
        "bandwidth_kB_s": bandwidth,
        "windows_with_arm_motion": moving,
        "server_error": server["loop_error"],
    }
    note = f"{CLIENTS} clients, {end - start:.0f} s, other processes {others:.2f} cores"
    experiments = options.experiments()
    if experiments:
        note += "; EXPERIMENT: " + ", ".join(experiments)
    rows = [
        Row(LOAD, "overrun fraction", loop["overrun_fraction"] * 100, "%", OVERRUN_TARGET * 100, "<=", note),
        Row(LOAD, "period jitter p99", loop["jitter_ms"].get("p99", float("nan")), "ms", JITTER_TARGET_MS, "<="),
        Row(LOAD, "period jitter max", loop["jitter_ms"].get("max", float("nan")), "ms"),
        Row(LOAD, "cycle p99", loop["cycle_us"].get("p99", float("nan")), "µs", 1e6 / rate_hz, "<=", "the period"),
        Row(LOAD, "cycle median", loop["cycle_us"].get("median", float("nan")), "µs"),
        Row(LOAD, "loop rate (median period)", loop["rate_hz"], "Hz", rate_hz * 0.99, ">="),
    ]
    text = ""
    publisher = loop.get("publisher")
    if publisher:
        rows.append(
            Row(
                LOAD,
                "late wake-ups while publisher busy",
                publisher["late_while_publisher_busy"] / max(1, publisher["late_wakeups"]) * 100,
                "%",
                note=f"{publisher['late_wakeups']} late (> {JITTER_TARGET_MS} ms); "
                f"publisher busy {publisher['publisher_duty'] * 100:.1f} % of the time",
            )
        )
        text = (
            f"publisher per frame: scene.update {publisher['scene_update_ms'].get('median', 0):.2f} ms median, "
            f"{publisher['scene_update_ms'].get('p99', 0):.2f} ms p99; ClientControls.update "
            f"{publisher['session_update_ms'].get('median', 0):.2f} ms median (per client)"
        )
    n = latency["trials"] - latency["no_response"]
    lat_note = f"{n} drags" + (f", {latency['no_response']} without response" if latency["no_response"] else "")
    rows += [
        Row(LATENCY, "gizmo -> scene, at server, p50", latency["server_p50_ms"], "ms", note=lat_note),
        Row(LATENCY, "gizmo -> scene, at server, p95", latency["server_p95_ms"], "ms", LATENCY_TARGET_MS, "<="),
        Row(LATENCY, "gizmo -> scene, at client, p50", latency["client_p50_ms"], "ms"),
        Row(LATENCY, "gizmo -> scene, at client, p95", latency["client_p95_ms"], "ms", LATENCY_TARGET_MS, "<="),
        Row(
            BANDWIDTH,
            "per client at 30 Hz (worst client)",
            max(bandwidth),
            "kB/s",
            BANDWIDTH_TARGET_KBS,
            "<=",
            "clients "
            + ", ".join(f"{b:.0f}" for b in bandwidth)
            + f" kB/s; arm moving in {moving * 100:.0f} % of frames",
        ),
    ]
    if baseline and not options.thread_loop:
        _, _, base_data = run_load(seconds, replace(options, thread_loop=True))
        data["thread_baseline"] = base_data
        base = base_data["loop"]
        rows += [
            Row(LOAD, "baseline, loop thread: overrun fraction", base["overrun_fraction"] * 100, "%"),
            Row(LOAD, "baseline, loop thread: period jitter p99", base["jitter_ms"].get("p99", float("nan")), "ms"),
            Row(LOAD, "baseline, loop thread: cycle median", base["cycle_us"].get("median", float("nan")), "µs"),
        ]
    return rows, text, data


async def _soak_session(url: str, seconds: float) -> tuple[float, float]:
    _, start, end = await _session(url, 1, seconds)
    return start, end


def run_soak(minutes: float) -> tuple[list[Row], dict[str, Any]]:
    server_proc = ServerProcess.start()
    try:
        start, end = asyncio.run(_soak_session(server_proc.url, minutes * 60))
    finally:
        server = server_proc.stop()
    samples = [s for s in server["samples"] if start <= s["t"] <= end]
    t = np.array([s["t"] - start for s in samples])
    rss = np.array([s["rss"] for s in samples]) / 1e6
    warm = t >= min(30.0, 0.1 * (end - start))  # the first seconds fill caches, pools and buffers
    t_w, rss_w = t[warm], rss[warm]
    growth = float(rss_w[-1] - rss_w[0]) if rss_w.size > 1 else float("nan")
    slope = float(np.polyfit(t_w, rss_w, 1)[0]) * 60 if rss_w.size > 2 else float("nan")  # MB/min
    total = float(rss[-1] - rss[0]) if rss.size > 1 else float("nan")
    cycles = samples[-1]["cycles"] - samples[0]["cycles"] if samples else 0
    overruns = samples[-1]["overruns"] - samples[0]["overruns"] if samples else 0
    data = {
        "minutes": (end - start) / 60,
        "rss_start_MB": float(rss[0]) if rss.size else None,
        "rss_end_MB": float(rss[-1]) if rss.size else None,
        "rss_growth_after_warmup_MB": growth,
        "rss_growth_total_MB": total,
        "rss_slope_MB_per_min": slope,
        "rss_series_MB": [[float(a), float(b)] for a, b in zip(t[::4], rss[::4], strict=True)],
        "overrun_fraction": overruns / cycles if cycles else None,
        "server_error": server["loop_error"],
    }
    minutes_run = (end - start) / 60
    rows = [
        Row(
            SOAK,
            f"server RSS growth over {minutes_run:.1f} min (1 kHz, 1 client)",
            growth,
            "MB",
            RSS_TARGET_MB,
            "<=",
            f"after {t_w[0]:.0f} s warm-up; {total:+.1f} MB from connect; RSS {rss[-1]:.0f} MB" if t_w.size else "",
        ),
        Row(SOAK, "RSS slope extrapolated to 10 min", slope * 10, "MB", RSS_TARGET_MB, "<="),
        Row(SOAK, "overrun fraction during soak", (overruns / cycles if cycles else float("nan")) * 100, "%"),
    ]
    return rows, data
