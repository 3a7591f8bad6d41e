"""hisar-demo: the HISAR teleoperation demo server (or, with --headless, just its control loop)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from collections.abc import Sequence

from app.server import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    DEFAULT_RATE_HZ,
    DEFAULT_SCENE_HZ,
    DemoConfig,
    DemoServer,
    build_loop,
    print_ready,
)
from hisar.control.controller import DEFAULT_SOLVER


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="hisar-demo",
        description="Browser teleoperation demo of the HISAR laparoscope robot (Funda et al., 1995). "
        "Open the printed address in a browser; pick a view mode and drive it with the gizmo or the buttons.",
    )
    parser.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help=f"address to listen on (default {DEFAULT_HOST}: this machine only; "
        "0.0.0.0 exposes the robot to the network)",
    )
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP/websocket port (default {DEFAULT_PORT})")
    parser.add_argument(
        "--rate",
        type=float,
        default=DEFAULT_RATE_HZ,
        help=f"control loop rate in Hz: plant, controller and estimator (default {DEFAULT_RATE_HZ:.0f})",
    )
    parser.add_argument(
        "--scene-hz",
        type=float,
        default=DEFAULT_SCENE_HZ,
        help=f"how often the 3D scene is sent to browsers, in Hz (default {DEFAULT_SCENE_HZ:.0f})",
    )
    parser.add_argument(
        "--headless",
        action="store_true",
        help="run the control loop without serving a page (smoke tests); see --duration",
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (default: run until Ctrl-C)"
    )
    parser.add_argument("--solver", default=DEFAULT_SOLVER, help=f"qpsolvers backend (default {DEFAULT_SOLVER})")
    parser.add_argument(
        "--control-token",
        default=None,
        help="a secret a browser must enter before it may drive (default: none; the first browser drives)",
    )
    parser.add_argument("--verbose", action="store_true", help="log more")
    args = parser.parse_args(argv)
    if not 1 <= args.rate <= 5000:
        parser.error("--rate must be between 1 and 5000 Hz")
    if not 1 <= args.scene_hz <= 120:
        parser.error("--scene-hz must be between 1 and 120 Hz")
    if not 0 <= args.port <= 65535:
        parser.error("--port must be between 0 and 65535")
    if args.control_token is not None and not args.control_token.strip():
        parser.error("--control-token must not be empty")
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be positive")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    config = DemoConfig(
        host=args.host,
        port=args.port,
        rate_hz=args.rate,
        scene_hz=args.scene_hz,
        solver=args.solver,
        control_token=args.control_token,
    )
    stop_requested = []

    def request_stop(signum: int, _frame: object) -> None:
        stop_requested.append(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    deadline = time.monotonic() + args.duration if args.duration else float("inf")

    def keep_running(loop_alive: bool) -> bool:
        return not stop_requested and loop_alive and time.monotonic() < deadline

    if args.headless:
        loop = build_loop(config)
        loop.start()
        while keep_running(loop.running):
            time.sleep(0.05)
        loop.stop()
        stats = loop.stats()
        print(
            json.dumps(
                {
                    "cycles": stats.cycles,
                    "rate_hz": round(stats.rate_hz, 1),
                    "overruns": stats.overruns,
                    "cycle_us_median": round(stats.cycle_median * 1e6, 1),
                    "cycle_us_p99": round(stats.cycle_p99 * 1e6, 1),
                }
            )
        )
        return 1 if loop.error else 0

    demo = DemoServer(config)
    demo.start()
    print_ready(f"http://{'localhost' if args.host == '127.0.0.1' else args.host}:{demo.port}")
    while keep_running(demo.loop.running):
        time.sleep(0.05)
    demo.stop()
    if demo.loop.error is not None:
        print(f"control loop failed: {demo.loop.error!r}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
