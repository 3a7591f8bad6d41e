"""What every term may read in one control cycle."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from hisar.geometry import Geometry
from hisar.robot import Kinematics

# The paper works in mm and rad, and its H/M/L weights only mean what they meant in those units
# (DESIGN.md). State stays in SI; position rows of the QP are divided by this length, so a 1 mm error
# weighs as much as a 1 rad error, as in the paper.
PAPER_LENGTH_UNIT = 1e-3  # m


@dataclass(frozen=True)
class ControlContext:
    kinematics: Kinematics
    lambda_hat: float  # m, the estimated fulcrum parameter of Eq. (7)
    dt: float  # s, the control period
    geometry: Geometry
    length_scale: float = PAPER_LENGTH_UNIT  # m
    previous_dq: NDArray[np.float64] = field(default_factory=lambda: np.zeros(7))  # rad, last cycle's motion

    @property
    def q(self) -> NDArray[np.float64]:
        return self.kinematics.q

    @cached_property
    def _task_scale(self) -> NDArray[np.float64]:
        s = 1.0 / self.length_scale
        scale = np.array([s, s, s, 1.0, 1.0, 1.0])
        scale.setflags(write=False)
        return scale

    def task_scale(self) -> NDArray[np.float64]:
        """Row scaling S of a 6-vector: positions in units of ``length_scale``, rotations in rad (read-only)."""
        return self._task_scale

    @cached_property
    def _fulcrum_jacobian(self) -> NDArray[np.float64]:
        # Several terms read ᶠJ (Eq. 6 and the insertion range): computed once per cycle, read-only.
        J = self.kinematics.fulcrum_jacobian(self.lambda_hat)
        J.setflags(write=False)
        return J

    def jacobian(self, frame: str) -> NDArray[np.float64]:
        """ᶠJ(q) for f in {r, c, g, f}; {f} uses the current λ̂. Shared by the terms: do not modify."""
        if frame == "f":
            return self._fulcrum_jacobian
        return self.kinematics.jacobians[frame]
