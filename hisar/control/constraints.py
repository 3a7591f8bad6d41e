"""Constraint terms: each fills rows of G, h in G Δq ≥ h (Eq. 2, 3), or joint-space bounds lb ≤ Δq ≤ ub."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.control.context import ControlContext
from hisar.geometry import Geometry
from hisar.singularity import torso_axis_measure

Rows = tuple[NDArray[np.float64], NDArray[np.float64]]

FULCRUM_EPSILON = 1e-7  # m: ε_f = 0.0001 mm (Section 3.2)
SOLVER_MARGIN = 1e-9  # in the QP's scaled units (mm): 1e-12 m, above the backends' primal tolerances


class Constraint(Protocol):
    def constraint_rows(self, ctx: ControlContext) -> Rows:
        """(G, h) with G Δq ≥ h."""
        ...


class Bound(Protocol):
    def bounds(self, ctx: ControlContext) -> Rows:
        """(lb, ub): a joint-space constraint with ʲJ = I, given to the solver as box bounds."""
        ...


@dataclass(frozen=True)
class FulcrumConstraint:
    """Eq. (6): ‖(ᶠJ Δq) · [1, 1, 0, 0, 0, 0]ᵀ‖ ≤ ε_f on the x, y translation of {f}.

    The 2-norm bound is a cone; we impose the inscribed square |Δx|, |Δy| ≤ ε_f/√2, which implies it
    and keeps the problem a QP. z is free so that the scope can slide in and out through the port.
    """

    epsilon: float = FULCRUM_EPSILON

    def constraint_rows(self, ctx: ControlContext) -> Rows:
        s = 1.0 / ctx.length_scale
        J_xy = s * ctx.jacobian("f")[:2]
        # Inside by the solver's tolerance, so that an answer on the active bound still meets Eq. 6
        # strictly (daqp's primal tolerance is 1e-10 in these scaled units).
        bound = s * self.epsilon / math.sqrt(2.0) - SOLVER_MARGIN
        return np.concatenate((J_xy, -J_xy)), np.array((-bound, -bound, -bound, -bound))


@dataclass(frozen=True)
class InsertionLimits:
    """λ_min ≤ λ̂ + ᶠJ_z Δq ≤ λ_max: the scope neither leaves the patient nor pushes its clamp into the port.

    ᶠJ_z Δq is the instrument's sliding out of the patient at the fulcrum, which lengthens λ by as
    much. Like the joint limits, a λ̂ found outside the range is brought back gently.
    """

    recovery: float = 2e-6  # m per cycle

    def constraint_rows(self, ctx: ControlContext) -> Rows:
        s = 1.0 / ctx.length_scale
        lo, hi = ctx.geometry.lambda_range
        J_z = s * ctx.jacobian("f")[2:3]
        # _recovering_bounds for one scalar range.
        lower = min(lo - ctx.lambda_hat, self.recovery)
        upper = max(hi - ctx.lambda_hat, -self.recovery)
        return np.concatenate((J_z, -J_z)), np.array([s * lower, s * -upper])


# The passive angles are predicted by a linearisation; keeping the prediction this far inside the
# wrist's stops means the true angles, a second-order error away, never reach them.
PASSIVE_LIMIT_MARGIN = float(np.deg2rad(1.0))  # rad


def _recovering_bounds(lower: ArrayLike, upper: ArrayLike, recovery: float) -> Rows:
    """Bounds on a displacement from (target range − current value).

    Inside the range they are the range. Outside it (second-order prediction error creeps a value
    past a limit that the linear model holds exactly), they ask for a step of at most ``recovery``
    back towards it rather than one large jump, and never allow going further out.
    """
    return np.minimum(lower, recovery), np.maximum(upper, -recovery)


_Range = tuple[Geometry, NDArray[np.float64], NDArray[np.float64]]


@dataclass(frozen=True)
class JointLimits:
    """q_min − q ≤ Δq ≤ q_max − q (Appendix I, frame {j}), the passive joints with a margin.

    A joint found outside its range (a passive angle the linearisation let creep past its margin) is
    brought back by at most ``recovery`` per cycle.
    """

    passive_margin: float = PASSIVE_LIMIT_MARGIN
    recovery: float = 1e-5  # rad per cycle
    # [(geometry, q_min + margin, q_max − margin)] for the last geometry seen, the same every cycle;
    # read and replaced as one tuple, so a term shared by simulations of other geometries stays right.
    _range: list[_Range | None] = field(default_factory=lambda: [None], init=False, repr=False, compare=False)

    def bounds(self, ctx: ControlContext) -> Rows:
        g, q = ctx.geometry, ctx.q
        cached = self._range[0]
        if cached is None or cached[0] is not g:  # geometries are immutable: the same object, the same range
            margin = self.passive_margin * g.arm_spec.passive_mask()
            cached = self._range[0] = (g, g.q_min + margin, g.q_max - margin)
        _, lower, upper = cached
        return _recovering_bounds(lower - q, upper - q, self.recovery)


@dataclass(frozen=True)
class VelocityLimits:
    """|Δq| ≤ q̇_max · dt: joint velocity limits for one control period."""

    def bounds(self, ctx: ControlContext) -> Rows:
        step = ctx.geometry.v_max * ctx.dt
        return -step, step


@dataclass(frozen=True)
class SingularityDamper:
    """Keep the wrist off the torso axis (Eq. 9) by slowing its approach, never by a jump.

    A velocity damper on the signed distance ρ = a·sin θ2 + l·cos β (on the 8-axis arm ρ8 of Eq. 9',
    hisar.singularity): inside ``influence`` the wrist
    may approach the axis at most at ``approach_speed`` · (|ρ| − stop) / (influence − stop), a speed that
    falls smoothly to zero at ``stop``; moving away is always free. Found inside ``stop``, it may not
    get closer, and is asked to back away by at most ``recovery`` per cycle.
    """

    stop: float = 0.06  # m
    influence: float = 0.16  # m
    approach_speed: float = 0.05  # m/s at the edge of the influence zone
    recovery: float = 1e-6  # m per cycle

    def constraint_rows(self, ctx: ControlContext) -> Rows:
        rho, gradient = torso_axis_measure(ctx.q, ctx.geometry)
        s = 1.0 / ctx.length_scale
        sign = 1.0 if rho >= 0 else -1.0
        distance = abs(rho)
        if distance >= self.influence:
            return np.zeros((0, len(ctx.q))), np.zeros(0)
        allowed = self.approach_speed * ctx.dt * (distance - self.stop) / (self.influence - self.stop)
        # d|ρ| ≥ −allowed; inside the stop distance −allowed > 0 asks for recovery, capped.
        G = (s * sign) * gradient
        return G[None, :], np.array([s * min(-allowed, self.recovery)])
