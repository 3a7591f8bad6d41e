"""Eqs. (9, 10): the paper's expression is the wrist's distance from the torso axis."""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from hisar.singularity import eq9_measure, torso_axis_distance


def test_eq9_equals_the_measured_distance(robot, geometry, rng):
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 7)
        measured = torso_axis_distance(robot.forward(q)["wrist"][:3, 3])
        assert np.isclose(abs(eq9_measure(q, geometry)), measured, atol=1e-12)


def test_paper_sign_convention_maps_onto_ours(geometry, rng):
    """a sinθ2 + l cos(θ2 − θ3' + γ') with θ3' = −θ3, γ' = −arctan(b/c) is our Eq. (9)."""
    g = geometry
    l = np.hypot(g.b, g.c)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 7)
        paper = g.a * np.sin(q[1]) + l * np.cos(q[1] - (-q[2]) + (-np.arctan(g.b / g.c)))
        assert np.isclose(paper, eq9_measure(q, g), atol=1e-12)


def test_wrist_jacobian_loses_rank_at_the_singularity(robot, geometry):
    q = geometry.q_home.copy()
    # Find θ3 at which Eq. (9) vanishes, with θ2 kept at home.
    theta3 = brentq(lambda t: eq9_measure(np.r_[q[:2], t, q[3:]], geometry), q[2] - 2.0, q[2])
    q[2] = theta3
    assert torso_axis_distance(robot.forward(q)["wrist"][:3, 3]) < 1e-12
    s = np.linalg.svd(robot.wrist_position_jacobian(q), compute_uv=False)
    assert s[-1] < 1e-12 * s[0]
    # Away from it the linkage has full rank, and the smallest singular value grows with the distance.
    far = geometry.q_home
    s_far = np.linalg.svd(robot.wrist_position_jacobian(far), compute_uv=False)
    assert s_far[-1] > 0.1
    assert np.isclose(s_far[-1], min(torso_axis_distance(robot.forward(far)["wrist"][:3, 3]), s_far[-1]))
