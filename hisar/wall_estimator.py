"""The wall-model fulcrum estimator (Section 5): the pivot of a thick, soft abdominal wall.

Section 5's wall is not a point: the instrument drags it sideways and its pivot sinks as it is pushed.
:class:`WallModelEstimator` fits a model of that motion (its play and depth are not given: a bank of
hypotheses is weighed by how well each makes the measured axes meet). Same interface as the others
(:class:`hisar.axes.Estimator`); chosen by name through :data:`hisar.estimator.ESTIMATORS`.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from hisar.axes import AXES_DRAWN, SAMPLE_DISTANCE, Axis, EstimatorUpdate
from hisar.port import WALL_NORMAL
from hisar.robot import Kinematics
from hisar.transforms import off_axis_distance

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
