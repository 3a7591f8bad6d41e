"""Section 2's controller on HISAR: Eq. (6) holds, limits hold, failures are statuses."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hisar.control import ControlContext, Controller, FulcrumConstraint, JointLimits, TaskFrameObjective
from hisar.control.constraints import FULCRUM_EPSILON
from hisar.control.controller import QP_INFEASIBLE, QP_NON_FINITE
from hisar.control.tableau import CONSTRAINT
from hisar.geometry import Geometry
from hisar.simulation import Simulation
from hisar.tasks import TELEOP_SMOOTHING, H, L, Mode, build_task

increments = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=6, max_size=6)


def scaled_increment(mode: Mode, raw: list[float], dt: float) -> np.ndarray:
    """A random increment in the mode's DOF, up to 50 mm/s or 1 rad/s."""
    inc = np.zeros(6)
    for dof in mode.spec.dofs:
        inc[dof] = raw[dof] * (0.05 if dof < 3 else 1.0) * dt
    return inc


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(list(Mode)), st.lists(increments, min_size=5, max_size=60), st.floats(-0.02, 0.02))
def test_fulcrum_constraint_holds_every_step(mode, sequence, lambda_error):
    sim = Simulation(dt=0.01, lambda_error=lambda_error)
    for raw in sequence:
        report = sim.step(build_task(mode, scaled_increment(mode, raw, sim.dt)))
        assert report.qp.ok, report.qp.detail
        J_f = report.kinematics.fulcrum_jacobian(report.context.lambda_hat)
        xy = J_f[:2] @ report.qp.dq
        assert np.linalg.norm(xy) <= FULCRUM_EPSILON  # Eq. (6), ‖·‖ ≤ 1e-7 m
        assert report.plant.port_distance <= 1e-9


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(list(Mode)), st.lists(increments, min_size=5, max_size=40))
def test_commanded_dq_never_exceeds_joint_or_velocity_limits(mode, sequence):
    """Start right at the joint limits of a narrowed geometry, so that the limits are active."""
    base = Geometry()
    q_home = Simulation(dt=0.01).plant.q
    width = np.deg2rad([3, 3, 3, 60, 60, 3, 3])
    geometry = Geometry(
        q_min=q_home - width * np.array([0, 1, 1, 1, 1, 0, 1]), q_max=q_home + width * np.array([1, 0, 1, 1, 1, 1, 0])
    )
    sim = Simulation(geometry=geometry, dt=0.01)
    for raw in sequence:
        q = sim.plant.q
        report = sim.step(build_task(mode, 20 * scaled_increment(mode, raw, sim.dt)))
        dq = report.qp.dq
        assert np.all(q + dq >= geometry.q_min - 1e-9) and np.all(q + dq <= geometry.q_max + 1e-9)
        assert np.all(np.abs(dq) <= base.v_max * sim.dt + 1e-9)


def test_rotate_view_is_done_by_theta7(robot, geometry):
    sim = Simulation(dt=0.01)
    want = np.array([0, 0, 0, 0, 0, 0.005])
    report = sim.step(build_task(Mode.ROTATE_VIEW, want))
    dq = report.qp.dq
    np.testing.assert_allclose(report.kinematics.jacobians["g"] @ dq, want, rtol=0, atol=1e-5)  # 0.2% of the step
    # The gaze z axis is the camera's reversed, so +rz of {g} is -θ7; the rest barely moves.
    assert np.isclose(dq[6], -0.005, rtol=5e-3)
    assert np.all(np.abs(dq[:6]) < 2e-3 * abs(dq[6]))


def test_translate_gaze_tracks_its_high_weight_rows():
    sim = Simulation(dt=0.01)
    want = np.array([2e-4, -1e-4, 0, 0, 0, 0])
    report = sim.step(build_task(Mode.TRANSLATE_GAZE, want))
    predicted = report.kinematics.jacobians["g"] @ report.qp.dq
    np.testing.assert_allclose(predicted[[0, 1, 2, 5]], want[[0, 1, 2, 5]], atol=1e-7)


