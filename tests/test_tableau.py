"""The shared tableau: each term's rows against its definition, reserved once, and "blocked by" from the terms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hisar import commands as cmd
from hisar.control import (
    ControlContext,
    Controller,
    FulcrumConstraint,
    HorizonObjective,
    InsertionLimits,
    JointLimits,
    JointMotionObjective,
    JointSmoothnessObjective,
    SingularityDamper,
    TaskFrameObjective,
    VelocityLimits,
)
from hisar.control import controller as controller_module
from hisar.control.constraints import PASSIVE_LIMIT_MARGIN, SOLVER_MARGIN
from hisar.control.tableau import BOUND, CONSTRAINT, FREE_ROW, JOINT_OBJECTIVE, OBJECTIVE, Tableau
from hisar.geometry import PASSIVE_JOINTS, Geometry
from hisar.robot import Robot
from hisar.simulation import Simulation
from hisar.singularity import eq9_measure
from hisar.tasks import TELEOP_SMOOTHING, H, L, Mode, build_task
from hisar.teleop import Teleoperator

MM = 1e3  # the QP's position rows are in mm (PAPER_LENGTH_UNIT)
STEP = 1e-6  # rad, central differences


def filled(ctx: ControlContext, *terms: object) -> Tableau:
    tableau = Tableau(terms)  # type: ignore[arg-type]
    tableau.fill(ctx, terms)  # type: ignore[arg-type]
    return tableau


@pytest.fixture
def ctx(robot: Robot, geometry: Geometry) -> ControlContext:
    q = Simulation(dt=0.01).plant.q
    return ControlContext(robot.kinematics(q), 0.2, 0.01, geometry, previous_dq=np.linspace(-2e-3, 1e-3, 7))


def central(fn, q: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """∂fn/∂q by central differences, one column per joint."""
    columns = []
    for i in range(len(q)):
        e = np.zeros(len(q))
        e[i] = STEP
        columns.append((np.asarray(fn(q + e)) - np.asarray(fn(q - e))) / (2 * STEP))
    return np.stack(columns, axis=-1)


def test_task_frame_rows_are_eq1(ctx: ControlContext) -> None:
    w = np.array([H, H, H, L, L, H])
    dx = np.array([1e-4, -2e-4, 0, 0, 0, 3e-3])
    tableau = filled(ctx, TaskFrameObjective("g", w, dx))
    S = np.array([MM, MM, MM, 1, 1, 1])
    np.testing.assert_allclose(tableau.E, (w * S)[:, None] * ctx.kinematics.jacobians["g"], rtol=1e-15)
    np.testing.assert_allclose(tableau.f, w * S * dx, rtol=1e-15)


def test_horizon_row_is_the_horizon_angle_and_its_gradient(robot: Robot, ctx: ControlContext) -> None:
    def phi(q: np.ndarray) -> float:  # the image's tilt: x_c·z_b against −y_c·z_b
        R = robot.kinematics(q).poses["c"][:3, :3]
        return math.atan2(R[2, 0], -R[2, 1])

    q = ctx.q.copy()
    q[6] += 0.3  # turn the camera on the eyepiece: the image tilts, the horizon has work to do
    ctx = ControlContext(robot.kinematics(q), ctx.lambda_hat, ctx.dt, ctx.geometry)
    horizon = HorizonObjective(weight=0.1)
    tableau = filled(ctx, horizon)
    np.testing.assert_allclose(tableau.E[0], 0.1 * central(phi, q), atol=1e-7)
    limit = ctx.geometry.v_max[6] * ctx.dt
    assert abs(phi(q)) > limit  # clipped to θ7's speed this cycle
    assert tableau.f[0] == pytest.approx(-0.1 * math.copysign(limit, phi(q)))


def test_fulcrum_rows_are_eq6_on_the_point_at_the_fulcrum(robot: Robot, ctx: ControlContext) -> None:
    lam = ctx.lambda_hat

    def fulcrum_point_in_f(q: np.ndarray) -> np.ndarray:  # ᵇp_f of Eq. (7), in the axes of {f} at ctx.q
        T = robot.kinematics(q).poses["r"]
        return ctx.kinematics.poses["r"][:3, :3].T @ (T[:3, 3] - lam * T[:3, 2])

    J_f = central(fulcrum_point_in_f, ctx.q)  # linear part of ᶠJ
    tableau = filled(ctx, FulcrumConstraint())
    np.testing.assert_allclose(tableau.G, MM * np.vstack([J_f[:2], -J_f[:2]]), atol=1e-5)
    bound = MM * 1e-7 / math.sqrt(2) - SOLVER_MARGIN
    np.testing.assert_allclose(tableau.h, -bound, rtol=1e-15)
    # G Δq ≥ h is exactly the square |Δx|, |Δy| ≤ ε_f/√2 inside the Eq. (6) disc.
    rng = np.random.default_rng(7)
    for _ in range(200):
        dq = rng.normal(size=7) * 10 ** rng.uniform(-9, -6)
        xy = MM * ctx.jacobian("f")[:2] @ dq
        assert bool(np.all(tableau.G @ dq >= tableau.h)) == bool(np.all(np.abs(xy) <= bound))


def test_insertion_rows_keep_lambda_in_range(ctx: ControlContext) -> None:
    lo, hi = ctx.geometry.lambda_range
    tableau = filled(ctx, InsertionLimits())
    J_z = ctx.jacobian("f")[2]
    np.testing.assert_allclose(tableau.G, MM * np.vstack([J_z, -J_z]), rtol=1e-15)
    np.testing.assert_allclose(tableau.h, MM * np.array([lo - ctx.lambda_hat, ctx.lambda_hat - hi]), rtol=1e-12)
    # Found outside the range, it asks for at most ``recovery`` back (h > 0: the row must move it).
    outside = ControlContext(ctx.kinematics, lo - 1e-3, ctx.dt, ctx.geometry)
    assert filled(outside, InsertionLimits()).h[0] == pytest.approx(MM * InsertionLimits().recovery)


def test_singularity_damper_row_is_eq9_and_inactive_outside_its_zone(robot: Robot, ctx: ControlContext) -> None:
    damper = SingularityDamper()
    rho = eq9_measure(ctx.q, ctx.geometry)
    assert abs(rho) > damper.influence  # home is outside the zone: no row, and it cannot bind
    tableau = filled(ctx, damper)
    assert tableau.active == [False]
    assert np.all(tableau.G == 0) and np.all(tableau.h == FREE_ROW)
    wide = SingularityDamper(stop=0.5 * abs(rho), influence=2 * abs(rho))  # the same pose, inside the zone
    tableau = filled(ctx, wide)
    assert tableau.active == [True]
    grad = central(lambda q: eq9_measure(q, ctx.geometry), ctx.q)
    np.testing.assert_allclose(tableau.G[0], MM * np.sign(rho) * grad, atol=1e-5)
    allowed = wide.approach_speed * ctx.dt * (abs(rho) - wide.stop) / (wide.influence - wide.stop)
    assert tableau.h[0] == pytest.approx(-MM * allowed)


def test_bounds_are_joint_and_velocity_limits_intersected(ctx: ControlContext) -> None:
    g, q = ctx.geometry, ctx.q
    margin = np.array([PASSIVE_LIMIT_MARGIN if i in PASSIVE_JOINTS else 0.0 for i in range(7)])
    tableau = filled(ctx, JointLimits(), VelocityLimits())
    np.testing.assert_allclose(tableau.bound_lb[0], g.q_min + margin - q, rtol=1e-15)
    np.testing.assert_allclose(tableau.bound_ub[0], g.q_max - margin - q, rtol=1e-15)
    np.testing.assert_array_equal(tableau.bound_ub[1], g.v_max * ctx.dt)
    np.testing.assert_array_equal(tableau.bound_lb[1], -g.v_max * ctx.dt)
    np.testing.assert_array_equal(tableau.lb, np.maximum(g.q_min + margin - q, -g.v_max * ctx.dt))
    np.testing.assert_array_equal(tableau.ub, np.minimum(g.q_max - margin - q, g.v_max * ctx.dt))


def test_joint_objectives_add_their_weights_to_the_diagonal(ctx: ControlContext) -> None:
    w = np.linspace(0.01, 0.07, 7)
    target = np.linspace(1e-3, -1e-3, 7)
    tableau = filled(ctx, JointMotionObjective(weights=w, delta_q_d=target), JointSmoothnessObjective(3.0))
    np.testing.assert_array_equal(tableau.W, [w, np.full(7, 3.0)])
    np.testing.assert_array_equal(tableau.delta_q_d, [target, ctx.previous_dq])
    P, c = tableau.cost()
    np.testing.assert_allclose(P, np.diag(w**2 + 9.0), rtol=1e-15)
    np.testing.assert_allclose(c, -(w**2 * target + 9.0 * ctx.previous_dq), rtol=1e-14)


def test_the_tableau_is_reserved_once_per_task_shape_and_filled_in_place(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    seen: list[tuple[int, ...]] = []
    real_solve = controller_module.daqp.solve

    def recording_solve(P, c, G, upper, lower, sense, **options):  # type: ignore[no-untyped-def]
        seen.append(tuple(map(id, (P, c, G, upper, lower, sense))))
        return real_solve(P, c, G, upper, lower, sense, **options)

    monkeypatch.setattr(controller_module.daqp, "solve", recording_solve)
    sim = Simulation(dt=0.002)
    for i in range(60):
        inc = np.array([2e-5 * math.cos(i / 10), 2e-5 * math.sin(i / 10), 0, 0, 0, 0])
        report = sim.step(build_task(Mode.TRANSLATE_GAZE, inc, smoothing=TELEOP_SMOOTHING))
        assert report.qp.ok
    assert len(seen) == 60 and len(set(seen)) == 1  # the solver read the same arrays every cycle
    (tableau,) = sim.controller._tableaus.values()  # one task shape, one tableau
    assert seen[0] == tuple(map(id, (tableau.P, tableau.c, tableau.G, tableau.upper, tableau.lower, tableau.sense)))
    # Another shape (the horizon term added) gets its own tableau; the first one is kept.
    sim.step(build_task(Mode.TRANSLATE_GAZE, np.zeros(6), horizon=True, smoothing=TELEOP_SMOOTHING))
    assert len(sim.controller._tableaus) == 2 and tableau in sim.controller._tableaus.values()


def test_an_inactive_row_changes_nothing(ctx: ControlContext) -> None:
    """The damper's reserved row outside its zone gives the same answer as the problem without it."""
    task = build_task(Mode.PIVOT_GAZE, [0, 0, 0, 2e-3, -1e-3, 0], smoothing=TELEOP_SMOOTHING)
    without = tuple(t for t in task.constraints if not isinstance(t, SingularityDamper))
    controller = Controller()
    with_row = controller.solve(ctx, task.objectives, task.constraints)
    without_row = controller.solve(ctx, task.objectives, without)
    assert with_row.ok and without_row.ok
    np.testing.assert_array_equal(with_row.dq, without_row.dq)


