"""Fulcrum tracking (Section 3.2, Fig. 3, Eqs. 7-8)."""

from __future__ import annotations

import numpy as np

from hisar.estimator import REESTIMATE_DISTANCE, Axis, FulcrumEstimator, closest_point_between
from hisar.simulation import Simulation
from hisar.tasks import Mode, build_task


def test_closest_point_of_two_skew_lines():
    a = Axis(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    b = Axis(np.array([0.0, 0.0, 2.0]), np.array([0.0, 1.0, 0.0]))
    p, sine = closest_point_between(a, b)
    np.testing.assert_allclose(p, [0, 0, 1.0])  # midway along the common perpendicular
    assert np.isclose(sine, 1.0)


def test_closest_point_of_intersecting_lines(rng):
    x = rng.normal(size=3)
    d1, d2 = rng.normal(size=3), rng.normal(size=3)
    a = Axis(x - 0.3 * d1 / np.linalg.norm(d1), d1 / np.linalg.norm(d1))
    b = Axis(x + 0.7 * d2 / np.linalg.norm(d2), d2 / np.linalg.norm(d2))
    p, _ = closest_point_between(a, b)
    np.testing.assert_allclose(p, x, atol=1e-12)


def test_parallel_lines_are_degenerate():
    a = Axis(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    b = Axis(np.array([0.01, 0, 0]), np.array([0.0, 1e-5, 1.0]) / np.linalg.norm([0.0, 1e-5, 1.0]))
    assert closest_point_between(a, b) is None


def test_estimate_converges_from_20mm_off_during_an_ordinary_pan():
    sim = Simulation(dt=0.002, lambda_error=0.020)
    assert abs(sim.estimator.lambda_hat - sim.plant.lambda_true) >= 0.0199
    pan = build_task(Mode.TRANSLATE_GAZE, [0.02 * sim.dt, 0.01 * sim.dt, 0, 0, 0, 0])  # 22 mm/s diagonal pan
    errors = []
    for _ in range(2000):  # 4 s
        report = sim.step(pan)
        assert report.qp.ok and report.plant.status == "ok"
        errors.append(abs(sim.estimator.lambda_hat - sim.plant.lambda_true))
    assert sim.estimator.reestimations >= 1
    assert errors[-1] <= 0.5e-3
    assert max(errors[-200:]) <= 0.5e-3  # and stays there
    # The estimated fulcrum point is the true port.
    kin = sim.kinematics()
    assert np.linalg.norm(sim.estimator.fulcrum_point(kin) - sim.plant.port) <= 0.5e-3


def test_reestimation_waits_for_5mm_of_orthogonal_wrist_motion():
    sim = Simulation(dt=0.002, lambda_error=0.010)
    wrist0 = sim.kinematics().poses["wrist"][:3, 3]
    pan = build_task(Mode.TRANSLATE_GAZE, [0.01 * sim.dt, 0, 0, 0, 0, 0])
    while sim.estimator.reestimations == 0:
        sim.step(pan)
        kin = sim.kinematics()
        moved = kin.poses["wrist"][:3, 3] - wrist0
        axis = kin.axis_direction
        orthogonal = np.linalg.norm(moved - (moved @ axis) * axis)
        if sim.estimator.reestimations == 0:
            assert orthogonal < REESTIMATE_DISTANCE
    assert orthogonal >= REESTIMATE_DISTANCE


def test_zooming_keeps_the_estimate_with_the_sliding_instrument():
    """Pure insertion never re-estimates (the axis barely turns), yet λ̂ follows λ."""
    sim = Simulation(dt=0.002)
    zoom = build_task(Mode.ZOOM_GAZE, [0, 0, 0.02 * sim.dt, 0, 0, 0])
    lambda0 = sim.plant.lambda_true
    for _ in range(500):  # 20 mm in
        sim.step(zoom)
    assert sim.plant.lambda_true - lambda0 < -0.010  # the instrument went in by > 10 mm
    assert abs(sim.estimator.lambda_hat - sim.plant.lambda_true) <= 0.5e-3


def test_degenerate_intersection_keeps_the_last_estimate(robot, geometry):
    kin = robot.kinematics(Simulation().plant.q)
    estimator = FulcrumEstimator(0.25, kin)
    # Translate the whole instrument 10 mm sideways without turning it: parallel axes.
    shifted_poses = {k: v.copy() for k, v in kin.poses.items()}
    shift = 0.01 * kin.poses["r"][:3, 0]
    for pose in shifted_poses.values():
        pose[:3, 3] += shift
    shifted = type(kin)(kin.q, shifted_poses, kin.jacobians)
    update = estimator.update(shifted)
    assert update.degenerate and not update.reestimated
    assert update.lambda_hat == 0.25