def test_zoom_moves_camera_and_gaze_along_the_optical_axis():
    sim = Simulation(dt=0.01)
    report = sim.step(build_task(Mode.ZOOM_GAZE, [0, 0, 5e-4, 0, 0, 0]))
    J = report.kinematics.jacobians
    assert np.isclose((J["c"] @ report.qp.dq)[2], 5e-4, rtol=0.05)
    assert np.isclose((J["g"] @ report.qp.dq)[2], -5e-4, rtol=0.05)


def test_weights_follow_appendix_one():
    w_translate = build_task(Mode.TRANSLATE_GAZE, np.zeros(6)).objectives[0].weights
    np.testing.assert_array_equal(w_translate, [H, H, H, L, L, H])
    zoom = build_task(Mode.ZOOM_GAZE, np.array([0, 0, 1e-3, 0, 0, 0]))
    assert [o.frame for o in zoom.objectives[:2]] == ["c", "g"]
    np.testing.assert_array_equal(zoom.objectives[1].delta_x_d, [0, 0, -1e-3, 0, 0, 0])
    np.testing.assert_array_equal(build_task(Mode.ROTATE_VIEW, np.zeros(6)).objectives[0].weights, [L, L, L, H, H, H])
    np.testing.assert_array_equal(zoom.objectives[-1].weights, np.full(7, L))  # minimum motion, [L ... L]
    assert H > L


def test_insertion_limits_stop_a_straight_scope_at_both_ends():
    # Without the patient: all the way in, the tissue clearance would stop the scope first (issue 22).
    sim = Simulation(geometry=Geometry(view_angle=0.0), dt=0.01, tissue_clearance=None)
    lo, hi = sim.geometry.lambda_range
    for direction in (1.0, -1.0):  # all the way in, then all the way out
        for _ in range(600):  # 300 mm commanded at 50 mm/s
            report = sim.step(build_task(Mode.ZOOM_GAZE, [0, 0, direction * 0.05 * sim.dt, 0, 0, 0]))
            assert report.qp.ok and report.plant.status == "ok"
            assert lo - 1e-6 <= sim.plant.lambda_true <= hi + 1e-6
        assert np.isclose(sim.plant.lambda_true, lo if direction > 0 else hi, atol=1e-4)


@pytest.mark.parametrize("mode,dof", [(Mode.ZOOM_GAZE, 2), (Mode.TRANSLATE_GAZE, 0), (Mode.TRANSLATE_GAZE, 1)])
def test_pushing_past_the_workspace_stops_cleanly(mode, dof):
    """Far more motion than the arm can give, at the teleoperation rate: every step stays feasible, the
    plant never refuses, λ stays in range, and the arm stops at the boundary instead of chattering."""
    sim = Simulation(dt=0.002)
    lo, hi = sim.geometry.lambda_range
    for direction in (1.0, -1.0):
        previous = np.zeros(7)
        reversals = 0
        for _ in range(5000):  # 10 s at 50 mm/s: 500 mm each way
            inc = np.zeros(6)
            inc[dof] = direction * 0.05 * sim.dt
            report = sim.step(build_task(mode, inc, smoothing=TELEOP_SMOOTHING))
            dq = report.plant.applied_dq
            if dq @ previous < -0.5 * np.linalg.norm(dq) * np.linalg.norm(previous) and np.linalg.norm(dq) > 1e-4:
                reversals += 1  # a large motion straight back: the two-cycle of a chattering arm
            previous = dq
            assert report.qp.ok and report.plant.status == "ok", report.plant.detail
            # Δλ is predicted to first order; pivoting fast at the end of the range adds a few µm.
            assert lo - 2e-5 <= sim.plant.lambda_true <= hi + 2e-5
            q = sim.plant.q
            assert np.all(q >= sim.geometry.q_min) and np.all(q <= sim.geometry.q_max)
        assert reversals == 0


