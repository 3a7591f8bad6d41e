"""Follow the instrument (issue 13, item 4): the shipped follow script, with the Follow mode and without.

The script (assets/scripts/follow-instrument.script) moves a second instrument's tip over the organs;
in the Follow mode (hisar.follow) the scope keeps it in the image's central third, its distance
within bounds and the horizon level. The same instrument path with the camera left where it is (the
script's ``mode follow`` taken out) shows what the law buys. For each run this prints the figures (the
tip in view and in the central third, from the plant's true joints against the 70° angle of view;
the camera's path; the invariants), writes a CSV per run with ``--out`` and a PNG with ``--plot``:
the tip's image position over time with the central third and the dead zone.

    python -m hisar.experiments.follow --plot docs/follow.png
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hisar.assets import asset
from hisar.control.controller import DEFAULT_SOLVER
from hisar.follow import CENTRAL_THIRD, FollowParams, horizon_angle
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.replay import run_offline, scripted_simulation
from hisar.script import ScriptRunner, Step, load_script
from hisar.teleop import Teleoperator, TeleopReport

SCRIPT = "scripts/follow-instrument.script"
RATE_HZ = 500.0  # the demo's default control rate
MAX_SECONDS = 120.0
AUTOCAM_IN_VIEW = 0.9984  # the in-view fraction AutoCam reports (the yardstick)


@dataclass
class FollowRun:
    """One run: per-cycle image position of the tip, and the invariant monitor's figures."""

    name: str
    tan_half_aov: float
    monitor: InvariantMonitor = field(default_factory=InvariantMonitor)
    time: list[float] = field(default_factory=list)  # s
    image: list[tuple[float, float]] = field(default_factory=list)  # (x right, y up) in image radii
    radius: list[float] = field(default_factory=list)  # ρ, 1 at the edge of the view cone
    depth: list[float] = field(default_factory=list)  # m, along the line of sight
    horizon: list[float] = field(default_factory=list)  # rad, φ of the camera (0: upright)

    def __call__(self, report: TeleopReport) -> None:
        self.monitor(report)
        view = report.instrument_view
        if view is None:
            return
        x, y, z = view.p_c
        scale = 1.0 / (z * self.tan_half_aov) if z > 0 else math.nan
        self.time.append(report.cycle / RATE_HZ)
        self.image.append((x * scale, -y * scale))  # image up is −y of {c}
        self.radius.append(view.radius)
        self.depth.append(view.depth)
        self.horizon.append(horizon_angle(report.cycle_report.kinematics_after.poses["c"]))

    def figures(self) -> dict[str, float | int | str | list[str] | None]:
        m = self.monitor
        return {
            "run": self.name,
            "cycles": m.steps,
            "instrument_in_view_fraction": m.instrument_in_view_fraction(),
            "instrument_in_central_third_fraction": m.instrument_in_central_third_fraction(),
            "max_image_radius": float(np.max(self.radius)),
            "camera_path_m": m.camera_path_m,
            "depth_range_m": [float(np.min(self.depth)), float(np.max(self.depth))],
            "max_horizon_deg": float(np.degrees(np.max(np.abs(self.horizon)))),
            "max_port_distance_m": m.max_port_distance_m,
            "max_fulcrum_xy_commanded_m": m.max_fulcrum_xy_commanded_m,
            "max_joint_limit_excess_rad": m.max_joint_limit_excess_rad,
            "qp_failures": m.qp_failures,
            "invariants_broken": m.broken,
        }


def without_follow(steps: list[Step]) -> list[Step]:
    """The script with its ``mode follow`` steps taken out: the same instrument path, a still camera."""
    return [s for s in steps if not (s.verb == "mode" and s.args == ("follow",))]


