"""What Section 4 reports about Fig. 4, as checks on the per-task CSV columns of :mod:`fig4`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hisar.experiments.fig4 import errors_from_columns
from hisar.geometry import Geometry

Columns = dict[str, NDArray]
FULCRUM_XY_STEP_BOUND = 5e-6  # m per step: 0.5% of the caption's 1 mm increments


@dataclass(frozen=True)
class Check:
    statement: str
    passed: bool
    evidence: str


def _rms(x: NDArray, axis: int = 0) -> NDArray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def _commanded(cols: Columns) -> NDArray[np.float64]:
    return np.column_stack([cols[f"des_{d}"] for d in ("x", "y", "z", "rx", "ry", "rz")])


def gaze_equivalent_error(columns: dict[str, Columns], gaze_distance: float | None = None) -> dict[str, float]:
    """RMS ‖act − des‖ / RMS ‖des‖ per task, rotations counted as arcs at the gaze distance.

    A camera rotation δ sweeps the gaze point by D·δ, so this puts the paper's mm and rad on one
    scale that a user sees in the image.
    """
    D = gaze_distance if gaze_distance is not None else Geometry().gaze_distance
    scale = np.array([1, 1, 1, D, D, D])
    out = {}
    for name, cols in columns.items():
        e = errors_from_columns(cols) * scale
        d = _commanded(cols) * scale
        out[name] = float(_rms(np.linalg.norm(e, axis=1)) / max(_rms(np.linalg.norm(d, axis=1)), 1e-12))
    return out


def check_section4(columns: dict[str, Columns]) -> list[Check]:
    """One check per statement of Section 4; thresholds are in the docstrings' terms."""
    checks = []
    rms_err = {name: _rms(errors_from_columns(cols)) for name, cols in columns.items()}
    travel = {name: float(_rms(np.linalg.norm(_commanded(cols)[:, :3], axis=1))) for name, cols in columns.items()}

    e = errors_from_columns(columns["rotate-view"])
    des_rz = float(np.max(np.abs(columns["rotate-view"]["des_rz"])))
    pos, rot = float(np.max(np.abs(e[:, :3]))), float(np.max(np.abs(e[:, 3:])))
    checks.append(
        Check(
            "rotate-view is tracked exactly (θ7 alone does it)",
            pos <= 1e-5 and rot <= 1e-3 * des_rz,
            f"max position error {pos * 1e3:.4f} mm, max rotation error {rot:.2e} rad of {des_rz:.2f} rad commanded",
        )
    )

    # The instrument's point at the fulcrum slides along an axis that turns a little each step, so its
    # x, y motion in the step's {f} is second order (slide x turn), while Eq. 6 holds J_f Δq to ε_f.
    xy_paths = [np.column_stack([c["fulcrum_x"], c["fulcrum_y"]]) for c in columns.values()]
    xy = max(float(np.max(np.abs(p))) for p in xy_paths)
    xy_step = max(float(np.max(np.abs(np.diff(p, axis=0)))) for p in xy_paths)
    z = max(float(np.max(np.abs(c["fulcrum_z"]))) for c in columns.values())
    checks.append(
        Check(
            "fulcrum x, y motion is effectively zero, z is free",
            xy <= 1e-2 * z and xy_step <= FULCRUM_XY_STEP_BOUND and z >= 1e-3,
            f"max |fulcrum x, y| {xy * 1e6:.1f} µm ({xy_step * 1e6:.2f} µm per step at most)"
            f" vs max |fulcrum z| {z * 1e3:.2f} mm",
        )
    )

    r = rms_err["translate-gaze"]
    pos_rel = float(np.linalg.norm(r[:3]) / travel["translate-gaze"])
    checks.append(
        Check(
            "translate-gaze: close positional tracking at the expense of x, y rotation",
            pos_rel <= 0.05 and min(r[3], r[4]) >= 0.01 and min(r[3], r[4]) >= 10 * r[5],
            f"RMS position error {pos_rel:.1%} of the travel;"
            f" RMS rotation error x {r[3]:.4f}, y {r[4]:.4f}, z {r[5]:.5f} rad",
        )
    )

    r = rms_err["zoom-gaze"]
    z_rel = float(r[2] / travel["zoom-gaze"])
    checks.append(
        Check(
            "zoom-gaze: good translation, substantial rotation error about x",
            z_rel <= 0.05 and r[3] >= 0.01 and r[3] >= 10 * max(r[4], r[5]),
            f"RMS z error {z_rel:.1%} of the travel; RMS rotation error x {r[3]:.4f}, y {r[4]:.5f}, z {r[5]:.5f} rad",
        )
    )

    scores = gaze_equivalent_error(columns)
    worst = max(scores, key=scores.get)
    checks.append(
        Check(
            "pivot-gaze tracks the poorest",
            worst == "pivot-gaze",
            ", ".join(f"{k} {v:.3f}" for k, v in sorted(scores.items(), key=lambda kv: -kv[1])),
        )
    )
    return checks
