"""On-line fulcrum tracking (Section 3.2, Fig. 3, Eqs. 7-8).

The fulcrum lies on the instrument axis, so one scalar λ (the distance from {r} down the axis,
Eq. 7) locates it. Each time the wrist has moved at least 5 mm orthogonally to the instrument axis
since the last estimate, the previous and the current axes are intersected (the midpoint of their
shortest connecting segment, footnote 1) and λ = ‖p − r_a‖ (Eq. 8). In between, λ̂ follows the
instrument's own sliding through the port: the axial (z) motion of the instrument's point at the
estimated fulcrum, which is what zooming changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hisar.robot import Kinematics
from hisar.transforms import off_axis_distance

REESTIMATE_DISTANCE = 5e-3  # m, wrist motion orthogonal to the axis before re-estimating
PARALLEL_SINE = 1e-3  # below this sine of the angle between the axes the intersection is ill-posed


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


@dataclass(frozen=True)
class EstimatorUpdate:
    lambda_hat: float
    reestimated: bool  # the lines were intersected this cycle
    degenerate: bool  # they were due to be, but were too close to parallel


class FulcrumEstimator:
    """Tracks λ̂; call :meth:`update` once per cycle with that cycle's kinematics."""

    def __init__(self, initial_lambda: float, kinematics: Kinematics) -> None:
        if not np.isfinite(initial_lambda) or initial_lambda < 0:
            raise ValueError(f"λ must be finite and ≥ 0 (Eq. 7), got {initial_lambda}")
        self.lambda_hat = float(initial_lambda)
        self.reestimations = 0
        self.degenerate_count = 0
        self._reference_axis = self._axis(kinematics)
        self._reference_wrist = kinematics.poses["wrist"][:3, 3].copy()
        self._last_pose = kinematics.poses["r"].copy()

    @staticmethod
    def _axis(kinematics: Kinematics) -> Axis:
        return Axis(kinematics.axis_point.copy(), kinematics.axis_direction.copy())

    def fulcrum_point(self, kinematics: Kinematics) -> NDArray[np.float64]:
        """The estimated fulcrum in {b}: the origin of ᵇT_f = ᵇT_r T(z, −λ̂)."""
        return kinematics.axis_point - self.lambda_hat * kinematics.axis_direction

    def update(self, kinematics: Kinematics) -> EstimatorUpdate:
        pose = kinematics.poses["r"]
        # Scalar math on 3-vectors: the origin p and the z axis u of {r}, last cycle's and this one's.
        lam = self.lambda_hat
        (_, _, ux, px), (_, _, uy, py), (_, _, uz, pz) = self._last_pose[:3].tolist()
        (_, _, nx, qx), (_, _, ny, qy), (_, _, nz, qz) = pose[:3].tolist()
        # Sliding: the instrument's point that was at the fulcrum, moved along the old fulcrum z axis.
        slide = ((qx - lam * nx) - (px - lam * ux)) * ux
        slide += ((qy - lam * ny) - (py - lam * uy)) * uy
        slide += ((qz - lam * nz) - (pz - lam * uz)) * uz
        self.lambda_hat = max(0.0, lam + slide)
        self._last_pose = pose.copy()

        # The wrist's motion since the reference, orthogonal to the current axis n.
        moved = (kinematics.poses["wrist"][:3, 3] - self._reference_wrist).tolist()
        if off_axis_distance(moved, (nx, ny, nz)) < REESTIMATE_DISTANCE:
            return EstimatorUpdate(self.lambda_hat, False, False)
        axis = self._axis(kinematics)
        hit = closest_point_between(self._reference_axis, axis)
        if hit is None:
            # Keep the last λ̂ and the old reference: a later, better-conditioned pair will come.
            self.degenerate_count += 1
            return EstimatorUpdate(self.lambda_hat, False, True)
        p, _ = hit
        self.lambda_hat = float(np.linalg.norm(p - axis.point))  # Eq. (8)
        self.reestimations += 1
        self._reference_axis = axis
        self._reference_wrist = kinematics.poses["wrist"][:3, 3].copy()
        return EstimatorUpdate(self.lambda_hat, True, False)
