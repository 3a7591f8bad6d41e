"""Objective terms: each fills rows of E, f in ‖E Δq − f‖ (Eq. 1, Eq. 4)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.control.context import ControlContext
from hisar.geometry import N_JOINTS

Rows = tuple[NDArray[np.float64], NDArray[np.float64]]
JointRows = tuple[float | NDArray[np.float64], NDArray[np.float64]]  # (w, Δq_d)


class Objective(Protocol):
    def objective_rows(self, ctx: ControlContext) -> Rows:
        """(E, f), already weighted: the term contributes ‖E Δq − f‖²."""
        ...


class JointObjective(Protocol):
    """An objective in the joint-space frame {j}, where ʲJ = I (Section 2).

    Its rows would be E = W_j, f = W_j Δq_d; the controller adds W_j² to EᵀE and W_j² Δq_d to Eᵀf
    directly instead (the same QP), as it gives joint-space constraints to the solver as box bounds.
    """

    def joint_weights(self, ctx: ControlContext) -> JointRows:
        """(w, Δq_d): the term contributes ‖diag(w) (Δq − Δq_d)‖², w a 7-vector (or a scalar for all joints)."""
        ...


def _frozen(value: ArrayLike, n: int) -> NDArray[np.float64] | None:
    """``value`` as a read-only float n-vector, or None if it is not one.

    A read-only float array of the right shape cannot change under the term and is kept as it is (the
    tasks' constant weights, every cycle); anything else is copied.
    """
    if isinstance(value, np.ndarray) and not value.flags.writeable and value.dtype == np.float64:
        v = value
    else:
        v = np.array(value, dtype=float)
        v.setflags(write=False)
    return v if v.shape == (n,) else None


def _vector6(name: str, value: ArrayLike) -> NDArray[np.float64]:
    v = _frozen(value, 6)
    if v is None:
        raise ValueError(f"{name} must be a 6-vector (vx, vy, vz, ωx, ωy, ωz), got shape {np.shape(value)}")
    return v


@dataclass(frozen=True)
class TaskFrameObjective:
    """‖W_f (ᶠJ Δq − Δᶠx_d)‖ for one task frame, with diagonal weights (Eq. 1).

    ``delta_x_d`` is the desired displacement of the frame this cycle, expressed in the frame itself
    (m, rad). Position rows are measured in units of ``ctx.length_scale`` (see PAPER_LENGTH_UNIT).
    """

    frame: str  # "r", "c", "g" or "f"
    weights: NDArray[np.float64]  # the diagonal of W_f, e.g. [H, H, H, L, L, H]
    delta_x_d: NDArray[np.float64] = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self) -> None:
        object.__setattr__(self, "weights", _vector6("weights", self.weights))
        object.__setattr__(self, "delta_x_d", _vector6("delta_x_d", self.delta_x_d))

    def objective_rows(self, ctx: ControlContext) -> Rows:
        ws = self.weights * ctx.task_scale()
        return ws[:, None] * ctx.jacobian(self.frame), ws * self.delta_x_d


@dataclass(frozen=True)
class JointMotionObjective:
    """‖W_j (Δq − Δq_d)‖: the joint-space frame with ʲJ = I (Section 2); Δq_d = 0 is minimum motion."""

    weights: NDArray[np.float64]
    delta_q_d: NDArray[np.float64] = field(default_factory=lambda: np.zeros(N_JOINTS))

    def __post_init__(self) -> None:
        weights = np.full(N_JOINTS, self.weights) if np.ndim(self.weights) == 0 else self.weights
        w, d = _frozen(weights, N_JOINTS), _frozen(self.delta_q_d, N_JOINTS)
        if w is None or d is None:
            raise ValueError(f"weights (or a scalar) and delta_q_d must be {N_JOINTS}-vectors")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "delta_q_d", d)

    def joint_weights(self, ctx: ControlContext) -> JointRows:
        return self.weights, self.delta_q_d

    def objective_rows(self, ctx: ControlContext) -> Rows:
        return np.diag(self.weights), self.weights * self.delta_q_d


@dataclass(frozen=True)
class JointSmoothnessObjective:
    """‖W_s (Δq − Δq_prev)‖: the joint-space frame with Δq_d = last cycle's motion.

    Not in Appendix I, whose tasks were stepped at a few hertz. At a kilohertz the velocity bound
    lets a cycle spend full joint speed in the cheap L-weighted directions for a sliver of progress
    on an H-weighted row that the arm cannot follow (at a joint or insertion limit, near a
    singularity), and the next cycle's linearisation takes it back: the arm chatters. Penalising the
    change of Δq removes that two-cycle, and costs nothing in steady motion.
    """

    weight: float

    def joint_weights(self, ctx: ControlContext) -> JointRows:
        return self.weight, ctx.previous_dq

    def objective_rows(self, ctx: ControlContext) -> Rows:
        return self.weight * np.eye(N_JOINTS), self.weight * ctx.previous_dq


@dataclass(frozen=True)
class HorizonObjective:
    """Keep the image upright with the camera rotation θ7 (why θ7 is motorised, Section 3.1).

    The horizon angle φ = atan2(x_c·z_b, −y_c·z_b) is zero when the image's x axis is level and its
    y axis (image down) points down. One row asks the camera's rotation to undo φ this cycle, at most
    θ7's speed limit. Looking straight up or down the horizon is undefined and the term is silent.
    """

    weight: float

    def horizon_angle(self, ctx: ControlContext) -> float:
        R = ctx.kinematics.poses["c"][:3, :3]
        return float(np.arctan2(R[2, 0], -R[2, 1]))

    def objective_rows(self, ctx: ControlContext) -> Rows:
        R = ctx.kinematics.poses["c"][:3, :3]
        A, B = float(R[2, 0]), -float(R[2, 1])  # x·z_b and −(y·z_b), z_b = (0, 0, 1)
        norm2 = A * A + B * B
        if norm2 < 1e-6:
            return np.zeros((0, N_JOINTS)), np.zeros(0)
        # dφ/dt = ω_b · (B (x × z_b) + A (y × z_b)) / (A² + B²), with x × z_b = (x_y, −x_x, 0) and
        # likewise for y; expressed in {c} for ᶜJ's ω rows.
        omega = np.array([B * R[1, 0] + A * R[1, 1], -(B * R[0, 0] + A * R[0, 1]), 0.0])
        gradient = R.T @ (omega / norm2)
        phi = math.atan2(A, B)
        step_limit = float(ctx.geometry.v_max[6]) * ctx.dt
        E = self.weight * (gradient @ ctx.jacobian("c")[3:])
        return E[None, :], np.array([-self.weight * min(max(phi, -step_limit), step_limit)])
