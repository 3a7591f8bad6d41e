"""The view tasks of Appendix I, term by term, built from the mode registry (hisar.modes).

Every task has the same constraints: the fulcrum constraint on {f} (Eq. 6) and the joint limits of
{j}, plus two that a real scope holder needs and the paper leaves implicit: the insertion range of the
scope along {f}'s z, and the joint velocity limits of one control period. And the same joint-space objective
‖W_j Δq‖, w_j = [L ... L] (minimum motion), and on the 8-axis arm the torso-axis clearance that uses its
redundancy (TorsoAxisClearance). They differ in their task-frame objectives, which each
mode's spec lists: ‖W_f (Δᶠx − Δᶠx_d)‖ per task frame f, with the weights of Appendix I, e.g.

==============  =====  ==========================================================
translate-gaze  {g}    ‖W_g (Δᵍx − Δᵍx_d)‖, w_g = [H H H L L H]
zoom-gaze       {c}    ‖W_c (Δᶜx − Δᶜx_d)‖, w_c = [L L H L L H]
                {g}    ‖W_g (Δᵍx + Δᶜx_d)‖, w_g = [L L H L L H]
rotate-view     {g}    ‖W_g (Δᵍx − Δᵍx_d)‖, w_g = [L L L H H H]
pivot-gaze      {g}    ‖W_g (Δᵍx − Δᵍx_d)‖, w_g = [L L L H H H]
==============  =====  ==========================================================

The weights are a :class:`hisar.weights.Weights` (the paper's by default, PAPER_WEIGHTS): each term
reads its letter's value from it, so that another choice of weights (Section 4) is one argument.

Increments are per control cycle (m, rad), in the mode's frame (the gaze frame, or for zoom the
camera frame); each objective asks for the increment carried rigidly into its own frame
(ModeSpec.in_frame), which for zoom's Δᶜx_d = [0, 0, dz, 0, 0, 0] is Appendix I's Δᵍx_d = −Δᶜx_d.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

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
    TorsoAxisClearance,
)
from hisar.geometry import Geometry
from hisar.modes import Mode, mode_spec, twist_map
from hisar.weights import PAPER_H, PAPER_L, PAPER_M, PAPER_WEIGHTS, Weights
from hisar.weights import TELEOP_SMOOTHING as TELEOP_SMOOTHING  # (where the tasks' weights are read)

# The paper's weights of Appendix I (hisar.weights). They weigh errors in mm and rad (see
# PAPER_LENGTH_UNIT): an H-weighted DOF is tracked a hundred times more tightly than an L-weighted
# one. M weighs the horizon objective. TELEOP_SMOOTHING weighs the joint-smoothness term that a fast
# teleoperation loop adds (see JointSmoothnessObjective); 0 leaves the tasks exactly as Appendix I has them.
H, M, L = PAPER_H, PAPER_M, PAPER_L
WEIGHTS = {"H": H, "M": M, "L": L}
# The default geometry's gaze distance (m): how far the gaze frame is carried from the camera's.
GAZE_DISTANCE = Geometry.gaze_distance


@dataclass(frozen=True)
class ViewTask:
    """A set of objectives and constraints for one control cycle."""

    mode: Mode | None  # None for joint-space motions (going home, to a saved view)
    objectives: tuple[Objective, ...]
    constraints: tuple[Constraint | Bound, ...]

    @functools.cached_property
    def terms(self) -> tuple[Objective | Constraint | Bound, ...]:
        """The objectives, then the constraints: the order the tableau lays their rows out in."""
        return (*self.objectives, *self.constraints)


def _readonly(*values: float) -> NDArray[np.float64]:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


# A few choices of weights are in use at a time (the paper's, the GUI's latest); each keeps its arrays
# and terms, made once, so that a cycle allocates nothing for them.
_CHOICES_KEPT = 32


@functools.lru_cache(maxsize=4 * _CHOICES_KEPT)
def task_weights(letters: str, weights: Weights = PAPER_WEIGHTS) -> NDArray[np.float64]:
    """A mode spec's weight letters (e.g. "HHHLLH") as the diagonal of W_f; one read-only array each."""
    return _readonly(*(weights.letter(letter) for letter in letters))


@dataclass(frozen=True)
class _CommonTerms:
    """The objectives every task shares, for one choice of weights. Immutable, they read only the
    context, so one instance of each serves every cycle."""

    minimum_motion: JointMotionObjective  # ‖W_j Δq‖, w_j = [L ... L], for either arm
    torso_axis_clearance: TorsoAxisClearance  # the 8-axis arm's use of its redundancy (silent on the 7-axis arm)
    horizon: HorizonObjective
    smoothness: JointSmoothnessObjective