def narrow_teleop(joint: int, width_deg: float = 0.5) -> Teleoperator:
    """A teleoperator whose ``joint`` can move only ``width_deg`` either way from home."""
    q_home = Simulation(dt=0.002).plant.q
    g = Geometry()
    q_min, q_max = g.q_min.copy(), g.q_max.copy()
    q_min[joint] = q_home[joint] - np.deg2rad(width_deg)
    q_max[joint] = q_home[joint] + np.deg2rad(width_deg)
    teleop = Teleoperator(Simulation(geometry=Geometry(q_min=q_min, q_max=q_max), dt=0.002))
    teleop.speed_fraction = 1.0
    return teleop


def push(joint: int, until=None) -> tuple[Teleoperator, list]:  # type: ignore[no-untyped-def,type-arg]
    """Pan in the first direction that drives ``joint`` (narrowed to ±0.5°) onto its limit (and ``until``)."""
    for direction in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        teleop = narrow_teleop(joint)
        reports = []
        for i in range(400):
            if i % 50 == 0:
                teleop.submit(cmd.Jog(direction))
            reports.append(teleop.cycle())
        if any(JointLimits.name in {b.term for b in r.cycle_report.qp.binding} for r in reports) and (
            until is None or any(until(r) for r in reports)
        ):
            return teleop, reports
    pytest.fail(f"no pan direction reaches θ{joint + 1}'s limit")


