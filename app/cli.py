"""hisar-demo: the HISAR teleoperation demo server (or, with --headless, just its control loop)."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from app import runs
from app.edge.watchdog import STOP_AFTER_S
from app.input import evdev
from app.server import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    DEFAULT_RATE_HZ,
    DEFAULT_SCENE_HZ,
    MONITOR_RENDERS,
    DemoConfig,
    DemoServer,
    print_ready,
    serve_loop,
)
from hisar.anatomy import AnatomyError, load_anatomy
from hisar.arm import ARMS, DEFAULT_ARM
from hisar.control.controller import DEFAULT_SOLVER
from hisar.estimator import ESTIMATORS
from hisar.keep_clear import DEFAULT_TISSUE_CLEARANCE, NO_ANATOMY
from hisar.port import IDEAL, PORT_MODELS
from hisar.script import ScriptError
from hisar.session import SessionFormatError

TOKEN_ENV = "HISAR_CONTROL_TOKEN"


def control_token(given: str | None, path: str | None) -> str | None:
    """The token from the command line, else from its file, else from the environment (None: no token)."""
    if given is not None:
        return given
    if path is not None:
        try:
            lines = Path(path).read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as error:
            raise SystemExit(f"hisar-demo: cannot read the control token from {path}: {error}") from error
        return lines[0].strip() if lines else ""
    return os.environ.get(TOKEN_ENV) or None


def input_devices(given: Sequence[str]) -> tuple[str, ...]:
    """The device paths, with ``auto`` replaced by what app.input.evdev.discover finds (said if nothing)."""
    paths: list[str] = []
    for path in given:
        found = evdev.discover() if path == "auto" else [path]
        if path == "auto" and not found:
            print("hisar-demo: --input-device auto: no joystick or 3D mouse in /dev/input", file=sys.stderr)
        paths += [p for p in found if p not in paths]
    return tuple(paths)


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
    parser.add_argument(
        "--arm",
        choices=tuple(ARMS),
        default=DEFAULT_ARM,
        help="hisar7: the paper's 7-axis arm (default); hisar8: Section 5's redundant arm, with an upper-arm "
        "roll that takes the wrist around the torso-axis singularity (a replay uses the recorded arm)",
    )
    parser.add_argument("--solver", default=DEFAULT_SOLVER, help=f"qpsolvers backend (default {DEFAULT_SOLVER})")
    parser.add_argument(
        "--loop",
        choices=("process", "thread"),
        default="process",
        help="where the control loop runs: its own process, which keeps one core busy for steady timing "
        "(default), or a thread of the server (no spare core needed; more jitter)",
    )
    parser.add_argument(
        "--control-token",
        default=None,
        help="a secret a browser must enter before it may drive (default: none; the first browser drives). "
        f"It shows in ps: prefer --control-token-file or the environment variable {TOKEN_ENV}",
    )
    parser.add_argument(
        "--control-token-file",
        metavar="FILE",
        default=None,
        help="read the control token from FILE (its first line; any Unicode text)",
    )
    parser.add_argument(
        "--watchdog-stop-ms",
        type=float,
        default=1e3 * STOP_AFTER_S,
        help=f"a control loop that runs no cycle for this long latches a protective stop "
        f"(default {1e3 * STOP_AFTER_S:.0f} ms; a machine that also renders the page in software may need more)",
    )
    parser.add_argument(
        "--allowed-host",
        action="append",
        default=[],
        metavar="NAME",
        help="another host name the page may be reached by (behind a proxy); repeatable. Requests for any "
        "other name, and websockets from any other page, are refused",
    )
    parser.add_argument(
        "--monitor-render",
        choices=MONITOR_RENDERS,
        default=MONITOR_RENDERS[0],
        help="who renders the scope monitor's image: this server, once for every browser, with OpenGL (a GPU "
        "or Mesa's llvmpipe; falls back to the browsers where there is none), or each browser (default server)",
    )
    parser.add_argument(
        "--delay-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="add MS milliseconds each way to every browser's messages, for studies of teleoperation under "
        "delay (the page says so; Stop is never delayed; default 0)",
    )
    parser.add_argument(
        "--input-device",
        action="append",
        default=[],
        metavar="PATH",
        help="a gamepad or 3D mouse to drive with, read on this machine: an evdev node such as "
        "/dev/input/by-id/...-event-joystick, or 'auto' for every joystick and 3Dconnexion device found "
        "(repeatable; default: none). See docs/devices.md",
    )
    beyond = parser.add_argument_group(
        "beyond the paper (see docs/estimators.md: a non-ideal port, estimators side by side)"
    )
    beyond.add_argument(
        "--port-model", choices=PORT_MODELS, default=IDEAL, help="the plant's port: a fixed point (default) or a wall"
    )
    beyond.add_argument(
        "--encoder-noise", type=float, default=0.0, metavar="DEG", help="σ of each joint reading, degrees (default 0)"
    )
    beyond.add_argument(
        "--estimator", choices=tuple(ESTIMATORS), default="two-line", help="the fulcrum estimator the controller reads"
    )
    beyond.add_argument(
        "--compare-estimators",
        action="store_true",
        help="run every fulcrum estimator side by side on the same readings and show each one's estimate "
        "(costs a third of a control cycle; default: only the one the controller reads)",
    )
    patient = parser.add_argument_group("the patient (see docs/anatomy.md)")
    patient.add_argument(
        "--anatomy",
        metavar="DIR",
        default=None,
        help="the patient's anatomy: a folder with anatomy.json and its meshes, in the base frame, metres "
        "(default: assets/anatomy), or 'none'",
    )
    patient.add_argument(
        "--tissue-clearance-mm",
        type=float,
        default=DEFAULT_TISSUE_CLEARANCE * 1e3,
        metavar="MM",
        help=f"the lens and the shaft inside the body stay this far from tissue (default "
        f"{DEFAULT_TISSUE_CLEARANCE * 1e3:.0f} mm; 0: no tissue clearance, the no-go regions still hold)",
    )
    sessions = parser.add_argument_group("sessions (see docs/sessions.md: record, replay, scripts, exports)")
    sessions.add_argument(
        "--record",
        metavar="FILE",
        help="record the session from the first cycle: JSON Lines, or MCAP for a .mcap path (Foxglove opens it)",
    )
    sessions.add_argument(
        "--replay", metavar="FILE", help="replay a recorded session: in the browser (with a timeline) or --headless"
    )
    sessions.add_argument(
        "--foxglove",
        nargs="?",
        const=8765,
        type=int,
        metavar="PORT",
        help="also serve the run live to the Foxglove app (ws://HOST:PORT, 8765 by default; needs --loop thread)",
    )
    sessions.add_argument("--script", metavar="FILE", help="drive the robot from a script (format: hisar.script)")
    sessions.add_argument("--summary", metavar="OUT.json", help="with --headless: write the run's summary as JSON")
    sessions.add_argument(
        "--export-viser", metavar="OUT.viser", help="turn --replay or --script into a .viser recording, then exit"
    )
    sessions.add_argument("--export-csv", metavar="OUT.csv", help="write --replay or --script as CSV, then exit")
    sessions.add_argument("--plot", metavar="OUT.png", help="with --export-csv: also plot it")
    parser.add_argument("--verbose", action="store_true", help="log more")
    args = parser.parse_args(argv)
    if not 1 <= args.rate <= 5000:
        parser.error("--rate must be between 1 and 5000 Hz")
    if not (math.isfinite(args.encoder_noise) and 0 <= args.encoder_noise <= 1):
        parser.error("--encoder-noise must be between 0 and 1 degree")
    if not 1 <= args.scene_hz <= 120:
        parser.error("--scene-hz must be between 1 and 120 Hz")
    if not 0 <= args.port <= 65535:
        parser.error("--port must be between 0 and 65535")
    if args.control_token is not None and args.control_token_file is not None:
        parser.error("--control-token and --control-token-file are exclusive")
    args.control_token = control_token(args.control_token, args.control_token_file)
    if args.control_token is not None and not args.control_token.strip():
        parser.error("the control token must not be empty")
    if args.replay and args.script:
        parser.error("--replay and --script are exclusive")
    if (args.export_viser or args.export_csv) and not (args.replay or args.script):
        parser.error("exports need a session: --replay FILE or --script FILE")
    if args.plot and not args.export_csv:
        parser.error("--plot needs --export-csv")
    if args.summary and not args.headless:
        parser.error("--summary needs --headless")
    if not args.watchdog_stop_ms > 0:
        parser.error("--watchdog-stop-ms must be positive")
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be positive")
    if args.foxglove is not None and not (0 <= args.foxglove <= 65535):
        parser.error("--foxglove's port must be between 0 and 65535")
    if args.foxglove is not None and not args.headless and args.loop != "thread":
        parser.error("--foxglove serves the loop of this process: add --loop thread")
    if not (math.isfinite(args.delay_ms) and 0 <= args.delay_ms <= 10_000):
        parser.error("--delay-ms must be between 0 and 10000")
    if not (math.isfinite(args.tissue_clearance_mm) and 0 <= args.tissue_clearance_mm <= 100):
        parser.error("--tissue-clearance-mm must be between 0 and 100")
    if args.anatomy not in (None, NO_ANATOMY):
        try:
            load_anatomy(args.anatomy)
        except AnatomyError as error:
            parser.error(f"--anatomy: {error}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    try:
        if args.export_viser or args.export_csv:
            return runs.export(args)
        if args.replay and args.headless:
            return runs.replay_headless_command(args)
        return run(args)
    except (SessionFormatError, ScriptError, AnatomyError) as error:  # (a session's anatomy folder, gone)
        print(f"hisar-demo: {error}", file=sys.stderr)
        return 2


def config_for(args: argparse.Namespace) -> DemoConfig:
    """The server's configuration for a command line (the bench builds the demo's loop from it too)."""
    return DemoConfig(
        host=args.host,
        port=args.port,
        rate_hz=args.rate,
        scene_hz=args.scene_hz,
        solver=args.solver,
        control_token=args.control_token,
        allowed_hosts=tuple(args.allowed_host),
        watchdog_stop_s=args.watchdog_stop_ms / 1e3,
        control_process=args.loop == "process",
        simulation=runs.simulation_options(args),
        arm=args.arm,
        input_devices=input_devices(args.input_device),
        monitor_render=args.monitor_render,
        delay_s=args.delay_ms / 1e3,
    )


def run(args: argparse.Namespace) -> int:
    config = config_for(args)
    stop_requested = []

    def request_stop(signum: int, _frame: object) -> None:
        stop_requested.append(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    deadline = time.monotonic() + args.duration if args.duration else float("inf")

    def keep_running(loop_alive: bool) -> bool:
        return not stop_requested and loop_alive and time.monotonic() < deadline

    if args.headless:
        loop = runs.loop_for(args, config)
        monitor = loop.monitor
        assert monitor is not None  # (LoopRecipe.build installs it)
        live = runs.foxglove_live(args, loop)
        loop.start()
        while keep_running(loop.running):
            time.sleep(0.05)
        loop.stop()
        if live is not None:
            live.close()
        summary = runs.summary(loop, monitor)
        text = json.dumps(summary, indent=2)
        print(text)
        if args.summary:
            Path(args.summary).write_text(text + "\n", encoding="utf-8")
        for problem in monitor.broken:
            print(f"hisar-demo: invariant broken: {problem}", file=sys.stderr)
        return 1 if loop.error or monitor.broken else 0

    loop = serve_loop(runs.recipe_for(args, config), config)
    live = runs.foxglove_live(args, loop)
    demo = DemoServer(config, loop=loop, replay=args.replay is not None)
    demo.start()
    print_ready(f"http://{'localhost' if args.host == '127.0.0.1' else args.host}:{demo.port}")
    while keep_running(demo.loop.running or demo.replaying):
        time.sleep(0.05)
    demo.stop()
    if live is not None:
        live.close()
    if demo.loop.error is not None:
        print(f"control loop failed: {demo.loop.error!r}", file=sys.stderr)
        return 1
    if stop_requested:  # Ctrl-C or a supervisor's SIGTERM: a clean stop
        print(f"hisar-demo: stopped ({signal.Signals(stop_requested[0]).name})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
