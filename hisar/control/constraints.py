"""Constraint terms: each fills its rows of G, h in G Δq ≥ h (Eq. 2, 3), or a joint-space box lb ≤ Δq ≤ ub.

Each also says what its rows mean when they bind (``limit``): that is the panel's "blocked by".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from hisar.arm import HISAR7, Arm
from hisar.control.context import ControlContext
from hisar.control.tableau import BOUND, CONSTRAINT, Kind, Limit
from hisar.geometry import Geometry
from hisar.jit import kernel
from hisar.singularity import eq9_measure, singularity_distance, torso_axis_measure

FULCRUM_EPSILON = 1e-7  # m: ε_f = 0.0001 mm (Section 3.2)
SOLVER_MARGIN = 1e-9  # in the QP's scaled units (mm): 1e-12 m, above the backends' primal tolerances

# A constraint is any term of kind CONSTRAINT or BOUND (see tableau.Limit).
Constraint = Limit
Bound = Limit


def _joint_label(arm: Arm, i: int) -> str:
    return f"{arm.symbols[i]} {arm.joint_names[i]}{' (passive)' if i in arm.passive_joints else ''}"


def _limit_label(ctx: ControlContext, row: int, what: str) -> str:
    """A box row's meaning: joint i's lower side is row i, its upper side row n + i."""
    arm = ctx.geometry.arm_spec
    return f"{_joint_label(arm, row % arm.n_joints)} {what}"


@dataclass(frozen=True)
class FulcrumConstraint:
    """Eq. (6): ‖(ᶠJ Δq) · [1, 1, 0, 0, 0, 0]ᵀ‖ ≤ ε_f on the x, y translation of {f}.

    The 2-norm bound is a cone; we impose the inscribed square |Δx|, |Δy| ≤ ε_f/√2, which implies it
    and keeps the problem a QP. z is free so that the scope can slide in and out through the port.
    """

    kind: ClassVar[Kind] = CONSTRAINT
    rows: ClassVar[int] = 4  # +x, +y, −x, −y
    name: ClassVar[str] = "fulcrum (Eq. 6)"
    # Eq. 6 binds whenever the scope pivots: it is the port itself, not a limit the operator runs into.
    reports: ClassVar[bool] = False

    epsilon: float = FULCRUM_EPSILON

    def fill(self, ctx: ControlContext, G: NDArray[np.float64], h: NDArray[np.float64]) -> bool:
        s = 1.0 / ctx.length_scale
        # Inside by the solver's tolerance, so that an answer on the active bound still meets Eq. 6
        # strictly (daqp's primal tolerance is 1e-10 in these scaled units).
        _fulcrum_rows(ctx.fulcrum_jacobian, s, s * self.epsilon / math.sqrt(2.0) - SOLVER_MARGIN, G, h)
        return True

    def limit(self, ctx: ControlContext, row: int) -> str | None:
        return None  # (not reported, see ``reports``)


@dataclass(frozen=True)
class InsertionLimits:
    """λ_min ≤ λ̂ + ᶠJ_z Δq ≤ λ_max: the scope neither leaves the patient nor pushes its clamp into the port.

    ᶠJ_z Δq is the instrument's sliding out of the patient at the fulcrum, which lengthens λ by as
    much. Like the joint limits, a λ̂ found outside the range is brought back gently.
    """

    kind: ClassVar[Kind] = CONSTRAINT
    rows: ClassVar[int] = 2  # λ ≥ λ_min, λ ≤ λ_max
    name: ClassVar[str] = "insertion range"
    LIMITS: ClassVar[tuple[str, str]] = ("scope fully inserted", "scope fully withdrawn")

    recovery: float = 2e-6  # m per cycle

    def fill(self, ctx: ControlContext, G: NDArray[np.float64], h: NDArray[np.float64]) -> bool:
        lo, hi = ctx.geometry.lambda_range
        _insertion_rows(
            ctx.fulcrum_jacobian, 1.0 / ctx.length_scale, lo - ctx.lambda_hat, hi - ctx.lambda_hat, self.recovery, G, h
        )
        return True

    def limit(self, ctx: ControlContext, row: int) -> str | None:
        return self.LIMITS[row]


# The passive angles are predicted by a linearisation; keeping the prediction this far inside the
# wrist's stops means the true angles, a second-order error away, never reach them.
PASSIVE_LIMIT_MARGIN = float(np.deg2rad(1.0))  # rad


_Range = tuple[Geometry, NDArray[np.float64], NDArray[np.float64]]


@dataclass(frozen=True)
class JointLimits:
    """q_min − q ≤ Δq ≤ q_max − q (Appendix I, frame {j}), the passive joints with a margin.

    A joint found outside its range (a passive angle the linearisation let creep past its margin) is
    brought back by at most ``recovery`` per cycle.
    """

    kind: ClassVar[Kind] = BOUND
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "joint limits"
    what: ClassVar[str] = "limit"
    LIMITS: ClassVar[tuple[str, ...]] = tuple(f"{_joint_label(HISAR7, i % 7)} limit" for i in range(14))  # 7-axis

    passive_margin: float = PASSIVE_LIMIT_MARGIN
    recovery: float = 1e-5  # rad per cycle
    # [(geometry, q_min + margin, q_max − margin)] for the last geometry seen, the same every cycle;
    # read and replaced as one tuple, so a term shared by simulations of other geometries stays right.
    _range: list[_Range | None] = field(default_factory=lambda: [None], init=False, repr=False, compare=False)

    def fill(self, ctx: ControlContext, lb: NDArray[np.float64], ub: NDArray[np.float64]) -> bool:
        g, q = ctx.geometry, ctx.q
        cached = self._range[0]
        if cached is None or cached[0] is not g:  # geometries are immutable: the same object, the same range
            margin = self.passive_margin * g.arm_spec.passive_mask()
            cached = self._range[0] = (g, g.q_min + margin, g.q_max - margin)
        _, lower, upper = cached
        _joint_bounds(lower, upper, q, self.recovery, lb, ub)
        return True

    def limit(self, ctx: ControlContext, row: int) -> str | None:
        return _limit_label(ctx, row, self.what)


@dataclass(frozen=True)
class VelocityLimits:
    """|Δq| ≤ q̇_max · dt: joint velocity limits for one control period."""

    kind: ClassVar[Kind] = BOUND
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "joint speed limits"
    what: ClassVar[str] = "speed limit"
    static: ClassVar[bool] = True  # its rows depend on the geometry and the period only (Tableau.fill)
    LIMITS: ClassVar[tuple[str, ...]] = tuple(f"{_joint_label(HISAR7, i % 7)} speed limit" for i in range(14))

    def fill(self, ctx: ControlContext, lb: NDArray[np.float64], ub: NDArray[np.float64]) -> bool:
        np.multiply(ctx.geometry.v_max, ctx.dt, out=ub)
        np.negative(ub, out=lb)
        return True

    def limit(self, ctx: ControlContext, row: int) -> str | None:
        return _limit_label(ctx, row, self.what)


@dataclass(frozen=True)
class SingularityDamper:
    """Keep the wrist off the torso axis (Eq. 9) by slowing its approach, never by a jump.

    A velocity damper on the signed distance ρ = a·sin θ2 + l·cos β: inside ``influence`` the wrist
    may approach the axis at most at ``approach_speed`` · (|ρ| − stop) / (influence − stop), a speed that
    falls smoothly to zero at ``stop``; moving away is always free. Found inside ``stop``, it may not
    get closer, and is asked to back away by at most ``recovery`` per cycle.
    """

    kind: ClassVar[Kind] = CONSTRAINT
    rows: ClassVar[int] = 1
    name: ClassVar[str] = "torso-axis singularity (Eq. 9)"

    stop: float = 0.06  # m
    influence: float = 0.16  # m
    approach_speed: float = 0.05  # m/s at the edge of the influence zone
    recovery: float = 1e-6  # m per cycle

    def fill(self, ctx: ControlContext, G: NDArray[np.float64], h: NDArray[np.float64]) -> bool:
        g = ctx.geometry
        if not g.redundant:  # Eq. 9 first, without its gradient: mostly the wrist is far from the axis
            rho = eq9_measure(ctx.q, g)
            if abs(rho) >= self.influence:
                return False  # outside the influence zone: no row
        rho, gradient = torso_axis_measure(ctx.q, g)  # Eq. 9, or 9' on the 8-axis arm
        s = 1.0 / ctx.length_scale
        sign = 1.0 if rho >= 0 else -1.0
        distance = abs(rho)
        if distance >= self.influence:
            return False  # outside the influence zone: no row
        allowed = self.approach_speed * ctx.dt * (distance - self.stop) / (self.influence - self.stop)
        # d|ρ| ≥ −allowed; inside the stop distance −allowed > 0 asks for recovery, capped.
        np.multiply(gradient, s * sign, out=G[0])
        h[0] = s * min(-allowed, self.recovery)
        return True

    def limit(self, ctx: ControlContext, row: int) -> str | None:
        distance = singularity_distance(ctx.q, ctx.geometry)
        return f"slowed: wrist {distance * 1e3:.0f} mm from the torso axis"


# -- kernels (hisar.jit) ----------------------------------------------------------------------------


@kernel
def _fulcrum_rows(
    J_f: NDArray[np.float64], s: float, bound: float, G: NDArray[np.float64], h: NDArray[np.float64]
) -> None:
    """G = [s ᶠJ_x; s ᶠJ_y; −s ᶠJ_x; −s ᶠJ_y], h = −bound: |Δx|, |Δy| ≤ bound (Eq. 6's inscribed square)."""
    for j in range(J_f.shape[1]):
        x, y = s * J_f[0, j], s * J_f[1, j]
        G[0, j], G[1, j], G[2, j], G[3, j] = x, y, -x, -y
    for i in range(4):
        h[i] = -bound


@kernel
def _insertion_rows(
    J_f: NDArray[np.float64],
    s: float,
    lower: float,
    upper: float,
    recovery: float,
    G: NDArray[np.float64],
    h: NDArray[np.float64],
) -> None:
    """λ_min − λ̂ ≤ ᶠJ_z Δq ≤ λ_max − λ̂ as two rows; found outside, at most ``recovery`` back (as
    :func:`_joint_bounds`)."""
    for j in range(J_f.shape[1]):
        z = s * J_f[2, j]
        G[0, j], G[1, j] = z, -z
    h[0] = s * min(lower, recovery)
    h[1] = s * -max(upper, -recovery)


@kernel
def _joint_bounds(
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    q: NDArray[np.float64],
    recovery: float,
    lb: NDArray[np.float64],
    ub: NDArray[np.float64],
) -> None:
    """lb = lower − q, ub = upper − q: bounds on a displacement from (target range − current value).

    Inside the range they are the range. Outside it (second-order prediction error creeps a value
    past a limit that the linear model holds exactly), they ask for a step of at most ``recovery``
    back towards it rather than one large jump, and never allow going further out.
    """
    for i in range(len(q)):
        lb[i] = min(lower[i] - q[i], recovery)
        ub[i] = max(upper[i] - q[i], -recovery)