@pytest.mark.parametrize("joint", [0, 1, 2, 5])
def test_the_joint_limit_term_says_when_it_binds(joint: int) -> None:
    teleop, reports = push(joint)
    g = teleop.sim.geometry
    for report in reports:
        says = {b.limit for b in report.cycle_report.qp.binding if b.term == JointLimits.name}
        q = report.cycle_report.q  # where the answer took the joint
        on_limit = min(abs(q[joint] - g.q_min[joint]), abs(g.q_max[joint] - q[joint])) < 1e-9
        assert (JointLimits.LIMITS[joint] in says) == on_limit
        assert says <= {JointLimits.LIMITS[joint], JointLimits.LIMITS[7 + joint]}  # no other joint is narrowed


@pytest.mark.parametrize("joint", [1, 2])
def test_pushing_into_a_joint_limit_names_that_term_in_blocked_by(joint: int) -> None:
    """θ2 and θ3 stall the pan at their limits (θ1 and θ6 do not: the other joints take over)."""
    _, reports = push(joint, until=lambda r: JointLimits.LIMITS[joint] in r.blocked_by)
    named = [r for r in reports if JointLimits.LIMITS[joint] in r.blocked_by]
    assert len(named) > 100
    for report in named:  # named while the motion stalls
        assert report.delta_g_x @ report.delta_g_x_d <= 0.5 * report.delta_g_x_d @ report.delta_g_x_d
    assert all(not r.blocked_by for r in reports[:20])  # free motion at first: nothing blocks it


