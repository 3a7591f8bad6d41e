"""Section 5's singularity, crossed: the torso-crossing script on the 7- and the 8-axis arm.

The script (assets/scripts/torso-crossing.script) pans the gaze so that the wrist heads straight at
the torso axis, where the 3-axis positioning linkage of the paper's arm is singular (Eq. 9). The
7-axis arm is slowed by the damper and stops near its 60 mm stop distance; the 8-axis arm uses its
upper-arm roll (the "torsional degree of freedom along the axis of the link" Section 5 proposes)
to take the wrist around the axis and on to the other side. For each arm this writes the wrist's
distance from the torso axis and its path seen from above (CSV, and a PNG with ``--plot``), and prints
the run's figures.

    python -m hisar.experiments.torso_crossing --out out/torso --plot docs/torso-crossing.png
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hisar.arm import ARMS
from hisar.assets import asset
from hisar.control.constraints import SingularityDamper
from hisar.control.controller import DEFAULT_SOLVER
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.replay import run_offline, scripted_simulation
from hisar.script import ScriptRunner, load_script
from hisar.teleop import Teleoperator, TeleopReport

SCRIPT = "scripts/torso-crossing.script"
RATE_HZ = 500.0  # the demo's default control rate
MAX_SECONDS = 60.0


@dataclass
class Crossing:
    """One arm's run of the script: per-cycle wrist data and the invariant monitor's figures."""

    arm: str
    monitor: InvariantMonitor = field(default_factory=InvariantMonitor)
    time: list[float] = field(default_factory=list)  # s
    distance: list[float] = field(default_factory=list)  # m, wrist from the torso axis (Eq. 9, 9')
    wrist: list[NDArray[np.float64]] = field(default_factory=list)  # m, in {b}
    gaze_error: list[float] = field(default_factory=list)  # m, the monitor's running gaze shortfall

    def __call__(self, report: TeleopReport) -> None:
        self.monitor(report)
        self.time.append(report.cycle / RATE_HZ)
        self.distance.append(report.singularity_distance)
        self.wrist.append(report.cycle_report.kinematics_after.poses["wrist"][:3, 3].copy())
        self.gaze_error.append(self.monitor.final_gaze_error_m())

    @property
    def wrist_path(self) -> NDArray[np.float64]:
        return np.array(self.wrist)

    def figures(self) -> dict[str, float | int | str | list[str]]:
        path = self.wrist_path
        return {
            "arm": self.arm,
            "cycles": self.monitor.steps,
            "start_distance_m": self.distance[0],
            "min_singularity_distance_m": self.monitor.min_singularity_distance_m,
            "final_singularity_distance_m": self.distance[-1],
            # The approach runs along -y of {b}: a wrist that ends at y < 0 has passed the axis.
            "final_wrist_y_m": float(path[-1, 1]),
            "final_gaze_error_m": self.monitor.final_gaze_error_m(),
            "max_port_distance_m": self.monitor.max_port_distance_m,
            "max_fulcrum_xy_commanded_m": self.monitor.max_fulcrum_xy_commanded_m,
            "max_joint_limit_excess_rad": self.monitor.max_joint_limit_excess_rad,
            "qp_failures": self.monitor.qp_failures,
            "invariants_broken": self.monitor.broken,
        }


def run_crossing(arm: str, script: Path | str | None = None, solver: str = DEFAULT_SOLVER) -> Crossing:
    """Run the script (default: the shipped torso-crossing one) on ``arm``, as fast as possible."""
    steps = load_script(script or asset(SCRIPT))
    teleop = Teleoperator(scripted_simulation(steps, Geometry.for_arm(arm), 1.0 / RATE_HZ, solver))
    crossing = Crossing(arm)
    run_offline(teleop, ScriptRunner(steps, RATE_HZ), round(MAX_SECONDS * RATE_HZ), crossing)
    return crossing


def write_csv(crossing: Crossing, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = np.column_stack([crossing.time, crossing.distance, crossing.wrist_path, crossing.gaze_error])
    header = "t_s,singularity_distance_m,wrist_x_m,wrist_y_m,wrist_z_m,gaze_error_m"
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.9g")


def plot(crossings: Sequence[Crossing], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    damper = SingularityDamper()
    colors = {"hisar7": "#c0392b", "hisar8": "#2471a3"}
    labels = {"hisar7": "7-axis (paper)", "hisar8": "8-axis (upper-arm roll, Section 5)"}
    fig, (ax_d, ax_p) = plt.subplots(1, 2, figsize=(11, 4.4), gridspec_kw={"width_ratios": [1.5, 1]})
    for c in crossings:
        ax_d.plot(c.time, np.array(c.distance) * 1e3, color=colors.get(c.arm), label=labels.get(c.arm, c.arm))
        top = c.wrist_path * 1e3
        ax_p.plot(top[:, 0], top[:, 1], color=colors.get(c.arm), label=labels.get(c.arm, c.arm))
        ax_p.plot(top[-1, 0], top[-1, 1], "o", color=colors.get(c.arm))
    ax_d.axhline(damper.stop * 1e3, color="0.3", ls="--", lw=1)
    ax_d.axhline(damper.influence * 1e3, color="0.6", ls=":", lw=1)
    ax_d.text(0.2, damper.stop * 1e3 + 4, "damper stop", fontsize=8, color="0.3")
    ax_d.text(0.2, damper.influence * 1e3 + 4, "damper influence", fontsize=8, color="0.5")
    ax_d.set(xlabel="time (s)", ylabel="wrist distance from the torso axis (mm)", ylim=(0, None))
    ax_d.set_title("Eq. (9): the wrist's distance from the singularity", fontsize=10)
    ax_d.legend(fontsize=8, loc="upper right")
    for radius, style in ((damper.stop, "--"), (damper.influence, ":")):
        ax_p.add_patch(plt.Circle((0, 0), radius * 1e3, fill=False, ls=style, color="0.5"))
    ax_p.plot(0, 0, "k+", ms=10)
    ax_p.set(xlabel="x of {b} (mm)", ylabel="y of {b} (mm)", aspect="equal")
    ax_p.set_title("the wrist seen from above; + is the torso axis", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m hisar.experiments.torso_crossing",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--script", default=None, help="the script to run (default: the shipped torso-crossing one)")
    parser.add_argument("--arms", nargs="+", choices=tuple(ARMS), default=list(ARMS))
    parser.add_argument("--out", type=Path, default=None, help="write one CSV per arm into this folder")
    parser.add_argument("--plot", type=Path, default=None, help="write the PNG here")
    parser.add_argument("--solver", default=DEFAULT_SOLVER)
    args = parser.parse_args(argv)
    crossings = [run_crossing(arm, args.script, args.solver) for arm in args.arms]
    for c in crossings:
        print(json.dumps(c.figures()))
        if args.out:
            write_csv(c, args.out / f"torso-crossing-{c.arm}.csv")
    if args.plot:
        plot(crossings, args.plot)
        print(f"wrote {args.plot}")
    return 0 if all(not c.monitor.broken for c in crossings) else 1


if __name__ == "__main__":
    raise SystemExit(main())
