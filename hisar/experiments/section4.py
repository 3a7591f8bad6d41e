"""What Section 4 reports about Fig. 4, as checks on the per-task CSV columns of :mod:`fig4`.

Each threshold comes from the paper's words and the physics, derived where it is used. Two runs
differ from the default and are judged as the paper would have them:

- with a wrong initial fulcrum estimate (``--lambda-error``) the instrument's point at λ̂ is not at
  the port, and each turn of the axis about the port moves it sideways by (λ̂ − λ)·turn (Fig. 3's
  error); the statements are judged on the steps after λ̂ has converged;
- open-loop, each raw increment is applied in the actual gaze frame, which the accepted rotational
  error has tilted from the commanded one, so the positional path drifts from the commanded
  composition by about travel × tilt even if every step is tracked; tracking is judged per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hisar.control.constraints import FULCRUM_EPSILON
from hisar.experiments.columns import Columns, errors_from_columns, group
from hisar.geometry import Geometry

LAMBDA_CONVERGED = 1e-6  # m: λ̂ within 1 µm of λ counts as converged
# "Effectively zero", "close", "substantial", "poorest": one DOF's error against another's, an order
# of magnitude apart, in what the user sees (rotations as arcs at the gaze distance).
ORDER_OF_MAGNITUDE = 10.0


@dataclass(frozen=True)
class Check:
    statement: str
    passed: bool
    evidence: str


def _rms(x: NDArray, axis: int = 0) -> NDArray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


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
        d = group(cols, "des") * scale
        out[name] = float(_rms(np.linalg.norm(e, axis=1)) / max(_rms(np.linalg.norm(d, axis=1)), 1e-12))
    return out


def converged_from(cols: Columns) -> int | None:
    """The first row from which λ̂ stays within LAMBDA_CONVERGED of λ; None if it never does."""
    off = np.flatnonzero(np.abs(cols["lambda_est"] - cols["lambda_true"]) > LAMBDA_CONVERGED)
    if not len(off):
        return 0
    return int(off[-1]) + 1 if off[-1] + 1 < len(cols["lambda_est"]) else None


def _after_convergence(cols: Columns) -> Columns:
    """The rows from λ̂'s convergence on; all of them if λ̂ never converges (in Fig. 4, rotate-view:
    θ7 does the work, the wrist never moves the 5 mm Fig. 3's re-estimate waits for, and the axis
    hardly turns, so λ̂ hardly matters)."""
    start = converged_from(cols) or 0
    return {name: values[start:] for name, values in cols.items()}


def fulcrum_sideways_bound(cols: Columns) -> NDArray[np.float64]:
    """Per step, the largest x, y motion of the instrument's point at λ̂ that the physics allows (m).

    Eq. 6 holds the point's first-order x, y motion ᶠJ Δq to ε_f. What remains is geometry: the
    instrument slides dz through the port and turns by δφ about it, so the point, carried dz/cos δφ
    along the new axis, is |dz|·tan δφ off the old one (second order: it grows with the step
    squared); and a point at λ̂ ≠ λ is off the port, so the turn moves it by |λ̂ − λ|·sin δφ.
    """
    dz = np.abs(np.diff(cols["fulcrum_z"]))
    turn = cols["axis_turn"][1:]
    offset = np.abs(cols["lambda_est"] - cols["lambda_true"])[:-1]
    return dz * np.tan(turn) + offset * np.sin(turn) + FULCRUM_EPSILON


def lambda_convergence(columns: dict[str, Columns]) -> str | None:
    """What a run with a wrong initial λ̂ shows, in words; None when λ̂ started right."""
    first = next(iter(columns.values()))
    error0 = float(first["lambda_est"][0] - first["lambda_true"][0])
    if abs(error0) <= LAMBDA_CONVERGED:
        return None
    parts, worst = [], 0.0
    for name, cols in columns.items():
        start = converged_from(cols)
        before = slice(0, start if start is not None else len(cols["fulcrum_x"]))
        xy = np.column_stack([cols["fulcrum_x"][before], cols["fulcrum_y"][before]])
        if len(xy) > 1:
            worst = max(worst, float(np.max(np.linalg.norm(np.diff(xy, axis=0), axis=1))))
        parts.append(f"{name} after {start} steps" if start is not None else f"{name} never (judged on every step)")
    return (
        f"λ̂ started {error0 * 1e3:+.2f} mm off λ and converged (to {LAMBDA_CONVERGED * 1e6:g} µm): "
        + "; ".join(parts)
        + f". Until then the instrument's point at λ̂ moved sideways by up to {worst * 1e6:.1f} µm in a step"
        " ((λ̂ − λ)·turn, Fig. 3's error); the statements are judged from convergence on."
    )


def check_section4(columns: dict[str, Columns], gaze_distance: float | None = None) -> list[Check]:
    """One check per statement of Section 4, on the rows from λ̂'s convergence on."""
    D = gaze_distance if gaze_distance is not None else Geometry().gaze_distance
    checks = []
    after = {name: _after_convergence(cols) for name, cols in columns.items()}
    rms_err = {name: _rms(errors_from_columns(cols)) for name, cols in after.items()}
    travel = {name: float(_rms(np.linalg.norm(group(cols, "des")[:, :3], axis=1))) for name, cols in after.items()}

    # θ7 alone gives the commanded rotation exactly (the gaze point is on its axis). What remains is
    # the minimum-motion term's pull, a least-squares balance of H² e² against L² Δq², which leaves
    # (L/H)² of each step: 1e-6 rad for a 0.01 rad step at L = 0.01, so even summed over an open-loop
    # run (40 steps: 4e-5 rad) less than 1e-3 of the commanded rotation. The same pull lends a sliver
    # of the rotation to θ6, whose axis is 30° off the line of sight and so moves the gaze point:
    # measured 0.3 µm closed-loop, 6 µm summed open-loop; "exact" allows 10 µm, 1 % of a caption step.
    e = errors_from_columns(after["rotate-view"])
    des_rz = float(np.max(np.abs(after["rotate-view"]["des_rz"]), initial=0.0))
    pos, rot = float(np.max(np.abs(e[:, :3]), initial=0.0)), float(np.max(np.abs(e[:, 3:]), initial=0.0))
    checks.append(
        Check(
            "rotate-view is tracked exactly (θ7 alone does it)",
            len(e) > 1 and pos <= 1e-5 and rot <= 1e-3 * des_rz,
            f"max position error {pos * 1e3:.4f} mm, max rotation error {rot:.2e} rad of {des_rz:.2f} rad commanded",
        )
    )

    # "Effectively zero": no x, y motion beyond what Eq. 6 cannot remove (fulcrum_sideways_bound),
    # in every step; "z is free": the sliding is an order of magnitude larger than that.
    worst_ratio, xy, z = 0.0, 0.0, 0.0
    for cols in after.values():
        path = np.column_stack([cols["fulcrum_x"], cols["fulcrum_y"]]) - [cols["fulcrum_x"][0], cols["fulcrum_y"][0]]
        step = np.linalg.norm(np.diff(path, axis=0), axis=1)
        if len(step):
            worst_ratio = max(worst_ratio, float(np.max(step / fulcrum_sideways_bound(cols))))
        xy = max(xy, float(np.max(np.linalg.norm(path, axis=1))))
        z = max(z, float(np.max(np.abs(cols["fulcrum_z"] - cols["fulcrum_z"][0]))))
    checks.append(
        Check(
            "fulcrum x, y motion is effectively zero, z is free",
            worst_ratio <= 1.0 and z >= ORDER_OF_MAGNITUDE * xy,
            f"each step's x, y motion at most {worst_ratio:.3f} of slide·tan(turn) + |λ̂ − λ|·sin(turn) + ε_f;"
            f" max |fulcrum x, y| {xy * 1e6:.1f} µm vs max |fulcrum z| {z * 1e3:.2f} mm",
        )
    )

    # Per step, as the controller sees it (Eq. 1 weighs this step's error): the position is tracked to
    # an order of magnitude better than the x, y rotation that pays for it moves the view (an arc at
    # the gaze distance), and the rotational error is in x and y, not z.
    pos_step, rot_step = _step_errors(after["translate-gaze"], slice(0, 3), slice(3, 5), D)
    r = rms_err["translate-gaze"]
    checks.append(
        Check(
            "translate-gaze: close positional tracking at the expense of x, y rotation",
            pos_step * ORDER_OF_MAGNITUDE <= rot_step and min(r[3], r[4]) >= ORDER_OF_MAGNITUDE * r[5],
            f"per step: RMS position error {pos_step * 1e3:.4f} mm vs x, y rotation error {rot_step * 1e3:.3f} mm"
            f" at the gaze point; RMS rotation error x {r[3]:.4f}, y {r[4]:.4f}, z {r[5]:.5f} rad",
        )
    )

    # The same per step for z; "substantial": the x rotation dominates the others and moves the view
    # by at least a tenth of the zoom's travel.
    z_step, rx_step = _step_errors(after["zoom-gaze"], slice(2, 3), slice(3, 4), D)
    r = rms_err["zoom-gaze"]
    checks.append(
        Check(
            "zoom-gaze: good translation, substantial rotation error about x",
            z_step * ORDER_OF_MAGNITUDE <= rx_step
            and r[3] >= ORDER_OF_MAGNITUDE * max(r[4], r[5])
            and D * r[3] * ORDER_OF_MAGNITUDE >= travel["zoom-gaze"],
            f"per step: RMS z error {z_step * 1e3:.4f} mm vs x rotation error {rx_step * 1e3:.3f} mm at the gaze"
            f" point; RMS rotation error x {r[3]:.4f} ({D * r[3] / travel['zoom-gaze']:.0%} of the travel"
            f" at the gaze point), y {r[4]:.5f}, z {r[5]:.5f} rad",
        )
    )

    scores = gaze_equivalent_error(after, D)
    worst = max(scores, key=scores.get)
    checks.append(
        Check(
            "pivot-gaze tracks the poorest",
            worst == "pivot-gaze",
            ", ".join(f"{k} {v:.3f}" for k, v in sorted(scores.items(), key=lambda kv: -kv[1])),
        )
    )
    return checks


def _step_errors(cols: Columns, tracked: slice, paid: slice, D: float) -> tuple[float, float]:
    """RMS over steps of ‖(step − cmd)[tracked]‖ (m) and of D·‖(step − cmd)[paid]‖ (m, rotations as arcs)."""
    e = (group(cols, "step") - group(cols, "cmd"))[1:]
    if not len(e):
        return float("inf"), 0.0
    return float(_rms(np.linalg.norm(e[:, tracked], axis=1))), float(D * _rms(np.linalg.norm(e[:, paid], axis=1)))
