"""A view task run headless, with a plot: the gaze point panned round a circle in the image.

Each cycle asks translate-gaze (Appendix I: {g} [H H H L L H]) for a small step along the circle;
one QP per cycle (Eq. 4) finds the joint step under the fulcrum constraint (Eq. 6) and the limits.
The plot shows the commanded and the actual path of the gaze point, and the motion of the
instrument's point at the port: x and y held by Eq. 6, z the scope sliding through the port.

    python examples/view_task_plot.py --out out/examples
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hisar import Mode, Simulation, build_task, fulcrum_point_motion
from hisar.transforms import pose_displacement

RATE = 500.0  # Hz
RADIUS = 0.010  # m, the circle the gaze point is asked to follow
SECONDS = 3.0  # one turn


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/examples"), help="directory for the PNG")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    sim = Simulation(dt=1 / RATE)
    g0 = sim.kinematics().poses["g"]
    cycles = round(SECONDS * RATE)
    angles = np.linspace(0.0, 2 * np.pi, cycles + 1)
    wanted = RADIUS * np.column_stack([np.cos(angles) - 1, np.sin(angles)])  # in the first gaze frame
    actual, fulcrum, port = [np.zeros(2)], [np.zeros(3)], []
    for k in range(cycles):
        here = pose_displacement(g0, sim.kinematics().poses["g"])[:2]
        step = np.zeros(6)
        step[:2] = wanted[k + 1] - here  # closed loop: from where the gaze point is to the next point
        report = sim.step(build_task(Mode.TRANSLATE_GAZE, step))
        actual.append(pose_displacement(g0, report.kinematics_after.poses["g"])[:2])
        fulcrum.append(fulcrum[-1] + fulcrum_point_motion(report))
        port.append(report.plant.port_distance)
    actual_mm, fulcrum_mm = np.array(actual) * 1e3, np.array(fulcrum) * 1e3
    miss = float(np.max(np.linalg.norm(actual_mm - wanted * 1e3, axis=1)))

    fig, (path, dashes) = plt.subplots(1, 2, figsize=(10, 4.2))
    path.plot(*(wanted * 1e3).T, lw=0.9, color="k", label="commanded")
    path.plot(*actual_mm.T, lw=2.5, alpha=0.5, color="tab:red", label="actual")
    path.set(xlabel="gaze x (mm)", ylabel="gaze y (mm)", title="gaze point, in the first gaze frame", aspect="equal")
    path.legend()
    t = np.arange(cycles + 1) / RATE
    for i, (axis, color) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:blue"), strict=True)):
        dashes.plot(t, fulcrum_mm[:, i], ls="--", color=color, label=f"fulcrum {axis}")
    dashes.set(xlabel="time (s)", ylabel="mm", title="instrument's point at the port (Eq. 6 holds x, y)")
    dashes.legend()
    fig.tight_layout()
    png = args.out / "view_task.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)

    print(f"{cycles} cycles at {RATE:.0f} Hz; largest miss of the commanded path: {miss:.3f} mm")
    sideways, along = np.max(np.abs(fulcrum_mm[:, :2])) * 1e3, np.ptp(fulcrum_mm[:, 2])
    print(f"the point at the port moved sideways at most {sideways:.2f} µm, along the axis {along:.2f} mm")
    print(f"largest true port distance: {max(port):.1e} m")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