def run_follow(script: Path | str | None = None, follow: bool = True, solver: str = DEFAULT_SOLVER) -> FollowRun:
    """Run the script (default: the shipped follow one), as fast as possible."""
    steps = load_script(script or asset(SCRIPT))
    if not follow:
        steps = without_follow(steps)
    geometry = Geometry()
    teleop = Teleoperator(scripted_simulation(steps, geometry, 1.0 / RATE_HZ, solver))
    run = FollowRun("follow" if follow else "still camera", math.tan(geometry.angle_of_view / 2))
    run_offline(teleop, ScriptRunner(steps, RATE_HZ), round(MAX_SECONDS * RATE_HZ), run)
    return run


def write_csv(run: FollowRun, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = np.column_stack([run.time, np.array(run.image), run.radius, run.depth, run.horizon])
    header = "t_s,image_x,image_y,image_radius,depth_m,horizon_rad"
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.9g")


def plot(runs: Sequence[FollowRun], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = FollowParams()
    colors = {"follow": "#2471a3", "still camera": "#c0392b"}
    fig, (ax_i, ax_r, ax_d) = plt.subplots(1, 3, figsize=(14, 4.4), gridspec_kw={"width_ratios": [1, 1.3, 1.3]})
    for radius, style, label in (
        (1.0, "-", "edge of the 70° view"),
        (CENTRAL_THIRD, "--", "central third"),
        (params.start_radius, ":", "dead zone"),
    ):
        ax_i.add_patch(plt.Circle((0, 0), radius, fill=False, ls=style, color="0.4", label=label))
        ax_r.axhline(radius, ls=style, color="0.4", lw=1)
    for run in runs:
        image = np.array(run.image)
        color = colors.get(run.name)
        ax_i.plot(image[:, 0], image[:, 1], color=color, lw=1, label=run.name)
        ax_r.plot(run.time, run.radius, color=color, lw=1, label=run.name)
        ax_d.plot(run.time, np.array(run.depth) * 1e3, color=color, lw=1, label=run.name)
    ax_i.plot(0, 0, "k+", ms=10)
    ax_i.set(xlim=(-1.1, 1.1), ylim=(-1.1, 1.1), aspect="equal", xlabel="image x (image radii)", ylabel="image y")
    ax_i.set_title("the tip in the scope's image", fontsize=10)
    ax_i.legend(fontsize=7, loc="lower left")
    ax_r.set(xlabel="time (s)", ylabel="tip's image radius ρ (1: edge of view)", ylim=(0, None))
    ax_r.text(0.1, CENTRAL_THIRD + 0.02, "central third", fontsize=8, color="0.3")
    ax_r.set_title("tan θ / tan 35°, θ the tip's angle from the optical axis", fontsize=10)
    ax_r.legend(fontsize=8, loc="upper right")
    for bound in (params.depth_min, params.depth_max):
        ax_d.axhline(bound * 1e3, ls="--", color="0.4", lw=1)
    ax_d.set(xlabel="time (s)", ylabel="tip's distance along the line of sight (mm)")
    ax_d.set_title("the distance, kept within its bounds", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m hisar.experiments.follow",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--script", default=None, help="the script to run (default: the shipped follow one)")
    parser.add_argument("--out", type=Path, default=None, help="write one CSV per run into this folder")
    parser.add_argument("--plot", type=Path, default=None, help="write the PNG here")
    parser.add_argument("--solver", default=DEFAULT_SOLVER)
    args = parser.parse_args(argv)
    runs = [run_follow(args.script, follow, args.solver) for follow in (True, False)]
    for run in runs:
        print(json.dumps(run.figures()))
        if args.out:
            write_csv(run, args.out / f"follow-{run.name.replace(' ', '-')}.csv")
    fraction = runs[0].monitor.instrument_in_view_fraction() or 0.0
    print(f"in view with Follow: {100 * fraction:.2f} % (AutoCam reports {100 * AUTOCAM_IN_VIEW:.2f} %)")
    if args.plot:
        plot(runs, args.plot)
        print(f"wrote {args.plot}")
    return 0 if not runs[0].monitor.broken and fraction >= 0.99 else 1


if __name__ == "__main__":
    raise SystemExit(main())
