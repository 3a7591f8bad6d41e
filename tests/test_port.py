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
    rest, play, h = sim.plant.port, COMPLIANT.lateral_play, COMPLIANT.half_thickness
    moved_most = 0.0
    for report in _square(sim):
        assert report.plant.status == "ok"
        pivot = report.plant.pivot
        offset = pivot - rest
        axial = float(offset @ WALL_NORMAL)
        assert abs(axial) <= h + 1e-12  # within the wall's thickness
        # Sideways within the play, plus what riding ±h along the (tilted) axis adds in the wall's plane.
        d = report.kinematics_after.axis_direction
        tilt = np.linalg.norm(d - (d @ WALL_NORMAL) * WALL_NORMAL) / abs(d @ WALL_NORMAL)
        assert np.linalg.norm(offset - axial * WALL_NORMAL) <= play + 2 * h * tilt + 1e-9
        # The plant still puts the instrument through it: the displaced pivot, not the rest port.
        assert report.plant.port_distance <= 1e-9
        assert sim.plant.port_distance() <= 1e-9
        # λ is the distance from {r} to that pivot along the axis (Eq. 7).
        r = report.kinematics_after.axis_point
        np.testing.assert_allclose(r - report.plant.lambda_true * d, pivot, atol=1e-9)
        # The force on the wall is its spring's: k times the lateral displacement.
        np.testing.assert_allclose(report.plant.wall_force, COMPLIANT.stiffness * sim.plant.port_model.wall.lateral)
        moved_most = max(moved_most, float(np.linalg.norm(offset)))
    assert moved_most >= 0.5 * play  # the wall did give: this is not the ideal port in disguise


def test_the_wall_gives_until_the_wrist_slips_and_then_holds():
    """Pushed one way the wall follows to its play (slip_force / k) and stays there; at rest it stays put."""
    sim = Simulation(dt=0.002, port_options=COMPLIANT)
    for _ in range(500):
        report = sim.step(_pan(sim, 0.025, 0))
    force = float(np.linalg.norm(report.plant.wall_force))
    assert force == pytest.approx(COMPLIANT.slip_force, rel=0.05)  # saturated: the wrist's friction gave
    held = sim.plant.pivot.copy()
    for _ in range(100):
        report = sim.step(None)
    np.testing.assert_allclose(sim.plant.pivot, held, rtol=0, atol=1e-12)  # friction holds it at rest
    # Pushed back, it crosses to the other side of its play.
    for _ in range(800):
        report = sim.step(_pan(sim, -0.025, 0))
    lateral = sim.plant.port_model.wall.lateral
    assert np.linalg.norm(lateral) == pytest.approx(COMPLIANT.lateral_play, rel=0.05)
    assert float(lateral @ (held - sim.plant.port)) < 0


def test_zooming_drags_the_pivot_through_the_wall_until_a_surface():
    """Sliding in, the trocar drags the pivot inwards, λ unchanged, until the wall's inner surface."""
    sim = Simulation(dt=0.002, port_options=COMPLIANT)
    lam0 = sim.plant.lambda_true
    zoom_in = build_task(Mode.ZOOM_GAZE, [0, 0, 0.02 * sim.dt, 0, 0, 0])
    for _ in range(100):  # 4 mm in
        report = sim.step(zoom_in)
    ridden = float((sim.plant.pivot - sim.plant.port) @ WALL_NORMAL)
    assert -COMPLIANT.half_thickness < ridden < -1e-3  # it rides along with the instrument...
    assert sim.plant.lambda_true == pytest.approx(lam0, abs=1e-4)  # ... so {r} keeps its distance to it
    for _ in range(500):  # 20 mm more
        report = sim.step(zoom_in)
    assert float((sim.plant.pivot - sim.plant.port) @ WALL_NORMAL) == pytest.approx(-COMPLIANT.half_thickness)
    assert sim.plant.lambda_true < lam0 - 0.01  # beyond the surface the instrument slides through
    assert report.plant.port_distance <= 1e-9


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
