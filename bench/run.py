"""Run the benchmarks, print every figure beside its target, write bench/results.json.

    python -m bench.run [--quick] [--loop-seconds S] [--soak-minutes M] [--only NAME ...]

Sections: cycle (the demo's own cycle, stage by stage, against pink's solve_ik), hotspots (per-call
costs), solvers, gym (hisar/CameraPositioning-v0's steps a second), load (loop under load, latency,
bandwidth), soak. ``--quick`` takes about two minutes (fewer cycles, a 10 s load, a 1 min soak).
The machine has two cores: run nothing heavy beside it, or give ``--wait-quiet S`` to wait (up to S
seconds per section) for other processes
to go quiet; the background load each section saw is recorded either way.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from bench import cycle, gym_steps, hotspots, load, solvers
from bench.common import CpuMonitor, Row, background_load, format_table

SECTIONS = ("cycle", "hotspots", "solvers", "gym", "load", "soak")
RESULTS = Path(__file__).with_name("results.json")
QUIET_CORES = 0.25  # other processes' load under which the machine counts as quiet
BUSY_WARNING_CORES = 0.5


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench.run", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="about two minutes: fewer cycles, short load and soak")
    parser.add_argument("--loop-seconds", type=float, default=None, help="load test duration (default 60, quick 10)")
    parser.add_argument("--soak-minutes", type=float, default=None, help="soak duration (default 10, quick 1)")
    parser.add_argument("--cycles", type=int, default=None, help="cycles per view task (default 5000, quick 1000)")
    parser.add_argument(
        "--only", action="append", choices=SECTIONS, default=None, help="run only this section (repeatable)"
    )
    parser.add_argument("--wait-quiet", type=float, default=0.0, help="wait up to S s per section for a quiet machine")
    parser.add_argument(
        "--switch-interval",
        type=float,
        default=None,
        help="experiment: sys.setswitchinterval in the load test's server (the app sets none)",
    )
    parser.add_argument(
        "--server-flush",
        action="store_true",
        help="experiment: a second flush after each scene update (the app flushes once)",
    )
    parser.add_argument("--loop-rate", type=float, default=1000.0, help="control rate of the load test (default 1000)")
    parser.add_argument(
        "--server-spin", action="store_true", help="experiment: the loop busy-waits instead of sleeping"
    )
    parser.add_argument(
        "--server-cpu-qos", action="store_true", help="experiment: hold /dev/cpu_dma_latency at 0 in the server"
    )
    parser.add_argument(
        "--no-thread-baseline",
        action="store_true",
        help="skip the load test's second run with the loop as a thread of the server (the baseline)",
    )
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"results file (default {RESULTS})")
    args = parser.parse_args(argv)
    for name in ("loop_seconds", "soak_minutes", "cycles"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            parser.error(f"--{name.replace('_', '-')} must be positive")
    return args


def wait_quiet(limit: float) -> float:
    """Other processes' load (cores), after waiting up to ``limit`` s for it to drop below QUIET_CORES."""
    deadline = time.monotonic() + limit
    while True:
        others = background_load(1.0)
        if others < QUIET_CORES or time.monotonic() >= deadline:
            return others
        print(f"  (waiting for a quiet machine: other processes use {others:.2f} cores)", flush=True)


def environment() -> dict[str, Any]:
    versions = {}
    for package in ("hisar-teleop", "pin", "qpsolvers", "piqp", "daqp", "pin-pink", "viser", "numpy", "websockets"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "versions": versions,
    }


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    warnings.filterwarnings("ignore", message=".*csc_matrix.*")  # qpsolvers' note for sparse backends
    cycles = args.cycles or (1000 if args.quick else 5000)
    loop_seconds = args.loop_seconds or (10.0 if args.quick else 60.0)
    soak_minutes = args.soak_minutes or (1.0 if args.quick else 10.0)
    solver_cycles = max(200, cycles // 2)
    only = args.only or list(SECTIONS)
    results: dict[str, Any] = {}
    if args.out.exists() and args.only:
        try:  # a partial run updates its sections and keeps the others
            results = json.loads(args.out.read_text()).get("sections", {})
        except (json.JSONDecodeError, AttributeError):
            results = {}
    all_rows: list[Row] = []

    def section(name: str, body: Callable[[], tuple[list[Row], str, dict[str, Any]]]) -> None:
        print(f"\n== {name} ==", flush=True)
        others = wait_quiet(args.wait_quiet)
        started = time.perf_counter()
        monitor = CpuMonitor()  # our own subprocesses count as others here: the load/soak servers
        rows, text, data = body()
        elapsed = time.perf_counter() - started
        during = monitor.cores()[1]
        if name in ("load", "soak"):
            during = data.get("cpu_cores", {}).get("other_processes", others)
        if max(others, during) > BUSY_WARNING_CORES:
            rows = [
                *rows,
                Row(name, "other processes' load", max(others, during), "cores", note="timings inflated"),
            ]
        print(format_table(rows))
        if text:
            print()
            print(text)
        print(f"({elapsed:.0f} s)", flush=True)
        all_rows.extend(rows)
        results[name] = {
            "ran_at": datetime.datetime.now().isoformat(timespec="seconds"),
            "quick": args.quick,
            "seconds": elapsed,
            "background_cores_at_start": others,
            "background_cores_during": during,
            "rows": [r.as_dict() for r in rows],
            "data": data,
        }

    if "cycle" in only:
        section("cycle", lambda: cycle.run(cycles))
    if "hotspots" in only:
        section("hotspots", lambda: hotspots.run(500 if args.quick else 2000))
    if "solvers" in only:
        section("solvers", lambda: solvers.run(solver_cycles))
    if "gym" in only:
        section("gym", lambda: gym_steps.run(2.0 if args.quick else 5.0))
    if "load" in only:
        section(
            "load",
            lambda: load.run_load(
                loop_seconds,
                load.ServerOptions(
                    rate_hz=args.loop_rate,
                    switch_interval=args.switch_interval,
                    flush=args.server_flush,
                    spin=args.server_spin,
                    cpu_qos=args.server_cpu_qos,
                ),
                baseline=not args.no_thread_baseline,
            ),
        )
    if "soak" in only:

        def run_soak() -> tuple[list[Row], str, dict[str, Any]]:
            rows, data = load.run_soak(soak_minutes)
            return rows, "", data

        section("soak", run_soak)

    args.out.write_text(json.dumps({"environment": environment(), "sections": results}, indent=1, default=float))
    print("\n== summary ==")
    print(format_table(all_rows))
    misses = [r for r in all_rows if r.meets is False]
    print(f"\n{len(misses)} of {sum(r.meets is not None for r in all_rows)} targets missed; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
