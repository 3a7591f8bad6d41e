"""What every term may read in one control cycle."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hisar.geometry import Geometry
from hisar.robot import Kinematics

# The paper works in mm and rad, and its H/M/L weights only mean what they meant in those units
# (DESIGN.md). State stays in SI; position rows of the QP are divided by this length, so a 1 mm error
# weighs as much as a 1 rad error, as in the paper.
PAPER_LENGTH_UNIT = 1e-3  # m


_SCALES: dict[float, NDArray[np.float64]] = {}


def _task_scale(length_scale: float) -> NDArray[np.float64]:
    """[1/ℓ, 1/ℓ, 1/ℓ, 1, 1, 1], read-only; made once per length scale (every cycle uses the same one)."""
    scale = _SCALES.get(length_scale)
    if scale is None:
        s = 1.0 / length_scale
        scale = np.array([s, s, s, 1.0, 1.0, 1.0])
        scale.setflags(write=False)
        if len(_SCALES) < 16:
            _SCALES[length_scale] = scale
    return scale


@dataclass(frozen=True)
class ControlContext:
    kinematics: Kinematics
    lambda_hat: float  # m, the estimated fulcrum parameter of Eq. (7)
    dt: float  # s, the control period
    geometry: Geometry
    length_scale: float = PAPER_LENGTH_UNIT  # m
    previous_dq: NDArray[np.float64] = None  # type: ignore[assignment]  # rad, last cycle's motion; None: at rest

    # Read by several terms each cycle (ᶠJ by Eq. 6 and the insertion range), so computed once, in
    # __post_init__, and read-only: the terms share them.
    fulcrum_jacobian: NDArray[np.float64] = field(init=False, repr=False)  # ᶠJ at λ̂
    scale: NDArray[np.float64] = field(init=False, repr=False)  # see task_scale

    def __post_init__(self) -> None:
        if self.previous_dq is None:  # one zero per joint of the arm (7, or 8 on the redundant arm)
            object.__setattr__(self, "previous_dq", np.zeros(len(self.kinematics.q)))
        J = self.kinematics.fulcrum_jacobian(self.lambda_hat)
        J.setflags(write=False)
        object.__setattr__(self, "fulcrum_jacobian", J)
        object.__setattr__(self, "scale", _task_scale(self.length_scale))

    @property
    def q(self) -> NDArray[np.float64]:
        return self.kinematics.q

    def task_scale(self) -> NDArray[np.float64]:
        """Row scaling S of a 6-vector: positions in units of ``length_scale``, rotations in rad (read-only)."""
        return self.scale

    def jacobian(self, frame: str) -> NDArray[np.float64]:
        """ᶠJ(q) for f in {r, c, g, f}; {f} uses the current λ̂. Shared by the terms: do not modify."""
        if frame == "f":
            return self.fulcrum_jacobian
        return self.kinematics.jacobians[frame]
