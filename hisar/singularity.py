"""HISAR's kinematic singularity (Section 5, Eqs. 9-10, Fig. 6).

When the wrist lies on the torso axis (θ1's axis, z of {b}), θ1 no longer moves it and wrist motion
perpendicular to the linkage's plane is impossible. The paper's condition is

    a·sin(θ2) + l·cos(β) = 0,   l = √(b² + c²),   β = θ2 − θ3 + arctan(b/c)      (9), (10)

Its left side is the wrist's signed distance from the torso axis in the linkage's plane. With Eq. (5)
taken literally (R(x,θ3) then T(z,−b) T(y,c)) that distance is a·sin θ2 + c·cos(θ2+θ3) + b·sin(θ2+θ3)
= a·sin θ2 + l·cos(θ2 + θ3 − arctan(b/c)): the same expression with β = θ2 + θ3 − arctan(b/c).
The paper's Fig. 6 measures θ3 and the offset angle arctan(b/c) in the opposite sense; substituting
θ3 → −θ3, arctan(b/c) → −arctan(b/c) turns one β into the other.

On the 8-axis arm (hisar.arm) the upper-arm roll θu swings the forearm out of the linkage's plane, so
the wrist leaves it: in the frame after R(z,θ1), with s = c·cos θ3 + b·sin θ3 and h = c·sin θ3 − b·cos θ3
(the forearm's reach and drop in the plane of the elbow),

    x = −s·sin θu,   y = s·cos θu·cos θ2 − (h − a)·sin θ2,   ρ8 = √(x² + y²)                 (9')

and at θu = 0, x = 0 and y is Eq. (9)'s left side. There the 4-DOF linkage keeps its rank (θu moves
the wrist across the plane), but θ1 still cannot move the wrist, and the damper still holds it off:
the redundancy is for going around the axis, not through it. :func:`torso_axis_measure` gives the
arm's measure and its gradient; the 7-axis arm's are Eq. (9)'s, unchanged.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.geometry import Geometry
from hisar.jit import kernel


def eq10_beta(q: ArrayLike, g: Geometry) -> float:
    """β of Eq. (10) in this library's sign convention (see the module docstring)."""
    return float(q[1]) + float(q[2]) - math.atan2(g.b, g.c)


def eq9_measure(q: ArrayLike, g: Geometry) -> float:
    """a·sin θ2 + l·cos β (Eq. 9), m: the wrist's signed distance from the torso axis; 0 is singular."""
    if isinstance(q, np.ndarray) and q.dtype == np.float64:  # (every cycle: the compiled form)
        return _eq9(q, g.a, g.b, g.c)
    return g.a * math.sin(q[1]) + math.hypot(g.b, g.c) * math.cos(eq10_beta(q, g))


@kernel
def _eq9(q: NDArray[np.float64], a: float, b: float, c: float) -> float:
    """Eq. (9)'s measure, β = θ2 + θ3 − arctan(b/c) (Eq. 10 in this library's sense, eq10_beta)."""
    return a * math.sin(q[1]) + math.hypot(b, c) * math.cos(q[1] + q[2] - math.atan2(b, c))


def eq9_gradient(q: ArrayLike, g: Geometry) -> NDArray[np.float64]:
    """∂(Eq. 9 measure)/∂q, 7-vector: only θ2 and θ3 move the wrist towards or away from the axis."""
    l_sin_beta = math.hypot(g.b, g.c) * math.sin(eq10_beta(q, g))
    gradient = np.zeros(len(q))
    gradient[1] = g.a * math.cos(q[1]) - l_sin_beta
    gradient[2] = -l_sin_beta
    return gradient


def torso_axis_distance(wrist_position: ArrayLike) -> float:
    """The wrist centre's distance (m) from the torso axis, measured directly."""
    p = np.asarray(wrist_position, dtype=float)
    return float(np.hypot(p[0], p[1]))


def wrist_in_linkage_frame(q: ArrayLike, g: Geometry) -> tuple[float, float, NDArray[np.float64], NDArray[np.float64]]:
    """The 8-axis arm's wrist (x, y) of Eq. (9') in the frame after R(z,θ1), m, and their gradients ∂/∂q."""
    t2, tu, t3 = float(q[1]), float(q[2]), float(q[3])
    s2, c2, su, cu, s3, c3 = math.sin(t2), math.cos(t2), math.sin(tu), math.cos(tu), math.sin(t3), math.cos(t3)
    s = g.c * c3 + g.b * s3  # = ∂h/∂θ3
    h = g.c * s3 - g.b * c3
    ds = -g.c * s3 + g.b * c3  # ∂s/∂θ3
    dx, dy = np.zeros(len(q)), np.zeros(len(q))
    dx[2], dx[3] = -s * cu, -ds * su
    dy[1], dy[2], dy[3] = -s * cu * s2 - (h - g.a) * c2, -s * su * c2, ds * cu * c2 - s * s2
    return -s * su, s * cu * c2 - (h - g.a) * s2, dx, dy


def eq9_redundant(q: ArrayLike, g: Geometry) -> tuple[float, NDArray[np.float64]]:
    """ρ8 of Eq. (9') (the 8-axis arm's wrist distance from the torso axis, m) and ∂ρ8/∂q (8-vector)."""
    x, y, dx, dy = wrist_in_linkage_frame(q, g)
    rho = math.hypot(x, y)
    if rho == 0.0:  # on the axis the distance has no gradient
        return rho, np.zeros(len(q))
    return rho, (x * dx + y * dy) / rho


def torso_axis_measure(q: ArrayLike, g: Geometry) -> tuple[float, NDArray[np.float64]]:
    """The arm's signed singularity measure (m) and its gradient: Eq. (9) on the 7-axis arm, Eq. (9')
    (never negative) on the 8-axis one. Its magnitude is the wrist's distance from the torso axis."""
    if g.redundant:
        return eq9_redundant(q, g)
    return eq9_measure(q, g), eq9_gradient(q, g)


def singularity_distance(q: ArrayLike, g: Geometry) -> float:
    """The wrist's distance (m) from the torso axis, from the arm's closed form (Eq. 9 or 9')."""
    if g.redundant:
        return eq9_redundant(q, g)[0]
    return abs(eq9_measure(q, g))