def test_zooming_in_to_the_end_says_the_scope_is_fully_inserted() -> None:
    # Without the patient: the tissue clearance would stop the zoom first (issue 22).
    teleop = Teleoperator(Simulation(geometry=Geometry(view_angle=0.0), dt=0.01, tissue_clearance=None))
    teleop.submit(cmd.SetMode(Mode.ZOOM_GAZE))
    teleop.speed_fraction = 1.0
    lo, _ = teleop.sim.geometry.lambda_range
    for i in range(1500):  # 15 s at 30 mm/s: further than the scope can go
        if i % 20 == 0:
            teleop.submit(cmd.Jog((1,)))
        report = teleop.cycle()
    assert teleop.sim.estimator.lambda_hat == pytest.approx(lo, abs=1e-4)
    assert "scope fully inserted" in report.blocked_by
    assert InsertionLimits.name in {b.term for b in report.cycle_report.qp.binding}


def test_inactive_terms_leave_the_cost_and_the_box_alone(ctx: ControlContext) -> None:
    class Off:  # a term of each kind that is switched off this cycle
        name = "off"

        def __init__(self, kind, rows):  # type: ignore[no-untyped-def]
            self.kind, self.rows = kind, rows

        def fill(self, ctx, A, b):  # type: ignore[no-untyped-def]
            A[...] = b[...] = 7.0  # whatever it wrote is discarded
            return False

        def limit(self, ctx, row):  # type: ignore[no-untyped-def]
            return "never"

    task = build_task(Mode.TRANSLATE_GAZE, [1e-4, 0, 0, 0, 0, 0], smoothing=TELEOP_SMOOTHING)
    off = tuple(Off(kind, 2 if kind in (OBJECTIVE, CONSTRAINT) else 1) for kind in (OBJECTIVE, JOINT_OBJECTIVE))
    off_limits = (Off(CONSTRAINT, 2), Off(BOUND, 1))
    controller = Controller()
    plain = controller.solve(ctx, task.objectives, task.constraints)
    padded = controller.solve(ctx, (*task.objectives, *off), (*task.constraints, *off_limits))
    assert plain.ok and padded.ok
    np.testing.assert_allclose(padded.dq, plain.dq, rtol=0, atol=1e-15)
    assert "off" not in {b.term for b in padded.binding}
