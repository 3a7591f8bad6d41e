"""Instrument axes, what every fulcrum estimator is made of, and what an estimator reports.

An axis is where the instrument lies (the origin of {r} and its z); the fulcrum is on it (Eq. 7).
The estimators of :mod:`hisar.estimator` and :mod:`hisar.wall_estimator` meet axes (footnote 1),
keep recent ones for drawing, and report through :class:`EstimatorUpdate`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hisar.robot import Kinematics

PARALLEL_SINE = 1e-3  # below this sine of the angle between the axes the intersection is ill-posed
# An axis is taken as a new sample after the wrist has moved this far orthogonally to the axis since
# the last one (so that rest and pure zooming, which add no angle, add no weight, and no drawn axis).
SAMPLE_DISTANCE = 1e-3  # m
AXES_DRAWN = 12  # recent axes kept for drawing


@dataclass(frozen=True)
class Axis:
    """An instrument axis: a point on it (the origin of {r}) and its unit direction."""

    point: NDArray[np.float64]
    direction: NDArray[np.float64]


def closest_point_between(a: Axis, b: Axis) -> tuple[NDArray[np.float64], float] | None:
    """Midpoint of the shortest segment between two lines, and the sine of their angle.

    None when the lines are too close to parallel for the midpoint to mean anything.
    """
    w = a.point - b.point
    d1, d2 = a.direction, b.direction
    c = float(d1 @ d2)
    sine2 = 1.0 - c * c
    if sine2 < PARALLEL_SINE**2:
        return None
    # Minimise |a.point + s d1 - b.point - t d2| (least squares in s, t).
    s = (c * (d2 @ w) - (d1 @ w)) / sine2
    t = ((d2 @ w) - c * (d1 @ w)) / sine2
    return 0.5 * ((a.point + s * d1) + (b.point + t * d2)), float(np.sqrt(sine2))


class EstimatorUpdate(NamedTuple):
    lambda_hat: float
    reestimated: bool  # the lines were intersected this cycle
    degenerate: bool  # they were due to be, but were too close to parallel
    point: NDArray[np.float64] | None = None  # the estimated fulcrum in {b}, T(z, −λ̂) from {r}
    axes: tuple[Axis, ...] = ()  # the recent axes the estimate is made of (for drawing)
    name: str = ""  # the estimator's (ESTIMATORS)


class Estimator(Protocol):
    """A fulcrum estimator: :meth:`update` once per cycle, after the plant's step."""

    name: str
    lambda_hat: float

    def update(self, kinematics: Kinematics) -> EstimatorUpdate: ...

    def fulcrum_point(self, kinematics: Kinematics) -> NDArray[np.float64]: ...
