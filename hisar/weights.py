"""The objective weights as plain data: Appendix I's H, M, L and the teleoperation's joint smoothness.

Section 2: the diagonal W_f "gives the relative importance (weight) of minimizing displacement errors
in the individual degrees of freedom"; Appendix I writes them as the letters H, M and L, and Section 4
adds that "other choices of weights could be used to force errors in certain DOF to become smaller at
the expense of errors in other DOF". :class:`Weights` is one such choice. It is immutable, so a
:class:`hisar.commands.SetWeights` carrying it can be queued, recorded in a session and replayed.

The weights weigh errors in mm and rad (``PAPER_LENGTH_UNIT``). Only their ratios shape the answer of
Eq. (4); the bounds keep those ratios within what the solver resolves to the 1e-7 m of Eq. (6):
within [WEIGHT_MIN, WEIGHT_MAX] every corner of the range was measured to solve (tests/test_weights.py).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.modes import ModeSpec, twist_map

# The paper's weights (Appendix I gives no numbers; these are the project's, see hisar.tasks): an
# H-weighted DOF is tracked a hundred times more tightly than an L-weighted one. M weighs the horizon.
PAPER_H = 1.0
PAPER_M = 0.1
PAPER_L = 0.01
# The joint-smoothness term a fast teleoperation loop adds (JointSmoothnessObjective); Fig. 4 has none.
TELEOP_SMOOTHING = 3.0

WEIGHT_MIN = 1e-4  # H, M and L: positive, at most six orders of magnitude apart
WEIGHT_MAX = 1e2
SMOOTH_MAX = 1e2  # the smoothness weight may be 0 (Appendix I's tasks exactly), never negative
LETTERS = ("H", "M", "L")  # Appendix I's high, medium and low


@dataclass(frozen=True)
class Weights:
    """H, M, L (Appendix I) and the joint-smoothness weight, validated on construction (ValueError)."""

    H: float = PAPER_H
    M: float = PAPER_M
    L: float = PAPER_L
    smooth: float = TELEOP_SMOOTHING

    def __post_init__(self) -> None:
        problems = []
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                problems.append(f"{f.name} = {value!r} is not a finite number")
                continue
            object.__setattr__(self, f.name, float(value))
            low, high = (0.0, SMOOTH_MAX) if f.name == "smooth" else (WEIGHT_MIN, WEIGHT_MAX)
            if not low <= value <= high:
                problems.append(f"{f.name} = {value:g} is outside {low:g}–{high:g}")
        if problems:
            raise ValueError("weights refused: " + "; ".join(problems))

    def letter(self, letter: str) -> float:
        """The value of one of Appendix I's letters, "H", "M" or "L"."""
        if letter not in LETTERS:
            raise KeyError(f"no weight letter {letter!r} (one of {', '.join(LETTERS)})")
        return float(getattr(self, letter))

    def to_json(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: Any) -> Weights:
        if not isinstance(data, dict) or set(data) != {f.name for f in fields(cls)}:
            raise ValueError(f"weights must be an object with H, M, L and smooth, got {data!r}")
        return cls(**data)

    def describe(self) -> str:
        """For people: 'H 1 · M 0.1 · L 0.01 · smoothness 3', and whether they are the paper's."""
        text = f"H {self.H:g} · M {self.M:g} · L {self.L:g} · smoothness {self.smooth:g}"
        return text + (" (the paper's)" if self == PAPER_WEIGHTS else "")


PAPER_WEIGHTS = Weights()


def rows_by_letter(letters: str, error: ArrayLike, gaze_distance: float) -> dict[str, float]:
    """‖error‖ over the rows of each weight letter of an objective (e.g. "HHHLLH"), in metres.

    Rotations count as the arc they sweep at the gaze distance (what the image shows), so that an
    H row in mm and an L row in rad are on one scale. Letters the objective does not use give 0.
    (Plain floats: the control loop calls it every cycle.)
    """
    sums = dict.fromkeys(LETTERS, 0.0)
    for row, (value, letter) in enumerate(zip(np.asarray(error, dtype=float).tolist(), letters, strict=True)):
        arc = value if row < 3 else value * gaze_distance
        sums[letter] += arc * arc
    return {letter: math.sqrt(total) for letter, total in sums.items()}


def task_row_errors(spec: ModeSpec, error_g: ArrayLike, gaze_distance: float) -> dict[str, float]:
    """A gaze-frame error's share in the H, M and L rows of a mode's task-frame objective, in metres.

    The objective in the mode's own frame (ModeSpec.frame: {c} for zoom-gaze), or the first one if
    that frame has none; rotations as arcs at the gaze distance (:func:`rows_by_letter`). Raising L
    (Section 4) should shrink the L rows' share at the expense of the H rows'.
    """
    frame = spec.frame if spec.frame in spec.objectives else next(iter(spec.objectives))
    error = spec.in_frame(spec.from_gaze(error_g, gaze_distance), frame, gaze_distance)
    return rows_by_letter(spec.objectives[frame], error, gaze_distance)


def task_row_errors_over(spec: ModeSpec, errors_g: ArrayLike, gaze_distance: float) -> NDArray[np.float64]:
    """:func:`task_row_errors` of many gaze-frame errors at once (N x 6) as an N x 3 array of the H, M
    and L rows' shares (m): the plots compute it over their window at the rate they are drawn."""
    errors_g = np.atleast_2d(np.asarray(errors_g, dtype=float))
    frame = spec.frame if spec.frame in spec.objectives else next(iter(spec.objectives))
    # from_gaze, then in_frame: both linear (identity where the frames agree).
    to_mode = np.eye(6) if spec.frame == "g" else twist_map("g", spec.frame, gaze_distance)
    to_objective = np.eye(6) if frame == spec.frame else twist_map(spec.frame, frame, gaze_distance)
    arcs = errors_g @ (to_objective @ to_mode).T
    arcs[:, 3:] *= gaze_distance  # rotations as the arc they sweep at the gaze distance
    letters = np.array(list(spec.objectives[frame]))
    return np.stack([np.sqrt((arcs[:, letters == letter] ** 2).sum(axis=1)) for letter in LETTERS], axis=1)
