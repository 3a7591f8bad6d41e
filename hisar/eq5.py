"""Eq. (5), literally: HISAR's forward kinematics as a product of elementary transforms.

This is the reference the pinocchio model (built from the URDF in ``assets/``) is tested against;
the controller itself uses :class:`hisar.robot.Robot`. The 8-axis arm's product (hisar.arm) has the
upper-arm roll R(z,θu) between R(x,θ2) and T(z,-a).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hisar.geometry import Geometry
from hisar.transforms import Mat, rot, trans


def eq5_frames(q: ArrayLike, g: Geometry) -> dict[str, Mat]:
    """The named frames of Eq. (5) in {b}: ``wrist`` after T(y,c), ``r`` after R(z,θ6),
    ``c`` = ᵇT_e after rTc R(z,θ7), and the gaze frame ``g``. On the 8-axis arm q = (θ1, θ2, θu, θ3, ..., θ7)."""
    q = np.asarray(q, dtype=float)
    if g.arm_spec.redundant:
        t1, t2, tu, t3, t4, t5, t6, t7 = q
        shoulder = rot("z", t1) @ rot("x", t2) @ rot("z", tu)  # θu: torsion along the upper arm (Section 5)
    else:
        t1, t2, t3, t4, t5, t6, t7 = q
        shoulder = rot("z", t1) @ rot("x", t2)
    wrist = shoulder @ trans("z", -g.a) @ rot("x", t3) @ trans("z", -g.b) @ trans("y", g.c)
    r = (
        wrist
        @ rot("x", t4)
        @ rot("y", t5)
        @ trans("y", g.d)
        @ trans("z", -g.e)
        @ rot("x", -g.alpha_prime)
        @ trans("y", g.f)
        @ rot("z", t6)
    )
    c = r @ g.r_T_c @ rot("z", t7)
    return {"wrist": wrist, "r": r, "c": c, "g": c @ g.c_T_g}


def eq5(q: ArrayLike, g: Geometry) -> Mat:
    """ᵇT_e of Eq. (5)."""
    return eq5_frames(q, g)["c"]
