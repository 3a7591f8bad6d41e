"""On-line fulcrum tracking (Section 3.2, Fig. 3, Eqs. 7-8), and a least-squares alternative.

The fulcrum lies on the instrument axis, so one scalar λ (the distance from {r} down the axis,
Eq. 7) locates it. Each time the wrist has moved at least 5 mm orthogonally to the instrument axis
since the last estimate, the previous and the current axes are intersected (the midpoint of their
shortest connecting segment, footnote 1) and λ = ‖p − r_a‖ (Eq. 8). In between, λ̂ follows the
instrument's own sliding through the port: the axial (z) motion of the instrument's point at the
estimated fulcrum, which is what zooming changes.

:class:`LeastSquaresEstimator` is what Section 5's noisy, moving fulcrum asks for: the point nearest,
in the least-squares sense, to all recent axes, old ones forgotten geometrically, updated only when
the axes span enough angle for that point to be well defined.

:class:`WallModelEstimator` (:mod:`hisar.wall_estimator`) does not take the fulcrum for a point:
Section 5's abdominal wall is a thick, soft layer, which the instrument drags sideways and into which
its pivot sinks. It fits a model of that motion (its play and its depth are not given: a bank of
hypotheses is weighed by how well each makes the measured axes meet). All three have the same
interface (:class:`Estimator`, :mod:`hisar.axes`) and are chosen by name (:data:`ESTIMATORS`, :func:`make_estimator`).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from hisar.axes import AXES_DRAWN, SAMPLE_DISTANCE, Axis, Estimator, EstimatorUpdate, closest_point_between
from hisar.jit import kernel
from hisar.robot import Kinematics
from hisar.transforms import off_axis_distance
from hisar.wall_estimator import WallModelEstimator

__all__ = [
    "ESTIMATORS",
    "REESTIMATE_DISTANCE",
    "Axis",
    "Estimator",
    "EstimatorUpdate",
    "FulcrumEstimator",
    "LeastSquaresEstimator",
    "WallModelEstimator",
    "closest_point_between",
    "make_estimator",
]

REESTIMATE_DISTANCE = 5e-3  # m, wrist motion orthogonal to the axis before re-estimating


@kernel
def slide(last_pose: NDArray[np.float64], pose: NDArray[np.float64], lam: float) -> float:
    """The instrument's point that was at T(z, −λ) from the last {r}, moved along the last z axis (m).

    With a fixed fulcrum this is how far the instrument slid through it, the change of λ between cycles.
    """
    # The origin p and the z axis u of {r}, last cycle's and this one's.
    moved = 0.0
    for i in range(3):
        moved += ((pose[i, 3] - lam * pose[i, 2]) - (last_pose[i, 3] - lam * last_pose[i, 2])) * last_pose[i, 2]
    return moved


@kernel
def _off_axis_motion(wrist: NDArray[np.float64], reference: NDArray[np.float64], pose: NDArray[np.float64]) -> float:
    """The wrist's motion since the reference, orthogonal to the instrument axis (z of {r}), m."""
    vx, vy, vz = wrist[0, 3] - reference[0], wrist[1, 3] - reference[1], wrist[2, 3] - reference[2]
    ux, uy, uz = pose[0, 2], pose[1, 2], pose[2, 2]
    along = vx * ux + vy * uy + vz * uz
    x, y, z = vx - along * ux, vy - along * uy, vz - along * uz
    return math.sqrt(x * x + y * y + z * z)  # (numba's hypot takes two)


@kernel
def _point_on_axis(pose: NDArray[np.float64], lam: float, out: NDArray[np.float64]) -> None:
    """The origin of ᵇT_r T(z, −λ): λ down the instrument axis from {r} (Eq. 7)."""
    for i in range(3):
        out[i] = pose[i, 3] - lam * pose[i, 2]