@functools.lru_cache(maxsize=_CHOICES_KEPT)
def _common_terms(weights: Weights) -> _CommonTerms:
    return _CommonTerms(
        JointMotionObjective(weights=weights.L),
        TorsoAxisClearance(weight=np.sqrt(weights.M * weights.H)),
        HorizonObjective(weight=weights.M),
        JointSmoothnessObjective(weight=weights.smooth),
    )


_PAPER = _common_terms(PAPER_WEIGHTS)
MINIMUM_MOTION = _PAPER.minimum_motion
TORSO_AXIS_CLEARANCE = _PAPER.torso_axis_clearance
HORIZON = _PAPER.horizon
TELEOP_SMOOTHNESS = _PAPER.smoothness
COMMON_CONSTRAINTS: tuple[Constraint | Bound, ...] = (
    FulcrumConstraint(),
    InsertionLimits(),
    SingularityDamper(),
    JointLimits(),
    VelocityLimits(),
)


def _common(
    mode: Mode | None, objectives: list[Objective], horizon: bool, smoothing: float, weights: Weights
) -> ViewTask:
    common = _common_terms(weights)
    objectives.append(common.torso_axis_clearance)
    objectives.append(common.minimum_motion)
    if horizon:
        objectives.append(common.horizon)
    if smoothing > 0:
        objectives.append(common.smoothness if smoothing == weights.smooth else JointSmoothnessObjective(smoothing))
    return ViewTask(mode, tuple(objectives), COMMON_CONSTRAINTS)


def build_task(
    mode: Mode | str,
    delta_x_d: ArrayLike,
    *,
    horizon: bool = False,
    smoothing: float = 0.0,
    gaze_distance: float = GAZE_DISTANCE,
    weights: Weights = PAPER_WEIGHTS,
) -> ViewTask:
    """The task for ``mode`` with this cycle's increment, in the mode's frame (ModeSpec.frame).

    One objective per task frame of the mode's spec, each asking for the increment carried into its
    frame; the horizon term only if asked for and the mode allows it (not rotate-view: it would fight).
    ``smoothing`` is the joint-smoothness weight (0: none, as Appendix I; a teleoperator passes
    ``weights.smooth``); every other weight is read from ``weights``.
    """
    spec = mode_spec(mode)
    delta_x_d = np.asarray(delta_x_d, dtype=float)
    objectives: list[Objective] = [
        TaskFrameObjective(frame, task_weights(letters, weights), spec.in_frame(delta_x_d, frame, gaze_distance))
        for frame, letters in spec.objectives.items()
    ]
    return _common(spec.mode, objectives, horizon and spec.horizon, smoothing, weights)


def joint_goal(delta_q_d: ArrayLike, *, smoothing: float = 0.0, weights: Weights = PAPER_WEIGHTS) -> ViewTask:
    """Move in joint space: the {j} objective with Δq_d toward a goal (Section 2: ʲJ = I, Δʲx_d = Δq_d).

    Used to go home or to a saved view; the fulcrum constraint still holds, so the passive wrist's
    entries of Δq_d are only what the port allows.
    """
    delta_q_d = np.asarray(delta_q_d, dtype=float)
    j = JointMotionObjective(weights=np.full(len(delta_q_d), weights.H), delta_q_d=delta_q_d)
    return _common(None, [j], False, smoothing, weights)


class LiveTask:
    """One mode's task with its terms made once; :meth:`at` writes this cycle's increment into them.

    The task :meth:`at` returns is the same object every cycle, its objectives' Δx_d rewritten in
    place: good for the cycle it was asked for (the controller reads it then). A teleoperator keeps
    one per mode and settings (building the terms anew cost a fifth of a cycle); whoever keeps a task
    beyond its cycle builds it with :func:`build_task`, which it equals term by term.
    """

    def __init__(
        self,
        mode: Mode | str,
        *,
        horizon: bool = False,
        smoothing: float = 0.0,
        gaze_distance: float = GAZE_DISTANCE,
        weights: Weights = PAPER_WEIGHTS,
    ) -> None:
        spec = mode_spec(mode)
        self._targets: list[tuple[NDArray[np.float64], NDArray[np.float64] | None]] = []
        objectives: list[Objective] = []
        for frame, letters in spec.objectives.items():
            target = np.zeros(6)
            objectives.append(TaskFrameObjective.live(frame, task_weights(letters, weights), target))
            # ModeSpec.in_frame: the command itself in the mode's own frame, else carried rigidly.
            self._targets.append((target, None if frame == spec.frame else twist_map(spec.frame, frame, gaze_distance)))
        self.task = _common(spec.mode, objectives, horizon and spec.horizon, smoothing, weights)

    def at(self, increment: NDArray[np.float64]) -> ViewTask:
        """The task for this cycle's increment (m, rad, in the mode's frame)."""
        for target, twist in self._targets:
            if twist is None:
                target[:] = increment
            else:
                np.matmul(twist, increment, out=target)
        return self.task
