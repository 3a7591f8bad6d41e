"""Objective terms: each fills its rows of E, f in ‖E Δq − f‖ (Eq. 1, Eq. 4), or of the joint-space W, Δq_d."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.control.context import ControlContext
from hisar.control.tableau import JOINT_OBJECTIVE, OBJECTIVE, Kind, Term
from hisar.jit import kernel
from hisar.singularity import wrist_in_linkage_frame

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

    @classmethod
    def live(cls, frame: str, weights: NDArray[np.float64], delta_x_d: NDArray[np.float64]) -> TaskFrameObjective:
        """The objective reading its Δx_d from a buffer its owner rewrites every cycle (hisar.tasks.LiveTask).

        Not copied, not frozen: the term is only good for the cycle its owner wrote the buffer for.
        """
        if not (isinstance(delta_x_d, np.ndarray) and delta_x_d.shape == (6,) and delta_x_d.dtype == np.float64):
            raise ValueError("a live objective's Δx_d is a float 6-vector buffer")
        term = cls(frame, weights)
        object.__setattr__(term, "delta_x_d", delta_x_d)
        return term

    @property
    def name(self) -> str:
        return f"task frame {{{self.frame}}}"

    def fill(self, ctx: ControlContext, E: NDArray[np.float64], f: NDArray[np.float64]) -> bool:
        _weighted_rows(self.weights, ctx.scale, ctx.jacobian(self.frame), self.delta_x_d, E, f)
        return True


def _joint_vector(value: float | ArrayLike) -> float | NDArray[np.float64]:
    """A scalar stays a float (it applies to every joint, whichever arm); a vector becomes read-only."""
    if np.ndim(value) == 0:
        return float(value)  # type: ignore[arg-type]
    v = _frozen(value, np.shape(value)[0])
    if v is None or v.ndim != 1:
        raise ValueError(f"a joint-space vector must be one-dimensional, got shape {np.shape(value)}")
    return v


@dataclass(frozen=True)
class JointMotionObjective:
    """‖W_j (Δq − Δq_d)‖: the joint-space frame with ʲJ = I (Section 2); Δq_d = 0 is minimum motion."""

    kind: ClassVar[Kind] = JOINT_OBJECTIVE
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "joint motion"
    static: ClassVar[bool] = True  # its rows are its fields (Tableau.fill writes them once)

    # Vectors over the arm's joints, or scalars for all of them (a scalar term serves the 7- and the
    # 8-axis arm alike).
    weights: float | NDArray[np.float64]
    delta_q_d: float | NDArray[np.float64] = 0.0

    def __post_init__(self) -> None:
        w, d = _joint_vector(self.weights), _joint_vector(self.delta_q_d)
        sizes = {np.size(v) for v in (w, d) if np.ndim(v)}
        if len(sizes) > 1:
            raise ValueError(f"weights and delta_q_d have different lengths {sorted(sizes)}")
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
        step_limit = float(ctx.geometry.v_max[-1]) * ctx.dt  # θ7, the last joint of either arm
        row = E[0]
        np.matmul(gradient, ctx.jacobian("c")[3:], out=row)
        row *= self.weight
        f[0] = -self.weight * min(max(phi, -step_limit), step_limit)
        return True


@dataclass(frozen=True)
class TorsoAxisClearance:
    """Use the 8-axis arm's redundancy to take the wrist around the torso axis (Section 5).

    One row, ‖w (∂ρ̃/∂q Δq − Δρ̃_d)‖, asking ρ̃ to grow by Δρ̃_d = ``speed`` · dt · (``influence`` − ρ) /
    ``influence`` per cycle while the wrist is within ``influence`` of the torso axis. ρ̃ is the
    wrist's distance (Eq. 9', in the frame after R(z,θ1)) from a line parallel to the torso axis,
    ``side_offset`` to one side of the linkage's plane: on that plane the true distance ρ has no
    out-of-plane gradient (it grows with the square of the swing), so a linearised push on ρ alone
    would drive the wrist straight at the axis; ρ̃ chooses a side, +x, and the push turns into a
    swing of the forearm out of the plane (θu), which the 7-axis arm does not have.

    Its weight sits between the Appendix I weights M and H: it loses against the tracked (H)
    degrees of freedom whenever they need the wrist, and picks, among the motions that track them,
    the one that takes the wrist away, which the 4-DOF linkage has to spare. The SingularityDamper
    stays the hard limit. On the 7-axis arm the term is inactive: with no redundancy, distance from
    the axis could only be bought with tracking error.
    """

    kind: ClassVar[Kind] = OBJECTIVE
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "torso-axis clearance"

    weight: float
    influence: float = 0.25  # m
    speed: float = 0.05  # m/s asked for on the axis
    side_offset: float = 0.01  # m

    def fill(self, ctx: ControlContext, E: NDArray[np.float64], f: NDArray[np.float64]) -> bool:
        if not ctx.geometry.arm_spec.redundant:
            return False
        x, y, dx, dy = wrist_in_linkage_frame(ctx.q, ctx.geometry)
        if math.hypot(x, y) >= self.influence:
            return False
        x_side = x + self.side_offset
        s = self.weight / ctx.length_scale  # a position row, in the QP's units (PAPER_LENGTH_UNIT)
        wanted = self.speed * ctx.dt * (self.influence - math.hypot(x, y)) / self.influence
        np.multiply((x_side * dx + y * dy) / math.hypot(x_side, y), s, out=E[0])
        f[0] = s * wanted
        return True


@kernel
def _weighted_rows(
    weights: NDArray[np.float64],
    scale: NDArray[np.float64],
    J: NDArray[np.float64],
    delta_x_d: NDArray[np.float64],
    E: NDArray[np.float64],
    f: NDArray[np.float64],
) -> None:
    """E = W_f S ᶠJ and f = W_f S Δᶠx_d (Eq. 1; S the rows' scaling, PAPER_LENGTH_UNIT)."""
    for i in range(6):
        w = weights[i] * scale[i]
        for j in range(J.shape[1]):
            E[i, j] = w * J[i, j]
        f[i] = w * delta_x_d[i]
