"""What hisar-demo runs, from its command line: the loop's recipe, headless runs and replays, exports."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np
from tqdm import tqdm

from app.loop.control_loop import ControlLoop
from app.loop.control_process import default_busy_wait
from app.loop.recipe import LoopRecipe
from app.loop.rings import RingBuffer, stage_times
from app.server import DemoConfig
from hisar.estimator import ESTIMATORS
from hisar.geometry import Geometry
from hisar.keep_clear import DEFAULT_ANATOMY
from hisar.monitor import InvariantMonitor
from hisar.port import PortOptions
from hisar.replay import CommandSource, SessionPlayer, replay_headless, run_offline, scripted_simulation, teleop_for
from hisar.script import ScriptRunner, load_script
from hisar.session import read_session
from hisar.simulation import SimulationOptions
from hisar.teleop import Teleoperator

EXPORT_TAIL_S = 1.0  # a script's export runs this long after its last step, to show the arm at rest


def simulation_options(args: argparse.Namespace) -> SimulationOptions:
    """The port model, encoder noise, estimator and patient of ``hisar-demo``'s options. The other
    estimators run alongside only with --compare-estimators: side by side they took a third of the demo's cycle."""
    watch = tuple(ESTIMATORS) if args.compare_estimators else ()
    clearance = args.tissue_clearance_mm / 1e3 if args.tissue_clearance_mm > 0 else None
    return SimulationOptions(
        PortOptions(args.port_model),
        math.radians(args.encoder_noise),
        args.estimator,
        watch,
        anatomy=args.anatomy or DEFAULT_ANATOMY,
        tissue_clearance=clearance,
    )


def recipe_for(args: argparse.Namespace, config: DemoConfig) -> LoopRecipe:
    """The control loop for a run: fresh, or rebuilt from a session to replay, with its command source."""
    return LoopRecipe(
        rate_hz=config.rate_hz,
        solver=config.solver,
        replay=str(args.replay) if args.replay else None,
        script=str(args.script) if args.script else None,
        record=str(args.record) if args.record else None,
        stop_when_source_ends=bool(args.headless and args.duration is None),
        options=config.simulation,
        arm=config.arm,
    )


def foxglove_live(args: argparse.Namespace, loop: object) -> Any:
    """With ``--foxglove``: serve the loop's run live to the Foxglove app (hisar.recording.foxglove_live)."""
    if args.foxglove is None:
        return None
    if not isinstance(loop, ControlLoop):
        raise SystemExit("hisar-demo: --foxglove needs the loop in this process (--loop thread)")
    try:
        from hisar.recording.foxglove_live import FoxgloveLive
    except ImportError as error:
        raise SystemExit(f"hisar-demo: --foxglove needs {error.name}: pip install 'hisar-teleop[mcap]'") from None
    sim = loop.teleop.sim
    live = FoxgloveLive(sim.geometry, sim.plant.port, loop.rate_hz, host=args.host, server_port=args.foxglove)
    loop.on_cycle = live
    print(f"hisar-demo: Foxglove live at ws://{args.host}:{live.port}", file=sys.stderr)
    return live


def loop_for(args: argparse.Namespace, config: DemoConfig) -> ControlLoop:
    """The run's control loop as a thread of this process (headless runs, tests).

    Headless, no server shares the process: the loop spins through its periods while the arm moves,
    as the control process does (a vCPU that sleeps wakes late and runs the next cycle slowly).
    """
    return recipe_for(args, config).build(busy_wait=default_busy_wait() if args.headless else 0.0)


def stage_summary(marks: RingBuffer) -> dict[str, Any]:
    """The cycles a stages ring holds (moving, or at rest): how many, their time, and each stage's median (µs)."""
    times = stage_times(marks)
    cycle = times.pop("cycle")
    if not len(cycle):
        return {"cycles": 0}
    return {
        "cycles": len(cycle),
        "cycle_us_median": round(float(np.median(cycle)) * 1e6, 1),
        "cycle_us_p99": round(float(np.percentile(cycle, 99)) * 1e6, 1),
        "stages_us_median": {name: round(float(np.median(t)) * 1e6, 2) for name, t in times.items()},
    }


