"""The default geometry satisfies what DESIGN.md asks of the home pose and the demo workspace."""

from __future__ import annotations

import numpy as np
import pytest

from hisar.geometry import PASSIVE_JOINTS, Geometry
from hisar.plant import Plant
from hisar.simulation import Simulation
from hisar.singularity import torso_axis_distance
from hisar.tasks import Mode, build_task


def test_home_pose(robot, geometry):
    plant = Plant(robot, dt=0.002)
    poses = robot.forward(plant.q)
    assert plant.port_distance() <= 1e-12
    depth = geometry.scope_length - plant.lambda_true  # tip beyond the port along the shaft
    assert 0.080 <= depth <= 0.120
    assert torso_axis_distance(poses["wrist"][:3, 3]) >= 0.100
    passive = plant.q[list(PASSIVE_JOINTS)]
    assert np.all(np.abs(passive) < np.deg2rad(20))  # well inside the ±60° passive range


@pytest.mark.parametrize("mode", list(Mode))
def test_passive_angles_stay_inside_limits_over_the_demo_workspace(mode):
    """Drive each mode to the edges of a generous demo range and back; the wrist never hits its stops."""
    sim = Simulation(dt=0.01)
    g = sim.geometry
    speed = {Mode.TRANSLATE_GAZE: 0.04, Mode.ZOOM_GAZE: 0.03, Mode.ROTATE_VIEW: 0.8, Mode.PIVOT_GAZE: 0.5}[mode]
    for dof in mode.spec.dofs:
        for sign in (1.0, -1.0, -1.0, 1.0):  # out, back through home, out the other way, back
            for _ in range(100):  # 1 s at `speed` (m/s or rad/s)
                inc = np.zeros(6)
                inc[dof] = sign * speed * sim.dt
                report = sim.step(build_task(mode, inc))
                assert report.plant.status == "ok", report.plant.detail
                assert report.qp.ok, report.qp.detail
                q = report.q
                margin = np.deg2rad(5)
                assert np.all(q[3:5] > g.q_min[3:5] + margin) and np.all(q[3:5] < g.q_max[3:5] - margin)


def test_geometry_rejects_inconsistent_limits():
    with pytest.raises(ValueError):
        Geometry(q_min=np.zeros(7), q_max=np.zeros(7))
    with pytest.raises(ValueError):
        Geometry(v_max=-np.ones(7))
