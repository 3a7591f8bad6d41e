"""Fulcrum estimators side by side: every estimator under every port model, on the shipped scripts.

Section 5 of the paper names what its evaluation left out: a fulcrum that is not a fixed point and
joint readings that are not exact. Here each estimator (hisar.estimator.ESTIMATORS) drives the
controller through the shipped scripts (assets/scripts/, run back to back as one session) under each
port model (hisar.port: ideal, compliant), with encoder noise on the readings, and the estimate is
compared with the true λ, the distance from {r} to the true pivot along the axis (Eq. 7).

Outputs ``DIR/estimators.csv`` (``t,port_model,estimator,lambda_error_m``, λ̂ − λ at 50 Hz),
``DIR/estimators.png``, and prints the RMS of λ̂ − λ per port model and estimator, per script and
over all, and the run's floor: the RMS of λ minus its own mean over the last FLOOR_CYCLES cycles,
what even an estimate that knew the true λ but smoothed it over 10 ms would miss it by. A second
table splits each run's error by what the plant was doing (:data:`PHASES`): at rest, while the true
pivot sinks or rises through the wall, in the first STROKE_START_S of a stroke, or in a steady stroke.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hisar.assets import assets_dir
from hisar.estimator import ESTIMATORS
from hisar.port import PORT_MODELS, WALL_NORMAL, PortOptions
from hisar.script import ScriptRunner, load_script
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator

RATE_HZ = 500.0  # the demo's control rate
ROW_HZ = 50.0  # CSV rows per second of simulated time
DEFAULT_NOISE_DEG = 0.005  # σ of each joint reading: about a 16-bit encoder's count (360°/2¹⁶)
MAX_SCRIPT_SECONDS = 120.0
COLUMNS = ("t", "port_model", "estimator", "lambda_error_m")
FLOOR_CYCLES = 5  # the floor's window: 10 ms at 500 Hz
PLOT_RANGE_MM = 20.0  # the plot's λ̂ − λ axis is clipped here (the two-line method's outliers reach metres)
# What the plant was doing, from its true state (the estimators never see it), first match wins:
REST, SINKING, START, STEADY = "rest", "pivot sinking", "stroke start", "steady stroke"
PHASES = (REST, SINKING, START, STEADY)
SINK_WINDOW_S = 0.1  # the pivot is "sinking" if it moved along the wall normal ...
SINK_DISTANCE = 0.5e-3  # m ... by more than this within the window
STROKE_START_S = 0.25  # the first part of a stroke after rest
REST_STEP = 1e-6  # rad: a cycle whose joints moved less than this (in norm) is at rest (a hold's QP creeps)


@dataclass
class Run:
    """One estimator under one port model: λ̂ − λ per CSV row, and which script each row is in."""

    port_model: str
    estimator: str
    t: list[float] = field(default_factory=list)
    error: list[float] = field(default_factory=list)
    script: list[str] = field(default_factory=list)
    floor: list[float] = field(default_factory=list)  # per row: λ − mean of the last FLOOR_CYCLES λ (m)
    phase: list[str] = field(default_factory=list)  # per row: one of PHASES


def shipped_scripts() -> list[Path]:
    return sorted((assets_dir() / "scripts").glob("*.script"))


def run(
    port_model: str, estimator: str, scripts: Sequence[Path], encoder_noise: float, rate_hz: float = RATE_HZ
) -> Run:
    """Run the scripts back to back, one session, with ``estimator`` driving the controller."""
    sim = Simulation(
        dt=1.0 / rate_hz, estimator=estimator, port_options=PortOptions(port_model), encoder_noise=encoder_noise
    )
    teleop = Teleoperator(sim)
    out = Run(port_model, estimator)
    every = max(1, round(rate_hz / ROW_HZ))
    recent: deque[float] = deque(maxlen=FLOOR_CYCLES)
    depth: deque[float] = deque(maxlen=max(1, round(SINK_WINDOW_S * rate_hz)) + 1)  # the pivot along the normal
    moving_for = 0  # cycles since the plant last stood still
    for path in scripts:
        runner = ScriptRunner(load_script(path), rate_hz)
        for _ in range(int(MAX_SCRIPT_SECONDS * rate_hz)):
            for command in runner.commands(teleop.cycle_index, teleop):
                teleop.submit(command)
            report = teleop.cycle()
            lam = report.cycle_report.plant.lambda_true
            recent.append(lam)
            step = report.cycle_report.plant
            depth.append(float(step.pivot @ WALL_NORMAL) if step.pivot is not None else 0.0)
            moving_for = moving_for + 1 if float(np.linalg.norm(step.applied_dq)) >= REST_STEP else 0
            if report.cycle % every == 0:
                out.t.append(report.cycle / rate_hz)
                out.error.append(report.cycle_report.estimator.lambda_hat - lam)
                out.script.append(path.stem)
                out.floor.append(lam - sum(recent) / len(recent))
                out.phase.append(phase(moving_for, max(depth) - min(depth), rate_hz))
            if runner.finished:
                break
    return out


def phase(moving_for: int, sink: float, rate_hz: float) -> str:
    """The cycle's phase (:data:`PHASES`), from the cycles since the plant stood still and the pivot's
    motion along the wall normal over the last SINK_WINDOW_S (m)."""
    if moving_for == 0:
        return REST
    if sink > SINK_DISTANCE:
        return SINKING
    return START if moving_for <= STROKE_START_S * rate_hz else STEADY


def rms(values: Sequence[float]) -> float:
    return math.sqrt(float(np.mean(np.square(values)))) if len(values) else float("nan")


def write_csv(runs: Sequence[Run], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for r in runs:
            for t, e in zip(r.t, r.error, strict=True):
                writer.writerow([f"{t:.3f}", r.port_model, r.estimator, repr(e)])


def rms_table(runs: Sequence[Run]) -> str:
    """RMS of λ̂ − λ (mm): a row per port model and estimator, a column per script, one for all, and the floor."""
    scripts = list(dict.fromkeys(s for r in runs for s in r.script))
    head = ["port model", "estimator", *scripts, "all", "floor"]
    rows = []
    for r in runs:
        by_script = [rms([e for e, s in zip(r.error, r.script, strict=True) if s == name]) for name in scripts]
        values = [*by_script, rms(r.error), rms(r.floor)]
        rows.append([r.port_model, r.estimator, *(f"{1e3 * v:.3f}" for v in values)])
    widths = [max(len(str(row[i])) for row in [head, *rows]) for i in range(len(head))]
    lines = ["RMS of λ̂ − λ (mm)", "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)


def phase_table(runs: Sequence[Run]) -> str:
    """Per port model and estimator, per phase: the RMS of λ̂ − λ (mm), the share of time and of Σ(λ̂ − λ)²."""
    head = ["port model", "estimator", *PHASES]
    rows = []
    for r in runs:
        error, total = np.asarray(r.error), float(np.sum(np.square(r.error)))
        cells = []
        for name in PHASES:
            mine = error[[p == name for p in r.phase]] if r.phase else error[:0]
            share = float(np.sum(np.square(mine))) / total if total > 0 else 0.0
            value = f"{1e3 * rms(mine):.2f}" if len(mine) else "–"
            cells.append(f"{value} ({100 * len(mine) / len(error):.0f}% t, {100 * share:.0f}% e²)")
        rows.append([r.port_model, r.estimator, *cells])
    widths = [max(len(str(row[i])) for row in [head, *rows]) for i in range(len(head))]
    lines = ["RMS of λ̂ − λ (mm) by phase (share of the time, share of the squared error)"]
    lines += ["  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)) for row in [head, *rows]]
    return "\n".join(lines)


def plot(runs: Sequence[Run], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = list(dict.fromkeys(r.port_model for r in runs))
    fig, axes = plt.subplots(len(models), 1, figsize=(10, 2.8 * len(models)), sharex=True, squeeze=False)
    for ax, model in zip(axes[:, 0], models, strict=True):
        for r in (r for r in runs if r.port_model == model):
            ax.plot(r.t, 1e3 * np.asarray(r.error), lw=0.9, label=f"{r.estimator} (RMS {1e3 * rms(r.error):.2f} mm)")
        first = next(r for r in runs if r.port_model == model)
        starts = [i for i in range(len(first.script)) if i == 0 or first.script[i] != first.script[i - 1]]
        for i in starts:
            ax.axvline(first.t[i], color="0.8", lw=0.8, zorder=0)
            ax.annotate(first.script[i], (first.t[i], 1), xycoords=("data", "axes fraction"), va="top", fontsize=7)
        ax.set_ylabel("λ̂ − λ (mm)")
        ax.set_ylim(-PLOT_RANGE_MM, PLOT_RANGE_MM)
        worst = max(float(np.max(np.abs(r.error))) for r in runs if r.port_model == model) * 1e3
        clipped = f" (axis clipped at ±{PLOT_RANGE_MM:g} mm; worst {worst:.0f} mm)" if worst > PLOT_RANGE_MM else ""
        ax.set_title(f"{model} port{clipped}", fontsize=10)
        ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s), the shipped scripts back to back")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hisar-estimators", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, required=True, help="directory for estimators.csv and estimators.png")
    parser.add_argument(
        "--encoder-noise",
        type=float,
        default=DEFAULT_NOISE_DEG,
        metavar="DEG",
        help=f"σ of each joint reading, degrees (default {DEFAULT_NOISE_DEG}; 0 for exact readings)",
    )
    parser.add_argument(
        "--script", type=Path, action="append", help="a script to run (repeatable; default: assets/scripts/*.script)"
    )
    parser.add_argument("--rate", type=float, default=RATE_HZ, help=f"control rate, Hz (default {RATE_HZ:g})")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.encoder_noise) and args.encoder_noise >= 0):
        parser.error("--encoder-noise must be ≥ 0")
    scripts = args.script or shipped_scripts()
    for path in scripts:
        load_script(path)  # a bad script fails before any run
    args.out.mkdir(parents=True, exist_ok=True)
    noise = math.radians(args.encoder_noise)
    runs = [run(model, name, scripts, noise, args.rate) for model in PORT_MODELS for name in ESTIMATORS]
    write_csv(runs, args.out / "estimators.csv")
    plot(runs, args.out / "estimators.png")
    print(f"encoder noise σ = {args.encoder_noise:g}° per joint; {len(scripts)} script(s) back to back")
    print(rms_table(runs))
    print(f"floor: RMS of λ − its mean over the last {FLOOR_CYCLES} cycles, in the same run")
    print(phase_table(runs))
    print(
        f"phases: {REST}: the joints moved less than {REST_STEP:g} rad; {SINKING}: the true pivot moved more than "
        f"{1e3 * SINK_DISTANCE:g} mm along the wall normal in {SINK_WINDOW_S:g} s; {START}: the first "
        f"{STROKE_START_S:g} s of motion after rest; {STEADY}: the rest of the motion"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
