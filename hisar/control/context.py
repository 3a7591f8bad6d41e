"""What every term may read in one control cycle."""

from __future__ import annotations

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


class ControlContext:
    """What every term may read in one cycle: the kinematics, λ̂, the period, the geometry.

    Read-only by convention: the terms of a cycle share it, and so do the arrays it holds. A plain
    class with slots, made once per cycle (a frozen dataclass's ``__init__`` costs several times more).
    """

    __slots__ = (
        "dt",
        "fulcrum_jacobian",
        "geometry",
        "kinematics",
        "lambda_hat",
        "length_scale",
        "previous_dq",
        "scale",
    )

    def __init__(
        self,
        kinematics: Kinematics,
        lambda_hat: float,
        dt: float,
        geometry: Geometry,
        length_scale: float = PAPER_LENGTH_UNIT,
        previous_dq: NDArray[np.float64] | None = None,
    ) -> None:
        self.kinematics = kinematics
        self.lambda_hat = lambda_hat  # m, the estimated fulcrum parameter of Eq. (7)
        self.dt = dt  # s, the control period
        self.geometry = geometry
        self.length_scale = length_scale  # m
        # rad, last cycle's motion; at rest one zero per joint of the arm (7, or 8 on the redundant arm)
        self.previous_dq = np.zeros(len(kinematics.q)) if previous_dq is None else previous_dq
        # ᶠJ at λ̂, read by several terms each cycle (Eq. 6, the insertion range): made once, read-only.
        self.fulcrum_jacobian = kinematics.fulcrum_jacobian(lambda_hat)
        self.scale = _task_scale(length_scale)  # see task_scale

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
