"""The Fig. 4 trajectory table: one row per step, the columns :mod:`fig4` writes and :mod:`section4` judges.

Row 0 is the start. ``des_*`` and ``act_*`` are the commanded and actual gaze poses as displacements
from the initial gaze frame, in its axes; ``cmd_*`` is what the step asked of the gaze frame and
``step_*`` what the gaze frame did, both in the gaze frame at the step's start (zeros in row 0);
``fulcrum_*`` is the summed motion of the instrument's point at the fulcrum (Fig. 4's dashes) and
``axis_turn`` the angle the instrument axis turned in the step (rad).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

Columns = dict[str, NDArray]
DOF = ("x", "y", "z", "rx", "ry", "rz")
POSE_GROUPS = ("des", "act", "cmd", "step")
COLUMNS = (
    ["step"]
    + [f"{group}_{d}" for group in POSE_GROUPS for d in DOF]
    + ["fulcrum_x", "fulcrum_y", "fulcrum_z", "axis_turn", "port_distance", "lambda_est", "lambda_true", "qp_status"]
)


def read_csv(path: Path) -> Columns:
    """The CSV as columns: floats, and ``qp_status`` as strings."""
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    out: Columns = {}
    for name in COLUMNS:
        values = [row[name] for row in rows]
        out[name] = np.array(values) if name == "qp_status" else np.array(values, dtype=float)
    return out


def group(cols: Columns, name: str) -> NDArray[np.float64]:
    """The 6-vectors of one pose group (``des``, ``act``, ``cmd``, ``step``) as an (n, 6) array."""
    return np.column_stack([cols[f"{name}_{d}"] for d in DOF])


def errors_from_columns(cols: Columns) -> NDArray[np.float64]:
    """act − des per row and DOF (m, rad)."""
    return group(cols, "act") - group(cols, "des")
