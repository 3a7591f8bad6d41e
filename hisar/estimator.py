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

:class:`WallModelEstimator` does not take the fulcrum for a point: Section 5's abdominal wall is a
thick, soft layer, which the instrument drags sideways and into which its pivot sinks. It fits a
model of that motion (its play and its depth are not given: a bank of hypotheses is weighed by how
well each makes the measured axes meet). All three have the same interface (:class:`Estimator`) and
are chosen by name (:data:`ESTIMATORS`, :func:`make_estimator`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hisar.jit import kernel
from hisar.port import WALL_NORMAL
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
SAMPLE_DISTANCE = 1e-3  # m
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
AXES_DRAWN = 12  # recent axes kept for drawing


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


# The wall-model estimator's hypotheses and constants. A hypothesis is a play ρ (how far the wall
# follows the instrument sideways before the passive wrist slips) and a depth T (how far the pivot
# sinks at the full push); the grid spans what a wall might be, not the simulated one's values.
WALL_PLAYS = tuple(0.55e-3 * 1.2**k for k in range(8))  # m, 0.55 ... 1.97 mm
WALL_DEPTHS = tuple(1e-3 * k for k in range(16))  # m, 0 ... 15 mm
# Per cycle, each axis's weight in the fits (and the residuals that choose between them) decays by
# this: a memory of ~10,000 cycles, 20 s at 500 Hz, so that every kind of push has been seen.
# Measured (hisar-estimators, 0.005° noise, RMS of λ̂ − λ, compliant port, all shipped scripts): 0.999:
# 0.90 mm, 0.9995: 0.50 mm, 0.9999: 0.40 mm (0.43, 0.42 mm with other noise seeds); ideal port 0.05 mm.
WALL_FORGETTING = 0.9999
# The readings' wrist pose is smoothed (exponentially, this much of the new reading per cycle) before
# it carries the modelled wall: the play clips the noise's outward steps and keeps its inward ones, so
# raw readings (0.005°) wear the modelled push down and the pivot rises (0.82 mm RMS with the true
# play and depth; 0.34 mm smoothed by 0.3, 1.3 mm by 0.1, whose lag lets the wall run behind).
WRIST_SMOOTHING = 0.3
INITIAL_WEIGHT = 1.0  # the initial λ's pivot, as many cycles' worth of axes (it holds λ̂ until the axes turn)


class WallModelEstimator:
    """The pivot of a modelled compliant wall: dragged sideways within a play, sinking as it is pushed.

    The passive wrist's friction carries the instrument with the wrist, so the instrument's point at
    the pivot is carried by the wrist's frame (read: it depends on the active joints alone); the
    wall follows that point's motion across the axis, in the wall's plane, within its play ρ, beyond
    which the wrist slips (a stop operator, δ ← clip_ρ(δ + across)); and the pushed wall's pivot sinks
    along the wall's normal by T·|δ|/ρ. The normal is a setup fact: the patient lies supine, so it is
    the bed's vertical (hisar.port.WALL_NORMAL). ρ and T are not known: each hypothesis of the grid
    (WALL_PLAYS × WALL_DEPTHS, and ρ = 0, the paper's fixed point) runs its own wall from the readings.
    Given a hypothesis the pivot is c + D_i, with D_i = δ_i − T|δ_i|/ρ·n its modelled displacement, so
    every axis (a_i, d_i) is a linear constraint on the wall's rest point c:
    c = A⁻¹ Σ w_i P_i (a_i − D_i), A = Σ w_i P_i, P_i = I − d_i d_iᵀ, as in :class:`LeastSquaresEstimator`.
    The hypothesis whose axes miss their c least, Σ w_i ‖P_i (c + D_i − a_i)‖², is the estimate:
    λ̂ = (r − c − D)·z of {r} (Eq. 7). Until the axes have turned, c stays near the initial λ's pivot.
    """

    name = "wall-model"

    def __init__(
        self,
        initial_lambda: float,
        kinematics: Kinematics,
        plays: tuple[float, ...] = WALL_PLAYS,
        depths: tuple[float, ...] = WALL_DEPTHS,
        forgetting: float = WALL_FORGETTING,
        smoothing: float = WRIST_SMOOTHING,
    ) -> None:
        if not np.isfinite(initial_lambda) or initial_lambda < 0:
            raise ValueError(f"λ must be finite and ≥ 0 (Eq. 7), got {initial_lambda}")
        if not 0 < forgetting <= 1 or not 0 < smoothing <= 1:
            raise ValueError(f"forgetting and smoothing must be in (0, 1], got {forgetting}, {smoothing}")
        self.lambda_hat = float(initial_lambda)
        self.forgetting, self.smoothing = float(forgetting), float(smoothing)
        # One row per hypothesis: the fixed point first, then every play with every depth.
        self.plays = np.array([0.0, *(rho for rho in plays for _ in depths)])
        self.depths = np.array([0.0, *(depth for _ in plays for depth in depths)])
        start = kinematics.axis_point - self.lambda_hat * kinematics.axis_direction
        m = len(self.plays)
        self._lateral = np.zeros((m, 3))  # δ of each modelled wall
        self._pivot = np.tile(start, (m, 1))  # each hypothesis's pivot, c + D
        self._A = INITIAL_WEIGHT * np.eye(3)  # the axes' P_i summed (shared: they do not depend on the wall)
        self._b = np.tile(INITIAL_WEIGHT * start, (m, 1))  # Σ w_i P_i (a_i − D_i), per hypothesis
        self._c = np.full(m, INITIAL_WEIGHT * float(start @ start))  # Σ w_i (a_i − D_i)ᵀ P_i (a_i − D_i)
        self._wrist = kinematics.poses["wrist"].copy()  # smoothed
        self.best = 0  # the index of the hypothesis in force
        self.residuals = np.zeros(m)
        self._axes: deque[Axis] = deque(maxlen=AXES_DRAWN)
        self._axes.append(Axis(kinematics.axis_point.copy(), kinematics.axis_direction.copy()))
        self._last_wrist = kinematics.poses["wrist"][:3, 3].copy()

    @property
    def play(self) -> float:
        """m: the play of the hypothesis in force (0: a fixed point)."""
        return float(self.plays[self.best])

    @property
    def depth(self) -> float:
        """m: how far the hypothesis in force lets the pivot sink at the full push."""
        return float(self.depths[self.best])

    def fulcrum_point(self, kinematics: Kinematics) -> NDArray[np.float64]:
        return kinematics.axis_point - self.lambda_hat * kinematics.axis_direction

    def _carry(self, wrist: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each hypothesis's pivot (a row each), carried from the last smoothed wrist pose to the new one."""
        before = self._wrist
        self._wrist = before + self.smoothing * (wrist - before)
        # x ↦ R₁ R₀⁻¹ (x − t₀) + t₁ (R₀ is a smoothed rotation: inverted, not transposed)
        carry = self._wrist[:3, :3] @ np.linalg.inv(before[:3, :3])
        return (self._pivot - before[:3, 3]) @ carry.T + self._wrist[:3, 3]

    def update(self, kinematics: Kinematics) -> EstimatorUpdate:
        a, d = kinematics.axis_point, kinematics.axis_direction
        n = WALL_NORMAL
        moved = self._carry(kinematics.poses["wrist"]) - self._pivot
        across = moved - np.outer(moved @ d, d)  # the instrument slides along its axis without dragging
        lateral = self._lateral + across - np.outer(across @ n, n)
        size = np.linalg.norm(lateral, axis=1)
        clipped = size > self.plays  # the wrist slips: the wall holds at its play
        lateral[clipped] *= (self.plays[clipped] / size[clipped])[:, None]
        size = np.minimum(size, self.plays)
        self._lateral = lateral
        push = np.divide(size, self.plays, out=np.zeros_like(size), where=self.plays > 0)
        displacement = lateral - np.outer(self.depths * push, n)  # D = δ − T |δ|/ρ n

        P = np.eye(3) - np.outer(d, d)
        rest = a - displacement  # the point each hypothesis's rest c must be on the axis through
        projected = rest @ P
        beta = self.forgetting
        self._A = beta * self._A + P
        self._b = beta * self._b + projected
        self._c = beta * self._c + np.einsum("ij,ij->i", projected, rest)
        c = np.linalg.solve(self._A, self._b.T).T
        self.residuals = self._c - np.einsum("ij,ij->i", self._b, c)  # Σ w_i ‖P_i (c + D_i − a_i)‖² at c
        self.best = int(np.argmin(self.residuals))
        self._pivot = c + displacement
        self.lambda_hat = max(0.0, float((a - self._pivot[self.best]) @ d))

        wrist = kinematics.poses["wrist"][:3, 3]
        if off_axis_distance((wrist - self._last_wrist).tolist(), d.tolist()) >= SAMPLE_DISTANCE:
            self._last_wrist = wrist.copy()  # the recent axes, for drawing
            self._axes.append(Axis(a.copy(), d.copy()))
        point, axes = self.fulcrum_point(kinematics), tuple(self._axes)
        return EstimatorUpdate(self.lambda_hat, True, False, point, axes, self.name)  # refitted every cycle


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
