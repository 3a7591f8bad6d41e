"""The passive wrist complies with the port exactly, whatever the active joints are told."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hisar.geometry import ACTIVE_JOINTS, PASSIVE_JOINTS, Geometry
from hisar.plant import NO_PASSIVE_SOLUTION, PASSIVE_LIMIT, SCOPE_OUT_OF_PORT, PassiveWristError, Plant
from hisar.robot import Robot

ROBOT = Robot()
DT = 0.002

commands = st.lists(
    st.lists(st.floats(-3e-3, 3e-3, allow_nan=False), min_size=7, max_size=7),
    min_size=1,
    max_size=300,
)


@settings(max_examples=60, deadline=None)
@given(commands)
def test_port_distance_stays_below_a_nanometre(sequence):
    plant = Plant(ROBOT, dt=DT)
    for dq in sequence:
        before = plant.q
        step = plant.step(np.array(dq))
        assert step.port_distance <= 1e-9
        if step.status == "ok":
            assert plant.port_distance() <= 1e-9
            # Active joints move within their velocity limits.
            moved = np.abs(step.q - before)[list(ACTIVE_JOINTS)]
            assert np.all(moved <= ROBOT.geometry.v_max[list(ACTIVE_JOINTS)] * DT * (1 + 1e-12))
        else:
            np.testing.assert_array_equal(plant.q, before)  # a refused step changes nothing
        assert np.all(plant.q >= ROBOT.q_min) and np.all(plant.q <= ROBOT.q_max)


@pytest.mark.parametrize("arm", ["hisar7", "hisar8"])
def test_the_closed_form_wrist_agrees_with_the_urdf_model(arm: str) -> None:
    """The plant solves the passive wrist in Eq. (5)'s closed form, without pinocchio: along a random
    walk the port distance it reports and the one pinocchio measures on the URDF's chain agree."""
    geometry = Geometry.for_arm(arm)
    plant = Plant(Robot(geometry), dt=DT)
    rng = np.random.default_rng(5)
    moved = 0
    for _ in range(300):
        step = plant.step(rng.normal(0.0, 1e-3, geometry.n_joints))
        if step.status != "ok":
            continue
        moved += 1
        measured = plant.port_distance()  # the pivot off the instrument axis of the URDF's {r}
        assert measured < 1e-9 and step.port_distance < 1e-9
        assert abs(measured - step.port_distance) < 1e-10
    assert moved > 200


def test_passive_entries_of_a_command_are_ignored():
    plant = Plant(ROBOT, dt=DT)
    q0 = plant.q
    step = plant.step(np.array([0, 0, 0, 0.5, -0.5, 0, 0]))
    assert step.status == "ok"
    np.testing.assert_allclose(step.q, q0, atol=1e-15)


def test_over_speed_commands_are_scaled_keeping_direction():
    plant = Plant(ROBOT, dt=DT)
    q0 = plant.q
    command = np.array([1.0, 0.5, 0, 0, 0, 0, 0])
    step = plant.step(command)
    assert step.scaled
    moved = step.q - q0
    assert np.isclose(moved[0], ROBOT.geometry.v_max[0] * DT)
    assert np.isclose(moved[1] / moved[0], 0.5)


def test_the_passive_wrist_is_the_inverted_pendulum():
    """Moving the wrist one way swings the tip the other way about the port (motion inversion)."""
    plant = Plant(ROBOT, dt=1.0)
    tip0 = ROBOT.forward(plant.q)["c"][:3, 3]
    wrist0 = ROBOT.forward(plant.q)["wrist"][:3, 3]
    plant.step(np.array([0.02, 0, 0, 0, 0, 0, 0]))  # torso: the wrist moves sideways
    poses = ROBOT.forward(plant.q)
    wrist_motion = poses["wrist"][:3, 3] - wrist0
    tip_motion = poses["c"][:3, 3] - tip0
    assert wrist_motion @ tip_motion < 0


def test_passive_limit_is_reported_and_refused():
    limit = np.deg2rad(15)
    g = Geometry(
        q_min=np.r_[ROBOT.q_min[:3], -limit, -limit, ROBOT.q_min[5:]],
        q_max=np.r_[ROBOT.q_max[:3], limit, limit, ROBOT.q_max[5:]],
    )
    plant = Plant(Robot(g), dt=1.0)
    before = plant.q
    for _ in range(200):  # swing the torso: θ5 grows until it reaches its stop
        last = plant.q
        step = plant.step(np.array([0.01, 0, 0, 0, 0, 0, 0]))
        if step.status != "ok":
            break
    assert step.status == PASSIVE_LIMIT
    assert "passive limits" in step.detail
    assert np.all(np.abs(plant.q[list(PASSIVE_JOINTS)]) <= limit)
    np.testing.assert_array_equal(plant.q, last)
    assert not np.array_equal(plant.q, before)


def test_scope_leaving_the_port_is_reported():
    plant = Plant(ROBOT, dt=1.0)
    for _ in range(300):  # swinging the torso far pulls the scope out along its axis
        step = plant.step(np.array([0.01, 0, 0, 0, 0, 0, 0]))
        if step.status != "ok":
            break
    assert step.status == SCOPE_OUT_OF_PORT
    assert plant.lambda_true <= ROBOT.geometry.scope_length


def test_unreachable_port_is_reported():
    plant = Plant(ROBOT, dt=DT)
    solution = plant.solve_passive(plant.q, reference=(0.0, 0.0))
    assert solution.status == "ok"
    wrist = ROBOT.forward(plant.q)["wrist"][:3, 3]
    with pytest.raises(PassiveWristError) as error:
        Plant(ROBOT, dt=DT, port=wrist + np.array([0, 0, -0.02]))  # closer than the axis passes the wrist
    assert error.value.status == NO_PASSIVE_SOLUTION


def test_non_finite_commands_are_refused():
    plant = Plant(ROBOT, dt=DT)
    before = plant.q
    for bad in (np.full(7, np.nan), np.array([np.inf, 0, 0, 0, 0, 0, 0]), np.zeros(3)):
        step = plant.step(bad)
        assert step.status == "bad_command"
        np.testing.assert_array_equal(plant.q, before)
