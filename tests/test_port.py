"""The non-ideal port (hisar.port) and the encoder noise: what the plant does, what the controller reads."""

from __future__ import annotations

import numpy as np
import pytest

from hisar.port import WALL_NORMAL, PortOptions
from hisar.simulation import Simulation
from hisar.tasks import Mode, build_task

COMPLIANT = PortOptions("compliant")


def _pan(sim: Simulation, vx: float, vy: float):  # type: ignore[no-untyped-def]
    return build_task(Mode.TRANSLATE_GAZE, [vx * sim.dt, vy * sim.dt, 0, 0, 0, 0])


def _square(sim: Simulation, cycles: int = 300):  # type: ignore[no-untyped-def]
    """A pan around a square (25 mm/s), then zoom in and out: every push the wall can get."""
    for vx, vy in ((0.025, 0), (0, 0.025), (-0.025, 0), (0, -0.025)):
        for _ in range(cycles):
            yield sim.step(_pan(sim, vx, vy))
    for v in (0.02, -0.02):
        for _ in range(cycles):
            yield sim.step(build_task(Mode.ZOOM_GAZE, [0, 0, v * sim.dt, 0, 0, 0]))


def test_the_compliant_pivot_stays_in_the_wall_and_the_axis_passes_through_it():
    sim = Simulation(dt=0.002, port_options=COMPLIANT)
    rest, play, depth = sim.plant.port, COMPLIANT.lateral_play, COMPLIANT.thickness
    moved_most = 0.0
    for report in _square(sim):
        assert report.plant.status == "ok"
        pivot = report.plant.pivot
        offset = pivot - rest
        axial = float(offset @ WALL_NORMAL)
        lateral = offset - axial * WALL_NORMAL
        # Sideways within the play; through the thickness as deep as the push is strong.
        assert np.linalg.norm(lateral) <= play * (1 + 1e-12)
        assert -depth * (1 + 1e-12) <= axial <= 0.0
        assert axial == pytest.approx(-depth * np.linalg.norm(lateral) / play, abs=1e-12)
        # The plant still puts the instrument through it: the displaced pivot, not the rest port.
        assert report.plant.port_distance <= 1e-9
        assert sim.plant.port_distance() <= 1e-9
        # λ is the distance from {r} to that pivot along the axis (Eq. 7).
        d = report.kinematics_after.axis_direction
        r = report.kinematics_after.axis_point
        np.testing.assert_allclose(r - report.plant.lambda_true * d, pivot, atol=1e-9)
        # The force on the wall is its spring's: k times the lateral displacement.
        np.testing.assert_allclose(report.plant.wall_force, COMPLIANT.stiffness * lateral, atol=1e-12)
        moved_most = max(moved_most, float(np.linalg.norm(offset)))
    assert moved_most >= 0.5 * depth  # the wall did give: this is not the ideal port in disguise


def test_the_wall_gives_until_the_wrist_slips_and_then_holds():
    """Pushed one way the wall follows to its play (slip_force / k) and stays there; at rest it stays put."""
    sim = Simulation(dt=0.002, port_options=COMPLIANT)
    for _ in range(500):
        report = sim.step(_pan(sim, 0.025, 0))
    force = float(np.linalg.norm(report.plant.wall_force))
    assert force == pytest.approx(COMPLIANT.slip_force, rel=1e-9)  # saturated: the wrist's friction gave
    held = sim.plant.pivot.copy()
    for _ in range(100):
        report = sim.step(None)
    np.testing.assert_allclose(sim.plant.pivot, held, rtol=0, atol=1e-12)  # friction holds it at rest
    # Pushed back, it crosses to the other side of its play.
    for _ in range(800):
        report = sim.step(_pan(sim, -0.025, 0))
    lateral = sim.plant.port_model.wall.lateral
    assert np.linalg.norm(lateral) == pytest.approx(COMPLIANT.lateral_play, rel=1e-9)
    assert float(lateral @ (held - sim.plant.port)) < 0


def test_sliding_through_the_trocar_does_not_drag_the_wall(rng):
    """Only the carried point's motion across the axis pushes the wall; along it, the instrument slides."""
    from hisar.port import CompliantPort

    port = CompliantPort(np.array([0.0, 0.4, -0.8]), COMPLIANT)
    d = np.array([0.0, 0.34, 0.94]) / np.linalg.norm([0.0, 0.34, 0.94])
    for _ in range(20):
        slid = port.pushed_to(port.pivot + rng.normal(0, 0.02) * d, d)
        np.testing.assert_allclose(slid.lateral, port.wall.lateral, atol=1e-15)
        assert slid.axial == pytest.approx(port.wall.axial, abs=1e-15)
    across = np.cross(d, [1.0, 0.0, 0.0])  # in the plane of the axis and the normal: tilted from the wall
    pushed = port.pushed_to(port.pivot + 0.2 * COMPLIANT.lateral_play * across, d)
    plane = across - (across @ WALL_NORMAL) * WALL_NORMAL  # the wall feels the push's part in its plane
    np.testing.assert_allclose(pushed.lateral, 0.2 * COMPLIANT.lateral_play * plane, atol=1e-15)
    assert pushed.axial == pytest.approx(-COMPLIANT.thickness * np.linalg.norm(plane) * 0.2)


def test_the_ideal_port_is_a_fixed_point():
    sim = Simulation(dt=0.002)
    port = sim.plant.port.copy()
    for report in _square(sim, cycles=100):
        np.testing.assert_array_equal(report.plant.pivot, port)
        assert not np.any(report.plant.wall_force)


def test_encoder_noise_is_on_the_readings_never_on_the_plant():
    sigma = np.radians(0.01)
    sim = Simulation(dt=0.002, encoder_noise=sigma, noise_seed=3)
    errors = []
    for report in _square(sim, cycles=100):
        errors.append(report.kinematics_after.q - report.plant.q)
        assert report.plant.port_distance <= 1e-9  # the true state is exact
        # The plant's true state is the passive solution through the port; the reading is not.
        assert sim.plant.port_distance(report.kinematics_after.q) > 0
    errors = np.array(errors)
    assert np.std(errors) == pytest.approx(sigma, rel=0.1)
    assert abs(np.mean(errors)) < 5 * sigma / np.sqrt(errors.size)
    # The same seed, the same readings: a noisy run is still deterministic.
    again = Simulation(dt=0.002, encoder_noise=sigma, noise_seed=3)
    first = next(_square(again, cycles=1))
    np.testing.assert_array_equal(first.kinematics_after.q - first.plant.q, errors[0])


def test_options_are_checked():
    with pytest.raises(ValueError):
        PortOptions("rubber")
    with pytest.raises(ValueError):
        PortOptions("compliant", stiffness=0.0)
    with pytest.raises(ValueError):
        Simulation(encoder_noise=float("nan"))