class FulcrumEstimator:
    """Fig. 3's two-line method; call :meth:`update` once per cycle with that cycle's kinematics."""

    name = "two-line"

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
        point = np.empty(3)
        _point_on_axis(kinematics.poses["r"], self.lambda_hat, point)
        return point

    def update(self, kinematics: Kinematics) -> EstimatorUpdate:
        pose = kinematics.poses["r"]  # (a cycle's poses are never written: kept as they are)
        # Sliding: the instrument's point that was at the fulcrum, moved along the old fulcrum z axis.
        self.lambda_hat = max(0.0, self.lambda_hat + slide(self._last_pose, pose, self.lambda_hat))
        self._last_pose = pose

        # The wrist's motion since the reference, orthogonal to the current axis n.
        if _off_axis_motion(kinematics.poses["wrist"], self._reference_wrist, pose) < REESTIMATE_DISTANCE:
            return self._report(kinematics, False, False)
        axis = self._axis(kinematics)
        hit = closest_point_between(self._reference_axis, axis)
        if hit is None:
            # Keep the last λ̂ and the old reference: a later, better-conditioned pair will come.
            self.degenerate_count += 1
            return self._report(kinematics, False, True)
        p, _ = hit
        self.lambda_hat = float(np.linalg.norm(p - axis.point))  # Eq. (8)
        self.reestimations += 1
        self._reference_axis = axis
        self._reference_wrist = kinematics.poses["wrist"][:3, 3].copy()
        return self._report(kinematics, True, False)

    def _report(self, kinematics: Kinematics, reestimated: bool, degenerate: bool) -> EstimatorUpdate:
        point = self.fulcrum_point(kinematics)
        return EstimatorUpdate(self.lambda_hat, reestimated, degenerate, point, (self._reference_axis,), self.name)


# The least-squares estimator's constants. A sample is an axis taken after the wrist has moved
# SAMPLE_DISTANCE orthogonally to the axis since the last one (so that rest and pure zooming, which
# add no angle, add no weight); each new sample multiplies the old ones' weights by FORGETTING.
FORGETTING = 0.98  # per sample: the estimate remembers about 1 / (1 − 0.98) = 50 samples, ~50 mm of wrist motion
# The quality gate: with weights w_i summing to W, λ_min(Σ w_i (I − d_i d_iᵀ)) / W is the weighted
# mean of sin² of the axes' angles from their mean direction, in the direction where they spread
# least. Below sin²(0.5°) the point is ill-posed: 0.1 mm of noise on an axis moves it ~11 mm along it.
# Measured (hisar-estimators, 0.005° noise, RMS of λ̂ − λ, ideal / compliant port, all shipped scripts):
# gate 1° / forgetting 0.98: 0.12 / 4.9 mm; 0.5° / 0.95: 0.23 / 1.9 mm; 0.5° / 0.98: 0.15 / 1.9 mm;
# 0.5° / 0.99: 0.13 / 2.7 mm. Under the compliant wall the pivot moves with every push, and an estimate
# that waits for 1° of spread has none for most of figure4's short gizmo strokes. A gate of 0.3° lets
# the noise through: the controller's wrong fulcrum then drags the wall further (20-60 mm RMS).
# Compliant port, 0.98 / 0.5°, RESIDUAL 0.15 / 0.3 / 0.6 / 1 mm and SAMPLE_DISTANCE 0.5 / 1 / 2 mm:
# 1.5-13 mm, chaotically; the best, 0.3 mm / 0.5 mm (1.53 mm), is no better with other noise seeds
# (2.30, 1.91 mm; these settings 1.90, 3.08 mm). The axes alone cannot follow the compliant wall:
# its pivot sinks and slides, and both move the axis sideways alike (WallModelEstimator models it).
GATE_SINE2 = float(np.sin(np.radians(0.5)) ** 2)
# Axes that miss their least-squares point by more than this (RMS) do not share a fulcrum: it moved.
# Encoder noise puts an axis about 0.1 mm off at the port (0.005° at a 0.5 m lever), so this is 3σ.
RESIDUAL = 0.3e-3  # m


