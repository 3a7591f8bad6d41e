"""Fulcrum tracking (Section 3.2, Fig. 3, Eqs. 7-8)."""

from __future__ import annotations

import numpy as np
import pytest

from hisar.estimator import REESTIMATE_DISTANCE, Axis, FulcrumEstimator, closest_point_between
from hisar.port import PortOptions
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


# -- the least-squares estimator (hisar.estimator.LeastSquaresEstimator) --------------------------


def _kinematics_on(point: np.ndarray, direction: np.ndarray, lam: float, wrist_offset: np.ndarray):
    """Kinematics whose instrument axis passes through ``point`` with {r} λ above it (only the poses)."""
    from hisar.robot import Kinematics

    d = direction / np.linalg.norm(direction)
    r = np.eye(4)
    r[:3, 2] = d
    r[:3, 3] = point + lam * d
    wrist = np.eye(4)
    wrist[:3, 3] = r[:3, 3] + wrist_offset
    return Kinematics(np.zeros(7), {"r": r, "wrist": wrist}, {})


def test_least_squares_finds_the_point_of_noisy_axes(rng):
    """Axes through a known fulcrum, each read with 0.1 mm and 0.2 mrad of noise: λ̂ within its error bound."""
    from hisar.estimator import LeastSquaresEstimator

    fulcrum, lam = np.array([0.0, 0.4, -0.8]), 0.2
    sigma_p, sigma_d = 1e-4, 2e-4
    errors = []
    est = None
    for k in range(400):
        angle = 0.08 * np.array([np.cos(k / 15), np.sin(k / 23)])  # the axis wanders ±4.6° about vertical
        d = np.array([angle[0], angle[1], 1.0])
        kin = _kinematics_on(fulcrum, d, lam, 0.25 * np.array([angle[0], angle[1], 0]) * 4)
        noisy = kin.poses["r"].copy()
        noisy[:3, 2] += rng.normal(0, sigma_d, 3)
        noisy[:3, 2] /= np.linalg.norm(noisy[:3, 2])
        noisy[:3, 3] += rng.normal(0, sigma_p, 3)
        kin = type(kin)(kin.q, {"r": noisy, "wrist": kin.poses["wrist"]}, {})
        if est is None:
            est = LeastSquaresEstimator(lam + 0.01, kin)  # starts 10 mm off
            continue
        update = est.update(kin)
        errors.append(update.lambda_hat - lam)
        np.testing.assert_allclose(update.point, kin.axis_point - update.lambda_hat * kin.axis_direction)
    assert est.reestimations > 50
    # An axis is ~ √(σ_p² + (λ σ_d)²) = 0.11 mm off the point; a memory of N_eff axes spread by an
    # angle φ locates it along the axis to ~0.11 mm / (φ √N_eff): for this path's φ ≈ 3° and N_eff ≥ 20,
    # 0.5 mm; 0.8 mm allows for where the path turns back and spreads less.
    settled = np.array(errors[100:])
    rms = float(np.sqrt(np.mean(settled**2)))
    assert rms <= 0.8e-3
    assert abs(float(np.mean(settled))) <= 0.2e-3  # unbiased
    assert np.linalg.norm(est.point - fulcrum) <= 1.5e-3


def test_least_squares_waits_for_the_axes_to_spread():
    """Parallel axes (the wrist translating the instrument) never pass the gate: λ̂ only follows sliding."""
    from hisar.estimator import LeastSquaresEstimator

    d = np.array([0.0, 0.3, 1.0])
    est = LeastSquaresEstimator(0.2, _kinematics_on(np.zeros(3), d, 0.2, np.zeros(3)))
    for k in range(1, 50):
        shift = np.array([0.002 * k, 0.0, 0.0])
        update = est.update(_kinematics_on(shift, d, 0.2 - 0.001 * k, shift))  # and sliding 1 mm per step in
        assert not update.reestimated
    assert est.point is None and est.degenerate_count > 0
    assert est.lambda_hat == pytest.approx(0.2 - 0.049, abs=1e-9)


def test_least_squares_restarts_when_the_fulcrum_moves():
    """Axes through one point, then through another 3 mm away: the sums restart and find the new one."""
    from hisar.estimator import LeastSquaresEstimator

    first, second = np.array([0.0, 0.0, 0.0]), np.array([0.003, 0.0, 0.0])
    kins = []
    for fulcrum in (first, second):
        for k in range(40):
            a = 0.1 * np.array([np.cos(k / 3), np.sin(k / 3)])
            kins.append(_kinematics_on(fulcrum, np.array([a[0], a[1], 1.0]), 0.2, np.array([a[0], a[1], 0.0])))
    est = LeastSquaresEstimator(0.2, kins[0])
    for kin in kins[1:40]:
        est.update(kin)
    np.testing.assert_allclose(est.point, first, atol=1e-9)
    for kin in kins[40:]:
        est.update(kin)
    assert est.restarts >= 1
    np.testing.assert_allclose(est.point, second, atol=1e-9)


def test_estimators_by_name_run_alongside_on_the_same_readings():
    from hisar.estimator import ESTIMATORS, LeastSquaresEstimator

    sim = Simulation(dt=0.002, lambda_error=0.010, estimator="least-squares", watch=tuple(ESTIMATORS))
    assert isinstance(sim.estimator, LeastSquaresEstimator)
    assert list(sim.watched) == ["two-line", "wall-model"]  # the driving one is not run twice
    pan = build_task(Mode.TRANSLATE_GAZE, [0.02 * sim.dt, 0.01 * sim.dt, 0, 0, 0, 0])
    for _ in range(1500):
        report = sim.step(pan)
    assert [name for name, _ in report.watched] == ["two-line", "wall-model"]
    for update in (report.estimator, *(other for _, other in report.watched)):
        assert update.name in ESTIMATORS
        assert abs(update.lambda_hat - report.plant.lambda_true) <= 0.5e-3  # all found the ideal port
        assert np.linalg.norm(update.point - sim.plant.port) <= 0.5e-3
    assert len(report.estimator.axes) > 1
    with pytest.raises(ValueError):
        Simulation(estimator="three-line")


