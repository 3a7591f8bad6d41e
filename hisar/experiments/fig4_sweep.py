"""Figure 4's tasks against the low weight L (Section 4: "other choices of weights could be used to
force errors in certain DOF to become smaller at the expense of errors in other DOF"): per task and
L, the RMS tracking error of the H- and of the L-weighted rows of the task's objective.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hisar.experiments.fig4_runs import CAPTION_INCREMENTS, TaskRun, run_task
from hisar.tasks import GAZE_DISTANCE, Mode
from hisar.weights import task_row_errors

SWEEP_COLUMNS = ("low_weight", "task", "H_rows_mm", "L_rows_mm", "L_over_H", "port_distance_max_m", "qp_failures")
PORT_TOLERANCE = 1e-9  # m: the axis stays on the port (as test_fig4 asks of the default run)


@dataclass(frozen=True)
class SweepRow:
    """One task at one L: the RMS over the run of its objective's H- and L-row errors (m)."""

    low_weight: float
    task: str
    h_rows: float
    l_rows: float
    port_distance_max: float
    qp_failures: int

    @property
    def l_over_h(self) -> float:
        return self.l_rows / self.h_rows if self.h_rows > 0 else math.inf

    def values(self) -> tuple[object, ...]:
        return (
            repr(self.low_weight),
            self.task,
            repr(self.h_rows * 1e3),
            repr(self.l_rows * 1e3),
            repr(self.l_over_h),
            repr(self.port_distance_max),
            self.qp_failures,
        )


def sweep_row(run: TaskRun, low_weight: float, gaze_distance: float = GAZE_DISTANCE) -> SweepRow:
    """The H- and L-row errors of one Fig. 4 run (act − des, hisar.weights.task_row_errors)."""
    errors = np.array(run.act) - np.array(run.des)
    rows = [task_row_errors(run.mode.spec, e, gaze_distance) for e in errors]
    rms = {letter: float(np.sqrt(np.mean([r[letter] ** 2 for r in rows]))) for letter in ("H", "L")}
    return SweepRow(
        low_weight,
        run.mode.value,
        rms["H"],
        rms["L"],
        float(np.max(run.port_distance)),
        sum(status != "ok" for status in run.qp_status),
    )


def sweep_low_weight(
    low_weights: Sequence[float], steps: int, dt: float, open_loop: bool, solver: str
) -> list[SweepRow]:
    """Fig. 4's four tasks at each L (H = 1, w_j = [L ... L] too: view_task)."""
    return [
        sweep_row(run_task(mode, steps, dt, 0.0, open_loop, solver, low_weight), low_weight)
        for low_weight in low_weights
        for mode in CAPTION_INCREMENTS
    ]


def write_sweep_csv(rows: Sequence[SweepRow], path: Path) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(SWEEP_COLUMNS)
        writer.writerows(row.values() for row in rows)


def sweep_table(rows: Sequence[SweepRow]) -> str:
    """The sweep as a Markdown table (mm, rotations as arcs at the gaze distance)."""
    lines = [
        "| task | L | H rows (mm) | L rows (mm) | L rows / H rows |",
        "|---|---:|---:|---:|---:|",
    ]
    for row in sorted(rows, key=lambda r: (list(CAPTION_INCREMENTS).index(Mode(r.task)), r.low_weight)):
        lines.append(
            f"| {row.task} | {row.low_weight:g} | {row.h_rows * 1e3:.4f} | {row.l_rows * 1e3:.4f}"
            f" | {row.l_over_h:.3g} |"
        )
    return "\n".join(lines)


def plot_sweep(rows: Sequence[SweepRow], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [m.value for m in CAPTION_INCREMENTS]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.0 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        mine = sorted((r for r in rows if r.task == task), key=lambda r: r.low_weight)
        lw = [r.low_weight for r in mine]
        letters = Mode(task).spec.objectives[Mode(task).spec.frame]
        ax.plot(lw, [max(r.h_rows * 1e3, 1e-9) for r in mine], "o-", color="tab:blue", label="H rows")
        ax.plot(lw, [max(r.l_rows * 1e3, 1e-9) for r in mine], "s--", color="tab:orange", label="L rows")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{task}  [{letters}]", fontsize=10)
        ax.set_xlabel("L (H = 1)")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("RMS tracking error (mm, rotations as arcs)")
    axes[0, 0].legend(fontsize=9)
    fig.suptitle("Fig. 4's tasks against the low weight L: the L rows' error falls, the H rows' rises", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