def summary(loop: ControlLoop, monitor: InvariantMonitor) -> dict[str, Any]:
    stats = loop.stats()
    return {
        "steps": monitor.steps,
        "rate_hz": round(stats.rate_hz, 2),
        "overruns": stats.overruns,
        "cycle_us_median": round(stats.cycle_median * 1e6, 1),
        "cycle_us_p99": round(stats.cycle_p99 * 1e6, 1),
        # Before the loop started: the moving cycle measured, and the rate it holds (app.loop.rate).
        "start_holds_hz": loop.calibration.holds_hz if loop.calibration is not None else None,
        # The last STAGE_WINDOW cycles of each kind: a median over moving and resting cycles says little.
        "moving": stage_summary(loop.rings.stages_moving),
        "idle": stage_summary(loop.rings.stages_idle),
        "qp_failures": monitor.qp_failures,
        "max_port_distance_m": monitor.max_port_distance_m,
        "max_fulcrum_xy_step_m": monitor.max_fulcrum_xy_step_m,
        "max_fulcrum_xy_commanded_m": monitor.max_fulcrum_xy_commanded_m,
        "max_joint_limit_excess_rad": monitor.max_joint_limit_excess_rad,
        "velocity_violations": monitor.velocity_violations,
        "final_lambda_error_m": monitor.final_lambda_error_m(),
        "min_singularity_distance_m": monitor.min_singularity_distance_m,
        "min_tissue_distance_m": monitor.min_tissue_distance_m
        if math.isfinite(monitor.min_tissue_distance_m)
        else None,
        "final_gaze_error_m": monitor.final_gaze_error_m(),
        "instrument_in_view_fraction": monitor.instrument_in_view_fraction(),
        "instrument_in_central_third_fraction": monitor.instrument_in_central_third_fraction(),
        "camera_path_m": round(monitor.camera_path_m, 6),
        "final_joints_rad": loop.teleop.sim.plant.q.tolist(),
        "invariants_broken": monitor.broken,
    }


class _Progress:
    """A terminal progress bar (tqdm) fed by (done, total) calls."""

    def __init__(self, description: str, total_known: bool = True) -> None:
        self.bar: tqdm | None = None
        self.description = description
        self.total_known = total_known  # a script's length is only known once it has run

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = tqdm(
                total=total if self.total_known else None,
                desc=self.description,
                unit="cycle",
                unit_scale=True,
                file=sys.stderr,
            )
        if done % 100 == 0 or done == total:
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def replay_headless_command(args: argparse.Namespace) -> int:
    session = read_session(args.replay)
    if session.end_cycle is None:
        print(f"hisar-demo: {args.replay} was cut short; replaying what it holds", file=sys.stderr)
    progress = _Progress("replay")
    monitor = InvariantMonitor()
    result = replay_headless(session, on_cycle=monitor, progress=progress)
    progress.close()
    print(f"replayed {result.cycles} cycles; {result.checkpoints_compared} checkpoints compared", end="")
    if result.identical:
        print(": identical, bit for bit")
    else:
        print()
        for mismatch in result.mismatches[:10]:
            print(f"  mismatch at {mismatch}", file=sys.stderr)
    return 0 if result.identical and not monitor.broken else 1


def export(args: argparse.Namespace) -> int:
    """Run a session or a script offline, as fast as possible, into the requested exports."""
    from app.export import CsvExporter, ViserExporter, plot_csv

    teleop: Teleoperator
    source: CommandSource
    if args.replay:
        session = read_session(args.replay)
        teleop, rate_hz = teleop_for(session.header), session.header.rate_hz
        source = SessionPlayer(session)
        max_cycles = session.last_cycle + 1
    else:
        rate_hz = args.rate
        steps = load_script(args.script)
        options = simulation_options(args)
        teleop = Teleoperator(
            scripted_simulation(steps, Geometry.for_arm(args.arm), 1.0 / rate_hz, args.solver, options)
        )
        source = ScriptRunner(steps, rate_hz)
        max_cycles = round((args.duration or 600.0) * rate_hz)
    sinks: list[Any] = []
    if args.export_csv:
        sinks.append(CsvExporter(args.export_csv, rate_hz))
    if args.export_viser:
        sinks.append(ViserExporter(teleop, rate_hz))

    def on_cycle(report: Any) -> None:
        for sink in sinks:
            sink(report)

    progress = _Progress("export", total_known=bool(args.replay or args.duration))
    cycles = run_offline(teleop, source, max_cycles, on_cycle, progress)
    if args.script:  # the arm coming to rest after the last step
        run_offline(teleop, _Idle(), round(EXPORT_TAIL_S * rate_hz), on_cycle)
    progress.close()
    for sink in sinks:
        if isinstance(sink, CsvExporter):
            sink.close()
            print(f"wrote {args.export_csv} ({cycles} cycles)")
        else:
            size = sink.write(args.export_viser)
            print(f"wrote {args.export_viser} ({size / 1e6:.1f} MB)")
    if args.plot:
        plot_csv(args.export_csv, args.plot)
        print(f"wrote {args.plot}")
    return 0


class _Idle:
    finished = False

    def commands(self, cycle: int, teleop: Teleoperator) -> list:  # type: ignore[type-arg]
        return []
