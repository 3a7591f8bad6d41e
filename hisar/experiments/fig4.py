"""Figure 4 of the paper: the four view tasks on the 30° scope, commanded vs actual gaze motion.

Each task runs ``steps`` iterations; the caption's increment is applied for the first half and its
negative for the second, so every trajectory goes out and comes back. The commanded trajectory (thin
lines) is the composition of those increments; the actual one (thick) is the gaze frame's displacement
from its initial pose, both in the initial gaze frame. By default (closed loop) each step asks the
controller for the displacement from the actual gaze frame to the next commanded pose, as a
teleoperation loop tracking an integrated joystick target does; ``--open-loop`` instead asks for
exactly the caption's increment, in the current gaze frame (camera frame for zoom). ``--low-weight``
sets Appendix I's L (H = 1); the paper gives no number. The Section 4 statements are checked at the
end (:mod:`hisar.experiments.section4`); the exit status is 1 if one fails.

Outputs ``DIR/<task>.csv``, ``DIR/fig4.png``, and a table of RMS and final errors per DOF.

``--sweep-L L1 L2 ...`` runs the four tasks once per value of L instead (Section 4: "other choices
of weights could be used to force errors in certain DOF to become smaller at the expense of errors
in other DOF") and writes ``DIR/sweep-L.csv`` and ``DIR/sweep-L.png``: per task and L, the RMS
tracking error of the H-weighted and of the L-weighted rows of the task's objective (mm, rotations
as arcs at the gaze distance). The exit status is 1 if a QP failed or the axis left the port.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hisar.experiments.columns import COLUMNS, DOF, Columns, errors_from_columns, read_csv
from hisar.experiments.fig4_runs import CAPTION_INCREMENTS, DEFAULT_DT, DEFAULT_STEPS, MM, TaskRun, run_task
from hisar.experiments.fig4_sweep import PORT_TOLERANCE, plot_sweep, sweep_low_weight, sweep_table, write_sweep_csv
from hisar.experiments.section4 import check_section4, gaze_equivalent_error, lambda_convergence
from hisar.tasks import L
from hisar.weights import WEIGHT_MAX, WEIGHT_MIN, Weights


def write_csv(run: TaskRun, path: Path) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        for k in range(len(run.des)):
            values = [
                *run.des[k],
                *run.act[k],
                *run.cmd[k],
                *run.step[k],
                *run.fulcrum[k],
                run.axis_turn[k],
                run.port_distance[k],
                run.lambda_est[k],
                run.lambda_true[k],
            ]
            writer.writerow([k, *(repr(float(v)) for v in values), run.qp_status[k]])


def plot(runs: Sequence[TaskRun], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = ("tab:red", "tab:green", "tab:blue")
    fig, axes = plt.subplots(2, len(runs), figsize=(4.2 * len(runs), 6.4), sharex=True, squeeze=False)
    for col, run in enumerate(runs):
        data = run.arrays()
        steps = np.arange(len(data["des"]))
        top, bottom = axes[0, col], axes[1, col]
        for i in range(3):
            top.plot(steps, data["des"][:, i] / MM, color=colors[i], lw=0.9, alpha=0.9)
            top.plot(steps, data["act"][:, i] / MM, color=colors[i], lw=2.6, alpha=0.55)
            top.plot(steps, data["fulcrum"][:, i] / MM, color=colors[i], lw=1.2, ls="--")
            bottom.plot(steps, data["des"][:, 3 + i], color=colors[i], lw=0.9, alpha=0.9)
            bottom.plot(steps, data["act"][:, 3 + i], color=colors[i], lw=2.6, alpha=0.55)
        inc = CAPTION_INCREMENTS[run.mode]
        shown = [f"±{v / MM:g}" if i < 3 and v else (f"±{v:g}" if v else "0") for i, v in enumerate(inc)]
        top.set_title(f"{run.mode.value}\nΔx_d = [{', '.join(shown)}]", fontsize=10)
        top.set_ylabel("translation (mm)")
        bottom.set_ylabel("rotation (rad)")
        bottom.set_xlabel("step")
        for ax, min_span in ((top, 2.0), (bottom, 0.05)):
            ax.grid(alpha=0.3)
            ax.axhline(0, color="k", lw=0.5)
            lo, hi = ax.get_ylim()  # rounding-level motion should look flat, not fill the panel
            if hi - lo < min_span:
                mid = (hi + lo) / 2
                ax.set_ylim(mid - min_span / 2, mid + min_span / 2)
    from matplotlib.lines import Line2D

    styles = [
        Line2D([], [], color="gray", lw=0.9, label="commanded"),
        Line2D([], [], color="gray", lw=2.6, alpha=0.55, label="actual"),
        Line2D([], [], color="gray", lw=1.2, ls="--", label="fulcrum"),
    ] + [Line2D([], [], color=c, lw=2, label=f"{a} / r{a}") for c, a in zip(colors, "xyz", strict=True)]
    fig.legend(handles=styles, loc="lower center", ncol=6, fontsize=9, frameon=False)
    fig.suptitle("HISAR view tasks (Fig. 4): commanded thin, actual thick, fulcrum dashed", fontsize=12)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def error_table(columns: dict[str, Columns]) -> str:
    """RMS and final act − des per DOF per task: mm for translation, mrad for rotation."""
    scale = np.array([1e3, 1e3, 1e3, 1e3, 1e3, 1e3])
    header = f"{'task':<15}{'':>7}" + "".join(f"{d + (' mm' if i < 3 else ' mrad'):>11}" for i, d in enumerate(DOF))
    lines = [header, "-" * len(header)]
    for name, cols in columns.items():
        e = errors_from_columns(cols)
        rms = np.sqrt(np.mean(e**2, axis=0)) * scale
        final = e[-1] * scale
        lines.append(f"{name:<15}{'rms':>7}" + "".join(f"{v:11.4f}" for v in rms))
        lines.append(f"{'':<15}{'final':>7}" + "".join(f"{v:11.4f}" for v in final))
    return "\n".join(lines)


def _sweep(args: argparse.Namespace) -> int:
    rows = sweep_low_weight(args.sweep_L, args.steps, args.dt, args.open_loop, args.solver)
    write_sweep_csv(rows, args.out / "sweep-L.csv")
    plot_sweep(rows, args.out / "sweep-L.png")
    print(sweep_table(rows))
    bad = [r for r in rows if r.qp_failures or r.port_distance_max > PORT_TOLERANCE]
    for r in bad:
        print(
            f"[FAIL] {r.task} at L = {r.low_weight:g}: {r.qp_failures} failed QPs,"
            f" axis {r.port_distance_max:.1e} m off the port"
        )
    print(f"wrote sweep-L.csv and sweep-L.png to {args.out}")
    return 1 if bad else 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hisar-fig4", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, required=True, help="directory for the CSVs and fig4.png")
    parser.add_argument(
        "--steps", type=int, default=DEFAULT_STEPS, help=f"iterations per task (default {DEFAULT_STEPS})"
    )
    parser.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"seconds per iteration (default {DEFAULT_DT})")
    parser.add_argument(
        "--lambda-error", type=float, default=0.0, help="start the fulcrum estimate off by this much (m)"
    )
    parser.add_argument(
        "--open-loop", action="store_true", help="feed the caption's raw increments instead of tracking the trajectory"
    )
    parser.add_argument(
        "--low-weight",
        type=float,
        default=L,
        help=f"Appendix I's weight L, against H = 1 (default {L:g}, this project's choice; the paper gives no value)",
    )
    parser.add_argument(
        "--sweep-L",
        dest="sweep_L",
        type=float,
        nargs="+",
        metavar="L",
        help=f"run the tasks at each of these L (H = 1; {WEIGHT_MIN:g}–{WEIGHT_MAX:g}) and write sweep-L.csv/png",
    )
    parser.add_argument("--solver", default="piqp", help="qpsolvers backend (default piqp)")
    args = parser.parse_args(argv)
    if args.steps < 2:
        parser.error("--steps must be at least 2")
    if not args.dt > 0:
        parser.error("--dt must be positive")
    if not 0 < args.low_weight < 1:
        parser.error("--low-weight must be between 0 and H = 1")
    for value in args.sweep_L or ():
        try:
            Weights(L=value)
        except ValueError as error:
            parser.error(f"--sweep-L {value}: {error}")
    args.out.mkdir(parents=True, exist_ok=True)
    if args.sweep_L:
        return _sweep(args)
    runs = [
        run_task(mode, args.steps, args.dt, args.lambda_error, args.open_loop, args.solver, args.low_weight)
        for mode in CAPTION_INCREMENTS
    ]
    columns = {}
    for run in runs:
        path = args.out / f"{run.mode.value}.csv"
        write_csv(run, path)
        columns[run.mode.value] = read_csv(path)
    plot(runs, args.out / "fig4.png")
    print(error_table(columns))
    print()
    scores = gaze_equivalent_error(columns)
    print(
        "relative tracking error (rotations as arcs at the gaze distance): "
        + ", ".join(f"{k} {v:.3f}" for k, v in scores.items())
    )
    convergence = lambda_convergence(columns)
    if convergence:
        print(convergence)
    checks = check_section4(columns)
    for check in checks:
        print(f"[{'PASS' if check.passed else 'FAIL'}] {check.statement}: {check.evidence}")
    print(f"wrote {', '.join(f'{m.value}.csv' for m in CAPTION_INCREMENTS)} and fig4.png to {args.out}")
    return 0 if all(c.passed for c in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