def test_infeasible_problem_is_a_status_with_zero_motion(robot, geometry):
    class Impossible:
        kind, rows, name = CONSTRAINT, 2, "impossible"

        def fill(self, ctx, G, h):  # Δq_1 ≥ 1 and −Δq_1 ≥ 1
            G[:] = 0.0
            G[0, 0], G[1, 0] = 1.0, -1.0
            h[:] = 1.0
            return True

        def limit(self, ctx, row):
            return None

    kin = robot.kinematics(geometry.q_home)
    ctx = ControlContext(kin, 0.2, 0.01, geometry)
    result = Controller().solve(ctx, [TaskFrameObjective("g", np.ones(6), np.ones(6) * 1e-3)], [Impossible()])
    assert result.status != "ok"
    assert result.status in (QP_INFEASIBLE, "constraint_violation")
    np.testing.assert_array_equal(result.dq, np.zeros(7))


def test_non_finite_problem_is_a_status(robot, geometry):
    kin = robot.kinematics(geometry.q_home)
    ctx = ControlContext(kin, 0.2, 0.01, geometry)
    objective = TaskFrameObjective("g", np.ones(6), np.array([np.nan, 0, 0, 0, 0, 0]))
    result = Controller().solve(ctx, [objective], [FulcrumConstraint(), JointLimits()])
    assert result.status == QP_NON_FINITE
    np.testing.assert_array_equal(result.dq, np.zeros(7))


@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_solver_is_selectable_and_agrees(solver, robot, geometry):
    kin = robot.kinematics(Simulation().plant.q)
    ctx = ControlContext(kin, 0.2, 0.01, geometry)
    task = build_task(Mode.TRANSLATE_GAZE, [1e-4, 1e-4, 0, 0, 0, 0])
    reference = Controller("piqp").solve(ctx, task.objectives, task.constraints)
    result = Controller(solver).solve(ctx, task.objectives, task.constraints)
    assert result.ok
    np.testing.assert_allclose(result.dq, reference.dq, atol=1e-7)


def test_unknown_solver_is_a_clear_error():
    with pytest.raises(ValueError, match="not installed"):
        Controller("no-such-solver")


def test_the_tableau_is_eq4(robot, geometry):
    kin = robot.kinematics(geometry.q_home)
    ctx = ControlContext(kin, 0.2, 0.01, geometry, previous_dq=np.linspace(-1e-3, 1e-3, 7))
    task = build_task(Mode.ZOOM_GAZE, [0, 0, 1e-3, 0, 0, 0], smoothing=TELEOP_SMOOTHING)
    tableau = Controller().fill(ctx, (*task.objectives, *task.constraints))
    # {c}, {g} and the torso-axis clearance (a zero row: inactive on the 7-axis arm); the {j} terms
    # (ʲJ = I) go to the diagonal
    assert tableau.E.shape == (6 + 6 + 1, 7) and not tableau.E[12].any()
    assert tableau.G.shape == (4 + 2 + 1, 7)  # Eq. (6) as ±x, ±y; the insertion range as ±z; the damper
    assert np.all(tableau.lb <= 0) and np.all(tableau.ub >= 0)
    # The same QP as Eq. (4) with every term's rows written out: ½ Δqᵀ EᵀE Δq − (Eᵀf)ᵀ Δq.
    S = np.array([1e3, 1e3, 1e3, 1, 1, 1])  # positions in mm (PAPER_LENGTH_UNIT)
    w = np.array([L, L, H, L, L, H]) * S
    dx = np.array([0, 0, 1e-3, 0, 0, 0])
    J = kin.jacobians
    E = np.vstack([w[:, None] * J["c"], w[:, None] * J["g"], L * np.eye(7), TELEOP_SMOOTHING * np.eye(7)])
    f = np.concatenate([w * dx, -w * dx, np.zeros(7), TELEOP_SMOOTHING * ctx.previous_dq])
    P, c = tableau.cost()
    np.testing.assert_allclose(P, E.T @ E, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(c, -E.T @ f, rtol=1e-13, atol=1e-15)
