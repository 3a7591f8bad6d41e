"""Task-frame Jacobians (the paper's ᶠJ, pinocchio LOCAL) against finite differences of the poses."""

from __future__ import annotations

import numpy as np
import pytest

from hisar.transforms import inverse, pose_displacement

STEP = 1e-6


def finite_difference_jacobian(pose_of, q: np.ndarray) -> np.ndarray:
    """Central differences of the body-frame displacement, column by column."""
    J = np.zeros((6, q.size))
    T0 = pose_of(q)
    for i in range(q.size):
        dq = np.zeros_like(q)
        dq[i] = STEP
        plus = pose_displacement(T0, pose_of(q + dq))
        minus = pose_displacement(T0, pose_of(q - dq))
        J[:, i] = (plus - minus) / (2 * STEP)
    return J


@pytest.mark.parametrize("frame", ["r", "c", "g"])
def test_task_frame_jacobians(robot, rng, frame):
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, 7)
        numeric = finite_difference_jacobian(lambda x: robot.forward(x)[frame], q)
        analytic = robot.kinematics(q).jacobians[frame]
        np.testing.assert_allclose(analytic, numeric, atol=1e-7)
        np.testing.assert_allclose(robot.jacobian(q, frame), analytic, atol=1e-14)


def test_fulcrum_frame_jacobian(robot, rng):
    for lambda_ in (0.0, 0.12, 0.2, 0.35):
        q = rng.uniform(-1.5, 1.5, 7)
        numeric = finite_difference_jacobian(lambda x, lam=lambda_: robot.kinematics(x).fulcrum_pose(lam), q)
        np.testing.assert_allclose(robot.kinematics(q).fulcrum_jacobian(lambda_), numeric, atol=1e-7)


def test_fulcrum_frame_is_eq7(robot, rng):
    q = rng.uniform(-1, 1, 7)
    kin = robot.kinematics(q)
    T_f = kin.fulcrum_pose(0.2)
    offset = inverse(kin.poses["r"]) @ T_f
    np.testing.assert_allclose(offset[:3, :3], np.eye(3), atol=1e-14)  # orientation of {r}
    np.testing.assert_allclose(offset[:3, 3], [0, 0, -0.2], atol=1e-14)  # T(z, -λ)


def test_wrist_position_jacobian(robot, rng):
    q = rng.uniform(-1.5, 1.5, 7)
    numeric = np.zeros((3, 3))
    for i in range(3):
        dq = np.zeros(7)
        dq[i] = STEP
        numeric[:, i] = (robot.forward(q + dq)["wrist"][:3, 3] - robot.forward(q - dq)["wrist"][:3, 3]) / (2 * STEP)
    np.testing.assert_allclose(robot.wrist_position_jacobian(q), numeric, atol=1e-8)


def test_pose_displacement_is_the_relative_pose_in_the_first_frame(rng) -> None:
    """The written-out scalar form equals R0ᵀ(p1 − p0) and the rotation vector w with exp(w) = R0ᵀ R1."""
    from hisar.transforms import make_pose, rotation_from_vector

    for _ in range(200):
        w0, w1 = rng.normal(size=3), rng.normal(size=3) * rng.choice([1e-8, 0.3, 3.0])
        T0 = make_pose(rotation_from_vector(w0), rng.normal(size=3))
        T1 = make_pose(T0[:3, :3] @ rotation_from_vector(w1), rng.normal(size=3))
        d = pose_displacement(T0, T1)
        np.testing.assert_allclose(d[:3], T0[:3, :3].T @ (T1[:3, 3] - T0[:3, 3]), atol=1e-12)
        np.testing.assert_allclose(rotation_from_vector(d[3:]), T0[:3, :3].T @ T1[:3, :3], atol=1e-9)
        assert np.linalg.norm(d[3:]) <= np.pi + 1e-12


def test_off_axis_distance_is_the_norm_of_the_orthogonal_part(rng) -> None:
    """The scalar form (plant's port distance, estimator's trigger) against the projection with numpy."""
    from hisar.transforms import off_axis_distance

    for _ in range(200):
        v, u = rng.normal(size=3) * rng.choice([1e-6, 1.0, 1e3]), rng.normal(size=3)
        u /= np.linalg.norm(u)
        expected = np.linalg.norm(v - (v @ u) * u)
        assert off_axis_distance(v.tolist(), u.tolist()) == pytest.approx(expected, rel=1e-9, abs=1e-15)
        assert off_axis_distance((3.0 * u).tolist(), u.tolist()) < 1e-14  # on the axis: rounding only