def test_under_encoder_noise_least_squares_beats_the_two_line_method():
    """With 0.005° on every joint reading, the ideal port: Fig. 3's pair of axes 5 mm apart amplifies
    the noise and its sliding sum drifts; the least-squares point does neither."""
    noise = np.radians(0.005)
    rms = {}
    for name in ("two-line", "least-squares", "wall-model"):
        sim = Simulation(dt=0.002, estimator=name, encoder_noise=noise, noise_seed=1)
        errors = []
        for k in range(3000):  # a 6 s circle, 20 mm/s
            v = 0.02 * np.array([np.cos(k / 500 * np.pi), np.sin(k / 500 * np.pi)])
            report = sim.step(build_task(Mode.TRANSLATE_GAZE, [v[0] * sim.dt, v[1] * sim.dt, 0, 0, 0, 0]))
            if k >= 500:
                errors.append(report.estimator.lambda_hat - report.plant.lambda_true)
        rms[name] = float(np.sqrt(np.mean(np.square(errors))))
    assert rms["least-squares"] <= 0.6e-3
    assert rms["two-line"] >= 3 * rms["least-squares"]
    assert rms["wall-model"] <= 0.6e-3  # a fixed point is one of its walls (play 0)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def pan_square_under_the_compliant_wall(estimator: str, watched: str):  # type: ignore[no-untyped-def]
    """pan-square at 500 Hz under the compliant port with 0.005° of noise, ``estimator`` driving and
    ``watched`` alongside: the true λ, both estimates (one a cycle each), and the simulation."""
    import math

    from hisar.assets import assets_dir
    from hisar.script import ScriptRunner, load_script
    from hisar.teleop import Teleoperator

    rate = 500.0
    sim = Simulation(
        dt=1 / rate,
        estimator=estimator,
        watch=(watched,),
        port_options=PortOptions("compliant"),
        encoder_noise=math.radians(0.005),
    )
    teleop = Teleoperator(sim)
    runner = ScriptRunner(load_script(assets_dir() / "scripts" / "pan-square.script"), rate)
    lam, driving, alongside = [], [], []
    while not runner.finished:
        for command in runner.commands(teleop.cycle_index, teleop):
            teleop.submit(command)
        cycle = teleop.cycle().cycle_report
        lam.append(cycle.plant.lambda_true)
        driving.append(cycle.estimator.lambda_hat)
        alongside.append(cycle.watched[0][1].lambda_hat)
    return np.array(lam), np.array(driving), np.array(alongside), sim


def test_under_the_compliant_wall_the_loop_does_not_chatter_and_least_squares_beats_two_lines():
    """Issue 13's target is 0.5 mm RMS under the compliant port with 0.005° of noise; pan-square here.

    The joint-smoothness term smooths the controller's own steps (hisar.simulation): smoothing toward
    the applied step, which includes the wall's give at the passive wrist, made the arm and the wall
    chatter two-cycle (the true λ jumped 3.2 mm RMS a cycle; the mean of the last 5 cycles missed it by
    1.3 mm). Now the true λ moves smoothly: what is left of the error is the estimator's. The
    least-squares estimate is several times better than Fig. 3's pair of axes on the same readings,
    but not at the target: the wall-model estimator is (the next test).
    """
    lam, least_squares, two_line, _ = pan_square_under_the_compliant_wall("least-squares", "two-line")
    recent = np.array([lam[max(0, k - 4) : k + 1].mean() for k in range(len(lam))])  # causal, 5 cycles
    floor = rms(lam - recent)
    assert floor < 0.25e-3  # measured 0.12 mm: the true λ no longer jumps about within 10 ms
    assert rms(np.diff(lam)) < 0.2e-3  # measured 0.066 mm a cycle (3.2 mm while it chattered)
    error = rms(least_squares - lam)
    assert error <= 3.5e-3  # measured 2.7 mm
    assert rms(two_line - lam) >= 3 * error  # measured 10.8 mm


def test_under_the_compliant_wall_the_wall_model_meets_the_target_least_squares_misses():
    """Issue 13's target, 0.5 mm RMS under the compliant port with 0.005° of noise, on pan-square.

    The pivot sinks up to 10 mm along the wall's normal as the wall is pushed, and slides 1 mm in it:
    the axes alone cannot tell where along them (the least-squares point lags it by millimetres). The
    wall-model estimator runs the wall's motion from the readings under each hypothesis of its play
    and depth, and keeps the one whose axes meet best: its play and depth come out near the plant's
    (which it never reads), and its λ̂ meets the target while it drives the controller.
    """
    from hisar.estimator import WallModelEstimator

    options = PortOptions("compliant")
    lam, wall_model, least_squares, sim = pan_square_under_the_compliant_wall("wall-model", "least-squares")
    error = rms(wall_model - lam)
    assert error <= 0.5e-3  # measured 0.32 mm
    assert rms(least_squares - lam) >= 3 * error  # measured 2.64 mm, on the same readings
    est = sim.estimator
    assert isinstance(est, WallModelEstimator)
    assert abs(est.play - options.lateral_play) <= 0.3 * options.lateral_play  # the grid's 0.95 mm for 1 mm
    assert abs(est.depth - options.thickness) <= 2e-3
