"""The 8-axis arm of Section 5: its model is the Eq. (5) analogue, its Jacobians and Eq. (9') are right."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from test_jacobians import STEP, finite_difference_jacobian
from test_kinematics import _assert_same_urdf

from hisar.arm import HISAR7, HISAR8
from hisar.assets import asset
from hisar.eq5 import eq5_frames
from hisar.geometry import Geometry
from hisar.plant import Plant
from hisar.robot import Robot
from hisar.singularity import eq9_measure, eq9_redundant, singularity_distance, torso_axis_distance
from hisar.transforms import rot, trans
from hisar.urdf import build_urdf

G8 = Geometry.for_arm("hisar8")
ROBOT8 = Robot(G8)


def _q8(rng: np.random.Generator, spread: float = np.pi) -> np.ndarray:
    return rng.uniform(-spread, spread, 8)


def test_the_8_axis_geometry_is_the_7_axis_one_plus_the_upper_arm_roll():
    g7 = Geometry()
    assert G8.joint_names == HISAR8.joint_names and G8.n_joints == 8
    assert G8.joint_names[2] == "upper_arm_roll" and G8.passive_joints == (4, 5)
    keep = [0, 1, 3, 4, 5, 6, 7]  # the 7-axis joints in the 8-axis vector
    for name in ("q_min", "q_max", "v_max", "q_home"):
        np.testing.assert_array_equal(getattr(G8, name)[keep], getattr(g7, name))
    assert G8.q_min[2] < 0 < G8.q_max[2] and G8.q_home[2] == 0.0
    assert Geometry.for_arm("hisar7") == g7 and g7.arm_spec is HISAR7
    with pytest.raises(ValueError, match="8 entries"):
        Geometry(arm="hisar8")  # 7-vectors for an 8-joint arm
    with pytest.raises(ValueError, match="unknown arm"):
        Geometry.for_arm("hisar9")


def test_poses_equal_the_literal_product_with_the_upper_arm_roll(rng):
    """R(z,θ1) R(x,θ2) R(z,θu) T(z,-a) R(x,θ3) ... : hisar.eq5 and a hand-written product agree with pinocchio."""
    g = G8
    for _ in range(200):
        q = _q8(rng)
        poses, literal = ROBOT8.forward(q), eq5_frames(q, g)
        for name in ("wrist", "r", "c", "g"):
            np.testing.assert_allclose(poses[name], literal[name], atol=1e-12, rtol=0)
    q = np.array([0.3, -0.2, 0.45, 0.5, 0.1, -0.15, 0.7, -0.4])
    by_hand = (
        rot("z", q[0]) @ rot("x", q[1]) @ rot("z", q[2]) @ trans("z", -g.a) @ rot("x", q[3])
        @ trans("z", -g.b) @ trans("y", g.c) @ rot("x", q[4]) @ rot("y", q[5]) @ trans("y", g.d)
        @ trans("z", -g.e) @ rot("x", -(g.alpha - np.pi / 2)) @ trans("y", g.f) @ rot("z", q[6])
        @ g.r_T_c @ rot("z", q[7])
    )  # fmt: skip
    np.testing.assert_allclose(ROBOT8.forward(q)["c"], by_hand, atol=1e-12)


def test_with_the_roll_at_zero_the_8_axis_arm_is_the_7_axis_arm(robot, rng):
    for _ in range(50):
        q7 = rng.uniform(-np.pi, np.pi, 7)
        q8 = np.insert(q7, 2, 0.0)
        for name, pose in robot.forward(q7).items():
            np.testing.assert_allclose(ROBOT8.forward(q8)[name], pose, atol=1e-12)


def test_the_roll_turns_about_the_upper_arm_and_moves_the_wrist_out_of_the_linkage_plane():
    q = G8.q_home.copy()
    home_wrist = ROBOT8.forward(q)["wrist"][:3, 3]
    for roll in (0.3, -0.6, 1.2):
        q_rolled = q.copy()
        q_rolled[2] = roll
        wrist = ROBOT8.forward(q_rolled)["wrist"][:3, 3]
        # The elbow (on the roll axis) stays: the wrist keeps its distance from it and from the shoulder.
        elbow = (rot("x", q[1]) @ trans("z", -G8.a))[:3, 3]
        assert np.isclose(np.linalg.norm(wrist - elbow), np.hypot(G8.b, G8.c), atol=1e-12)
        assert np.isclose(np.linalg.norm(wrist), np.linalg.norm(home_wrist), atol=1e-12)
        assert abs(wrist[0]) > 0.05 * abs(roll)  # out of the θ1 = 0 linkage plane (x = 0)


@pytest.mark.parametrize("frame", ["r", "c", "g"])
def test_task_frame_jacobians_against_finite_differences(rng, frame):
    for _ in range(10):
        q = _q8(rng, 1.5)
        numeric = finite_difference_jacobian(lambda x: ROBOT8.forward(x)[frame], q)
        np.testing.assert_allclose(ROBOT8.kinematics(q).jacobians[frame], numeric, atol=1e-7)


def test_fulcrum_jacobian_against_finite_differences(rng):
    for lambda_ in (0.0, 0.15, 0.3):
        q = _q8(rng, 1.5)
        numeric = finite_difference_jacobian(lambda x, lam=lambda_: ROBOT8.kinematics(x).fulcrum_pose(lam), q)
        np.testing.assert_allclose(ROBOT8.kinematics(q).fulcrum_jacobian(lambda_), numeric, atol=1e-7)


def _wrist_fd(q: np.ndarray) -> np.ndarray:
    columns = []
    for i in range(4):
        dq = np.zeros(8)
        dq[i] = STEP
        columns.append((ROBOT8.forward(q + dq)["wrist"][:3, 3] - ROBOT8.forward(q - dq)["wrist"][:3, 3]) / (2 * STEP))
    return np.column_stack(columns)


def test_wrist_position_jacobian_is_the_4_dof_linkage(rng):
    q = _q8(rng, 1.5)
    J = ROBOT8.wrist_position_jacobian(q)
    assert J.shape == (3, 4)
    np.testing.assert_allclose(J, _wrist_fd(q), atol=1e-8)


def test_eq9_prime_is_the_measured_distance_and_reduces_to_eq9(rng, geometry):
    for _ in range(200):
        q = _q8(rng)
        rho, _ = eq9_redundant(q, G8)
        assert np.isclose(rho, torso_axis_distance(ROBOT8.forward(q)["wrist"][:3, 3]), atol=1e-12)
        assert singularity_distance(q, G8) == rho
        q[2] = 0.0
        assert np.isclose(eq9_redundant(q, G8)[0], abs(eq9_measure(np.delete(q, 2), geometry)), atol=1e-12)


def test_eq9_prime_gradient_against_finite_differences(rng):
    for _ in range(50):
        q = _q8(rng, 1.5)
        numeric = np.array(
            [(eq9_redundant(q + STEP * e, G8)[0] - eq9_redundant(q - STEP * e, G8)[0]) / (2 * STEP) for e in np.eye(8)]
        )
        np.testing.assert_allclose(eq9_redundant(q, G8)[1], numeric, atol=1e-8)


def test_on_the_torso_axis_only_the_redundant_linkage_keeps_its_rank(robot, geometry):
    """Eq. (9) makes the 3-axis linkage singular; θu restores the lost direction (Section 5)."""
    from scipy.optimize import brentq

    q7 = geometry.q_home.copy()
    q7[2] = brentq(lambda t: eq9_measure(np.r_[q7[:2], t, q7[3:]], geometry), q7[2] - 2.0, q7[2])
    assert torso_axis_distance(robot.forward(q7)["wrist"][:3, 3]) < 1e-12
    s7 = np.linalg.svd(robot.wrist_position_jacobian(q7), compute_uv=False)
    s8 = np.linalg.svd(ROBOT8.wrist_position_jacobian(np.insert(q7, 2, 0.0)), compute_uv=False)
    assert s7[-1] < 1e-12  # rank 2
    assert s8[-1] > 0.05  # m/rad: rank 3, θu moves the wrist across the linkage's plane


def test_shipped_8_axis_urdf_is_the_generated_one_and_loads_in_pinocchio(rng):
    _assert_same_urdf(ET.parse(asset("hisar8.urdf")).getroot(), ET.fromstring(build_urdf(G8)))
    model = pin.buildModelFromUrdf(str(asset("hisar8.urdf")))
    assert tuple(model.names[1:]) == HISAR8.joint_names
    np.testing.assert_array_equal(model.lowerPositionLimit, G8.q_min)
    data = model.createData()
    q = _q8(rng, 1.0)
    pin.framesForwardKinematics(model, data, q)
    np.testing.assert_allclose(data.oMf[model.getFrameId("camera")].homogeneous, eq5_frames(q, G8)["c"], atol=1e-12)


def test_the_plant_solves_the_passive_wrist_of_the_8_axis_arm():
    plant = Plant(ROBOT8, dt=0.002)
    assert plant.port_distance() < 1e-12
    dq = np.zeros(8)
    dq[2] = 0.3 * 0.002  # roll the upper arm: the passive wrist follows the port
    for _ in range(200):
        step = plant.step(dq)
        assert step.status == "ok" and step.port_distance < 1e-9
    assert plant.q[2] > 0.1 and abs(plant.q[5]) > 1e-3  # θu moved; θ5 (passive) complied
    assert plant.step(np.zeros(7)).status == "bad_command"


def test_the_scene_draws_the_8_axis_urdf_visuals_in_place(rng):
    from test_meshes import test_link_meshes_are_the_urdf_visuals_in_place

    from app.scene.meshes import link_meshes

    assert "upper_arm_distal" in link_meshes(ROBOT8.model, ROBOT8.urdf)  # the link behind the roll bearing
    test_link_meshes_are_the_urdf_visuals_in_place(ROBOT8, rng)


def test_the_status_panel_lists_the_arms_joints():
    from app.loop.rings import LoopStats
    from app.panel.status import status_markdown
    from hisar.simulation import Simulation
    from hisar.teleop import Teleoperator

    stats = LoopStats(0, 0, 500.0, 0.002, 0.002, 0.0, 1e-4, 1e-4, 1e-5, 1e-5)
    for geometry in (Geometry(), G8):
        report = Teleoperator(Simulation(geometry)).cycle()
        text = status_markdown(report, stats, geometry, 500.0, None, "")
        rows = [line for line in text.splitlines() if line.startswith("| θ")]
        assert [row.split()[1] for row in rows] == list(geometry.arm_spec.symbols)
        assert sum("*(passive)*" in row for row in rows) == 2
        assert ("θu upper_arm_roll" in text) == (geometry.n_joints == 8)
