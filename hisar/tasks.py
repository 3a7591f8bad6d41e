"""The four view-adjustment tasks of Appendix I, term by term.

Every task has the same constraints: the fulcrum constraint on {f} (Eq. 6) and the joint limits of
{j}, plus two that a real scope holder needs and the paper leaves implicit: the insertion range of the
scope along {f}'s z, and the joint velocity limits of one control period. And the same joint-space objective
‖W_j Δq‖, w_j = [L ... L] (minimum motion). They differ in their task-frame objectives:

==============  =====  ==========================================================
translate-gaze  {g}    ‖W_g (Δᵍx − Δᵍx_d)‖, w_g = [H H H L L H]
zoom-gaze       {c}    ‖W_c (Δᶜx − Δᶜx_d)‖, w_c = [L L H L L H]
                {g}    ‖W_g (Δᵍx + Δᶜx_d)‖, w_g = [L L H L L H]
rotate-view     {g}    ‖W_g (Δᵍx − Δᵍx_d)‖, w_g = [L L L H H H]
pivot-gaze      {g}    ‖W_g (Δᵍx − Δᵍx_d)‖, w_g = [L L L H H H]
==============  =====  ==========================================================

Increments are per control cycle (m, rad), in the gaze frame, or for zoom in the camera frame: the
gaze frame's z is the camera's, reversed, so Δᵍx_d = −Δᶜx_d for zoom's weighted rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.control.constraints import (
    Bound,
    Constraint,
    FulcrumConstraint,
    InsertionLimits,
    JointLimits,
    SingularityDamper,
    VelocityLimits,
)
from hisar.control.objectives import (
    HorizonObjective,
    JointMotionObjective,
    JointSmoothnessObjective,
    Objective,
    TaskFrameObjective,
)

# Weights of Appendix I. They weigh errors in mm and rad (see PAPER_LENGTH_UNIT): an H-weighted DOF
# is tracked a hundred times more tightly than an L-weighted one. M weighs the horizon objective.
H = 1.0
M = 0.1
L = 0.01
# Weight of the joint-smoothness term that a fast teleoperation loop adds (see
# JointSmoothnessObjective); 0 leaves the tasks exactly as Appendix I has them.
TELEOP_SMOOTHING = 3.0


class Mode(str, Enum):
    TRANSLATE_GAZE = "translate-gaze"
    ZOOM_GAZE = "zoom-gaze"
    ROTATE_VIEW = "rotate-view"
    PIVOT_GAZE = "pivot-gaze"


# The DOF of the increment each mode takes (indices into (x, y, z, rx, ry, rz)), for GUIs and checks.
MODE_DOFS: dict[Mode, tuple[int, ...]] = {
    Mode.TRANSLATE_GAZE: (0, 1),
    Mode.ZOOM_GAZE: (2,),
    Mode.ROTATE_VIEW: (5,),
    Mode.PIVOT_GAZE: (3, 4),
}


@dataclass(frozen=True)
class ViewTask:
    """A set of objectives and constraints for one control cycle."""

    mode: Mode | None  # None for joint-space motions (going home, to a saved view)
    objectives: tuple[Objective, ...]
    constraints: tuple[Constraint | Bound, ...]


def _readonly(*values: float) -> NDArray[np.float64]:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


# The task-frame weights of the table above.
W_HHHLLH = _readonly(H, H, H, L, L, H)
W_LLHLLH = _readonly(L, L, H, L, L, H)
W_LLLHHH = _readonly(L, L, L, H, H, H)

# The terms every task shares. They are immutable and read only the context, so one instance of
# each serves every cycle.
MINIMUM_MOTION = JointMotionObjective(weights=_readonly(*[L] * 7))  # ‖W_j Δq‖, w_j = [L ... L]
HORIZON = HorizonObjective(weight=M)
TELEOP_SMOOTHNESS = JointSmoothnessObjective(weight=TELEOP_SMOOTHING)
COMMON_CONSTRAINTS: tuple[Constraint | Bound, ...] = (
    FulcrumConstraint(),
    InsertionLimits(),
    SingularityDamper(),
    JointLimits(),
    VelocityLimits(),
)


def _common(mode: Mode | None, objectives: list[Objective], horizon: bool, smoothing: float) -> ViewTask:
    objectives.append(MINIMUM_MOTION)
    if horizon:
        objectives.append(HORIZON)
    if smoothing > 0:
        objectives.append(TELEOP_SMOOTHNESS if smoothing == TELEOP_SMOOTHING else JointSmoothnessObjective(smoothing))
    return ViewTask(mode, tuple(objectives), COMMON_CONSTRAINTS)


def translate_gaze(delta_g_x_d: ArrayLike, *, horizon: bool = False, smoothing: float = 0.0) -> ViewTask:
    """Pan: move the gaze point in the image plane (w_g = [HHHLLH])."""
    g = TaskFrameObjective("g", W_HHHLLH, delta_g_x_d)
    return _common(Mode.TRANSLATE_GAZE, [g], horizon, smoothing)


def zoom_gaze(delta_c_x_d: ArrayLike, *, horizon: bool = False, smoothing: float = 0.0) -> ViewTask:
    """Zoom: move camera and gaze point together along the optical axis (w = [LLHLLH] on both)."""
    delta_c_x_d = np.asarray(delta_c_x_d, dtype=float)
    c = TaskFrameObjective("c", W_LLHLLH, delta_c_x_d)
    g = TaskFrameObjective("g", W_LLHLLH, -delta_c_x_d)
    return _common(Mode.ZOOM_GAZE, [c, g], horizon, smoothing)


def rotate_view(delta_g_x_d: ArrayLike, *, smoothing: float = 0.0) -> ViewTask:
    """Rotate the image about the optical axis (w_g = [LLLHHH]). No horizon term: it would fight."""
    g = TaskFrameObjective("g", W_LLLHHH, delta_g_x_d)
    return _common(Mode.ROTATE_VIEW, [g], False, smoothing)


def pivot_gaze(delta_g_x_d: ArrayLike, *, horizon: bool = False, smoothing: float = 0.0) -> ViewTask:
    """Pivot the camera about the gaze point (w_g = [LLLHHH])."""
    g = TaskFrameObjective("g", W_LLLHHH, delta_g_x_d)
    return _common(Mode.PIVOT_GAZE, [g], horizon, smoothing)


def build_task(mode: Mode | str, delta_x_d: ArrayLike, *, horizon: bool = False, smoothing: float = 0.0) -> ViewTask:
    """The task for ``mode`` with this cycle's increment (camera frame for zoom, gaze frame otherwise)."""
    mode = mode if isinstance(mode, Mode) else Mode(mode)
    if mode is Mode.TRANSLATE_GAZE:
        return translate_gaze(delta_x_d, horizon=horizon, smoothing=smoothing)
    if mode is Mode.ZOOM_GAZE:
        return zoom_gaze(delta_x_d, horizon=horizon, smoothing=smoothing)
    if mode is Mode.ROTATE_VIEW:
        return rotate_view(delta_x_d, smoothing=smoothing)
    return pivot_gaze(delta_x_d, horizon=horizon, smoothing=smoothing)


def joint_goal(delta_q_d: ArrayLike, *, smoothing: float = 0.0) -> ViewTask:
    """Move in joint space: the {j} objective with Δq_d toward a goal (Section 2: ʲJ = I, Δʲx_d = Δq_d).

    Used to go home or to a saved view; the fulcrum constraint still holds, so the passive wrist's
    entries of Δq_d are only what the port allows.
    """
    j = JointMotionObjective(weights=np.full(7, H), delta_q_d=np.asarray(delta_q_d, dtype=float))
    return _common(None, [j], False, smoothing)
