"""HISAR's kinematic singularity (Section 5, Eqs. 9-10, Fig. 6).

When the wrist lies on the torso axis (θ1's axis, z of {b}), θ1 no longer moves it and wrist motion
perpendicular to the linkage's plane is impossible. The paper's condition is

    a·sin(θ2) + l·cos(β) = 0,   l = √(b² + c²),   β = θ2 − θ3 + arctan(b/c)      (9), (10)

Its left side is the wrist's signed distance from the torso axis in the linkage's plane. With Eq. (5)
taken literally (R(x,θ3) then T(z,−b) T(y,c)) that distance is a·sin θ2 + c·cos(θ2+θ3) + b·sin(θ2+θ3)
= a·sin θ2 + l·cos(θ2 + θ3 − arctan(b/c)): the same expression with β = θ2 + θ3 − arctan(b/c).
The paper's Fig. 6 measures θ3 and the offset angle arctan(b/c) in the opposite sense; substituting
θ3 → −θ3, arctan(b/c) → −arctan(b/c) turns one β into the other.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.geometry import Geometry


def eq10_beta(q: ArrayLike, g: Geometry) -> float:
    """β of Eq. (10) in this library's sign convention (see the module docstring)."""
    return float(q[1]) + float(q[2]) - math.atan2(g.b, g.c)


def eq9_measure(q: ArrayLike, g: Geometry) -> float:
    """a·sin θ2 + l·cos β (Eq. 9), m: the wrist's signed distance from the torso axis; 0 is singular."""
    return g.a * math.sin(q[1]) + math.hypot(g.b, g.c) * math.cos(eq10_beta(q, g))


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