class LeastSquaresEstimator:
    """The point nearest to all recent instrument axes, with a forgetting factor and a quality gate.

    p minimises Σ w_i ‖(I − d_i d_iᵀ)(p − a_i)‖², the squared distances to the axes (a_i, d_i), so
    p = A⁻¹ b with A = Σ w_i (I − d_i d_iᵀ) and b = Σ w_i (I − d_i d_iᵀ) a_i. Once the gate has passed,
    λ̂ = (r − p)·z of {r} (Eq. 7: the fulcrum is T(z, −λ) from {r}), which follows sliding by itself;
    before that, λ̂ follows sliding from its initial value as in Fig. 3.
    """

    name = "least-squares"

    def __init__(
        self,
        initial_lambda: float,
        kinematics: Kinematics,
        forgetting: float = FORGETTING,
        gate_sine2: float = GATE_SINE2,
        sample_distance: float = SAMPLE_DISTANCE,
        residual: float = RESIDUAL,
    ) -> None:
        if not np.isfinite(initial_lambda) or initial_lambda < 0:
            raise ValueError(f"λ must be finite and ≥ 0 (Eq. 7), got {initial_lambda}")
        if not 0 < forgetting <= 1:
            raise ValueError(f"the forgetting factor must be in (0, 1], got {forgetting}")
        self.lambda_hat = float(initial_lambda)
        self.forgetting, self.gate_sine2, self.sample_distance = float(forgetting), float(gate_sine2), sample_distance
        self.reestimations = 0  # samples after which the gate passed
        self.degenerate_count = 0  # samples after which it did not
        self.residual = residual
        self.restarts = 0  # times the axes stopped meeting in one point and the sums restarted
        self._A = np.zeros((3, 3))
        self._b = np.zeros(3)
        self._c = 0.0  # Σ w_i a_iᵀ P_i a_i, for the residual
        self._weight = 0.0
        self.point: NDArray[np.float64] | None = None  # the last estimate that passed the gate
        self._axes: deque[Axis] = deque(maxlen=AXES_DRAWN)
        self._last_pose = kinematics.poses["r"].copy()
        self._last_wrist = kinematics.poses["wrist"][:3, 3].copy()
        self._add(Axis(kinematics.axis_point.copy(), kinematics.axis_direction.copy()))

    def fulcrum_point(self, kinematics: Kinematics) -> NDArray[np.float64]:
        return kinematics.axis_point - self.lambda_hat * kinematics.axis_direction

    def _add(self, axis: Axis) -> bool:
        """Take one axis into the sums; True if the point was re-estimated.

        The point is re-estimated only if the axes spread enough (the gate) and still meet in one
        point (the residual): axes that miss the fitted point by more than ``residual`` on RMS say
        the fulcrum itself has moved, and the sums restart from this axis, keeping the last point
        until the new axes spread again.
        """
        d, a = axis.direction, axis.point
        P = np.eye(3) - np.outer(d, d)
        beta = self.forgetting
        A, b, c, w = (
            beta * self._A + P,
            beta * self._b + P @ a,
            beta * self._c + float(a @ P @ a),
            beta * self._weight + 1,
        )
        self._axes.append(axis)
        if float(np.linalg.eigvalsh(A)[0]) < self.gate_sine2 * w:
            self._A, self._b, self._c, self._weight = A, b, c, w
            return False
        p = np.linalg.solve(A, b)
        residual2 = max(0.0, float(p @ A @ p - 2 * b @ p + c)) / w  # Σ w_i ‖P_i (p − a_i)‖² / W
        if residual2 > self.residual**2:
            self._A, self._b, self._c, self._weight = P, P @ a, float(a @ P @ a), 1.0
            self.restarts += 1
            return False
        self._A, self._b, self._c, self._weight = A, b, c, w
        self.point = p
        return True

    def update(self, kinematics: Kinematics) -> EstimatorUpdate:
        pose = kinematics.poses["r"]
        wrist = kinematics.poses["wrist"][:3, 3]
        reestimated = degenerate = False
        if off_axis_distance((wrist - self._last_wrist).tolist(), pose[:3, 2].tolist()) >= self.sample_distance:
            self._last_wrist = wrist.copy()
            reestimated = self._add(Axis(kinematics.axis_point.copy(), kinematics.axis_direction.copy()))
            degenerate = not reestimated
            self.reestimations += reestimated
            self.degenerate_count += degenerate
        if self.point is not None:
            self.lambda_hat = max(0.0, float((kinematics.axis_point - self.point) @ kinematics.axis_direction))
        else:
            self.lambda_hat = max(0.0, self.lambda_hat + slide(self._last_pose, pose, self.lambda_hat))
        self._last_pose = pose.copy()
        return EstimatorUpdate(
            self.lambda_hat, reestimated, degenerate, self.fulcrum_point(kinematics), tuple(self._axes), self.name
        )


ESTIMATORS: dict[str, type[FulcrumEstimator] | type[LeastSquaresEstimator] | type[WallModelEstimator]] = {
    FulcrumEstimator.name: FulcrumEstimator,
    LeastSquaresEstimator.name: LeastSquaresEstimator,
    WallModelEstimator.name: WallModelEstimator,
}


def make_estimator(name: str, initial_lambda: float, kinematics: Kinematics) -> Estimator:
    """The estimator called ``name`` (one of :data:`ESTIMATORS`), starting from λ̂ = initial_lambda."""
    if name not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {name!r}")
    return ESTIMATORS[name](initial_lambda, kinematics)
