"""``hisar-metrics SESSION|SCRIPT ...``: a run's study metrics (hisar.metrics) as a table, JSON and a plot.

A recorded session (.jsonl or .mcap) is replayed headless, a script (assets/scripts/*.script) run
headless, as fast as they go; ``--markdown`` prints one row per run (the table in docs/metrics.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from hisar import commands as cmd
from hisar.geometry import Geometry
from hisar.metrics import MetricsCollector, session_metrics
from hisar.replay import CommandSource, SessionPlayer, run_offline, scripted_simulation, teleop_for
from hisar.script import ScriptError, ScriptRunner, load_script
from hisar.session import SessionFormatError, read_session
from hisar.teleop import Teleoperator

SCRIPT_RATE_HZ = 500.0
SCRIPT_LIMIT_S = 600.0
TAIL_S = 1.0  # a script ends at its last step: the arm comes to rest in the second after


class _Watched:
    """A command source that tells the collector what it gives each cycle."""

    def __init__(self, source: CommandSource, collector: MetricsCollector) -> None:
        self.source, self.collector = source, collector

    @property
    def finished(self) -> bool:
        return self.source.finished

    def commands(self, cycle: int, teleop: Teleoperator) -> list[cmd.Command]:
        commands = self.source.commands(cycle, teleop)
        self.collector.commands(cycle, commands)
        return commands


class _Idle:
    finished = False

    def commands(self, cycle: int, teleop: Teleoperator) -> list[cmd.Command]:
        return []


def run_metrics(path: Path | str, arm: str = "hisar7", solver: str = "daqp", series: bool = False) -> dict[str, Any]:
    """Replay a session, or run a script, and measure it; ``series`` adds the per-cycle curves to plot."""
    path = Path(path)
    if path.suffix == ".script":
        steps = load_script(path)
        rate = SCRIPT_RATE_HZ
        teleop = Teleoperator(scripted_simulation(steps, Geometry.for_arm(arm), 1.0 / rate, solver))
        source: CommandSource = ScriptRunner(steps, rate)
        limit = round(SCRIPT_LIMIT_S * rate)
    else:
        session = read_session(path)
        rate = session.header.rate_hz
        teleop = teleop_for(session.header)
        source = SessionPlayer(session)
        limit = session.last_cycle + 1
    sim = teleop.sim
    collector = MetricsCollector(rate, sim.geometry.angle_of_view, sim.plant.port.copy(), teleop.mode.value)
    run_offline(teleop, _Watched(source, collector), limit, collector)
    if path.suffix == ".script":
        run_offline(teleop, _Watched(_Idle(), collector), round(TAIL_S * rate), collector)
    result = {"source": str(path), **session_metrics(collector)}
    if series:
        result["series"] = collector.series()
    return result


COLUMNS = (  # (key, heading, format)
    ("duration_s", "duration (s)", "{:.1f}"),
    ("gaze_path_m", "gaze path (mm)", "mm"),
    ("view_rotation_deg", "view rotation (°)", "{:.1f}"),
    ("commands", "commands", "{}"),
    ("actions", "actions", "{}"),
    ("mode_switches", "mode switches", "{}"),
    ("target_in_view_fraction", "target in view", "%"),
    ("centring_error_deg_mean", "centring error, mean (°)", "{:.1f}"),
    ("centring_error_deg_final", "final (°)", "{:.2f}"),
    ("jerk_rms", "jerk RMS (m/s³)", "{:.2f}"),
    ("fulcrum_excursion_m", "fulcrum excursion (µm)", "um"),
    ("fulcrum_lateral_travel_m", "lateral travel at the port (µm)", "um"),
    ("insertion_range_m", "insertion range (mm)", "mm"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if fmt == "mm":
        return f"{value * 1e3:.1f}"
    if fmt == "um":
        return f"{value * 1e6:.2f}"
    if fmt == "%":
        return f"{value * 100:.1f} %"
    return fmt.format(value)


def markdown_table(rows: list[tuple[str, dict[str, Any]]]) -> str:
    """One row per (name, metrics): the columns of ``COLUMNS``."""
    lines = ["| run | " + " | ".join(h for _, h, _ in COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for name, metrics in rows:
        lines.append(f"| {name} | " + " | ".join(_cell(metrics.get(k), f) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines)


def plot(result: dict[str, Any], out: Path) -> None:
    """Gaze speed, centring error and the fulcrum estimate's error over time, segments marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = result["series"]
    t = [i / result["rate_hz"] for i in range(len(series["gaze_speed"]))]
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    axes[0].plot(t, [v * 1e3 for v in series["gaze_speed"]], lw=1)
    axes[0].set_ylabel("gaze speed (mm/s)")
    axes[1].plot(t, series["centring_deg"], lw=1, color="tab:orange")
    axes[1].set_ylabel("target off axis (°)")
    axes[2].plot(t, [v * 1e6 for v in series["fulcrum_error"]], lw=1, color="tab:red")
    axes[2].set_ylabel("‖f̂ − port‖ (µm)")
    axes[2].set_xlabel("time (s)")
    for segment in result["segments"]:
        for ax in axes:
            ax.axvline(segment["start_s"], color="0.7", lw=0.6)
        axes[0].annotate(segment["label"][:18], (segment["start_s"], 1.0), xycoords=("data", "axes fraction"),
                         rotation=90, fontsize=6, va="top", ha="right", color="0.4")  # fmt: skip
    fig.suptitle(Path(result["source"]).name)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hisar-metrics", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", metavar="SESSION", help="a session (.jsonl, .mcap) or a script (.script)")
    parser.add_argument("--json", metavar="OUT.json", help="write the metrics (whole run and segments) as JSON")
    parser.add_argument("--plot", metavar="OUT.png", help="plot the (first) run over time")
    parser.add_argument("--markdown", action="store_true", help="one table row per run, whole runs only")
    parser.add_argument("--arm", default="hisar7", choices=("hisar7", "hisar8"), help="a script's arm")
    args = parser.parse_args(argv)
    results = []
    for run in args.runs:
        try:
            results.append(run_metrics(run, args.arm, series=bool(args.plot) and not results))
        except (OSError, SessionFormatError, ScriptError) as error:
            print(f"hisar-metrics: {error}", file=sys.stderr)
            return 2
    if args.plot:
        plot(results[0], Path(args.plot))
    for result in results:
        result.pop("series", None)
    if args.json:
        Path(args.json).write_text(json.dumps(results if len(results) > 1 else results[0], indent=2) + "\n")
    if args.markdown:
        print(markdown_table([(Path(r["source"]).stem, r["whole"]) for r in results]))
    else:
        for result in results:
            rows = [("whole run", result["whole"])] + [
                (f"{s['start_s']:.2f} s: {s['label']}", s) for s in result["segments"]
            ]
            print(f"{result['source']}\n{markdown_table(rows)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
