"""Objective terms: each fills its rows of E, f in ‖E Δq − f‖ (Eq. 1, Eq. 4), or of the joint-space W, Δq_d."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.control.context import ControlContext
from hisar.control.tableau import JOINT_OBJECTIVE, OBJECTIVE, Kind, Term
from hisar.geometry import N_JOINTS

# An objective is any term of kind OBJECTIVE or JOINT_OBJECTIVE (see tableau.Term).
Objective = Term
JointObjective = Term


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

    kind: ClassVar[Kind] = OBJECTIVE
    rows: ClassVar[int] = 6

    frame: str  # "r", "c", "g" or "f"
    weights: NDArray[np.float64]  # the diagonal of W_f, e.g. [H, H, H, L, L, H]
    delta_x_d: NDArray[np.float64] = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self) -> None:
        object.__setattr__(self, "weights", _vector6("weights", self.weights))
        object.__setattr__(self, "delta_x_d", _vector6("delta_x_d", self.delta_x_d))

    @property
    def name(self) -> str:
        return f"task frame {{{self.frame}}}"

    def fill(self, ctx: ControlContext, E: NDArray[np.float64], f: NDArray[np.float64]) -> bool:
        ws = np.multiply(self.weights, ctx.task_scale(), out=f)  # W_f S, then f = W_f S Δx_d
        np.multiply(ws[:, None], ctx.jacobian(self.frame), out=E)
        f *= self.delta_x_d
        return True


@dataclass(frozen=True)
class JointMotionObjective:
    """‖W_j (Δq − Δq_d)‖: the joint-space frame with ʲJ = I (Section 2); Δq_d = 0 is minimum motion."""

    kind: ClassVar[Kind] = JOINT_OBJECTIVE
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "joint motion"

    weights: NDArray[np.float64]
    delta_q_d: NDArray[np.float64] = field(default_factory=lambda: np.zeros(N_JOINTS))

    def __post_init__(self) -> None:
        weights = np.full(N_JOINTS, self.weights) if np.ndim(self.weights) == 0 else self.weights
        w, d = _frozen(weights, N_JOINTS), _frozen(self.delta_q_d, N_JOINTS)
        if w is None or d is None:
            raise ValueError(f"weights (or a scalar) and delta_q_d must be {N_JOINTS}-vectors")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "delta_q_d", d)

    def fill(self, ctx: ControlContext, w: NDArray[np.float64], delta_q_d: NDArray[np.float64]) -> bool:
        w[:] = self.weights
        delta_q_d[:] = self.delta_q_d
        return True


@dataclass(frozen=True)
class JointSmoothnessObjective:
    """‖W_s (Δq − Δq_prev)‖: the joint-space frame with Δq_d = last cycle's motion.

    Not in Appendix I, whose tasks were stepped at a few hertz. At a kilohertz the velocity bound
    lets a cycle spend full joint speed in the cheap L-weighted directions for a sliver of progress
    on an H-weighted row that the arm cannot follow (at a joint or insertion limit, near a
    singularity), and the next cycle's linearisation takes it back: the arm chatters. Penalising the
    change of Δq removes that two-cycle, and costs nothing in steady motion.
    """

    kind: ClassVar[Kind] = JOINT_OBJECTIVE
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "joint smoothness"

    weight: float

    def fill(self, ctx: ControlContext, w: NDArray[np.float64], delta_q_d: NDArray[np.float64]) -> bool:
        w[:] = self.weight
        delta_q_d[:] = ctx.previous_dq
        return True


@dataclass(frozen=True)
class HorizonObjective:
    """Keep the image upright with the camera rotation θ7 (why θ7 is motorised, Section 3.1).

    The horizon angle φ = atan2(x_c·z_b, −y_c·z_b) is zero when the image's x axis is level and its
    y axis (image down) points down. One row asks the camera's rotation to undo φ this cycle, at most
    θ7's speed limit. Looking straight up or down the horizon is undefined and the term is silent.
    """

    kind: ClassVar[Kind] = OBJECTIVE
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "horizon"

    weight: float

    def fill(self, ctx: ControlContext, E: NDArray[np.float64], f: NDArray[np.float64]) -> bool:
        R = ctx.kinematics.poses["c"][:3, :3]
        A, B = float(R[2, 0]), -float(R[2, 1])  # x·z_b and −(y·z_b), z_b = (0, 0, 1)
        norm2 = A * A + B * B
        if norm2 < 1e-6:
            return False
        # dφ/dt = ω_b · (B (x × z_b) + A (y × z_b)) / (A² + B²), with x × z_b = (x_y, −x_x, 0) and
        # likewise for y; expressed in {c} for ᶜJ's ω rows.
        omega = np.array([B * R[1, 0] + A * R[1, 1], -(B * R[0, 0] + A * R[0, 1]), 0.0])
        gradient = R.T @ (omega / norm2)
        phi = math.atan2(A, B)
        step_limit = float(ctx.geometry.v_max[6]) * ctx.dt
        row = E[0]
        np.matmul(gradient, ctx.jacobian("c")[3:], out=row)
        row *= self.weight
        f[0] = -self.weight * min(max(phi, -step_limit), step_limit)
        return True
