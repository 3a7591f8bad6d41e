"""Safety behaviour: whatever arrives and whatever fails, the robot stays within its limits.

The invariants, checked after every cycle: joints within limits, |Δq| within the velocity limits of
one period, the true port on the instrument axis (≤ 1e-9 m), nothing non-finite. Faults are injected
into the teleoperator's own simulation (a failing QP, a refusing plant, a stalled loop).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.edge.ownership import ControlOwnership
from app.loop.control_loop import MAX_COMMANDS_PER_CYCLE, ControlLoop
from hisar import commands as cmd
from hisar.control.constraints import SingularityDamper
from hisar.control.controller import QPResult
from hisar.geometry import Geometry
from hisar.plant import PlantStep
from hisar.robot import Robot
from hisar.simulation import Simulation
from hisar.singularity import eq9_measure
from hisar.tasks import Mode
from hisar.teleop import Teleoperator, TeleopReport

DT = 0.002


def check_invariants(report: TeleopReport, q_before: np.ndarray, g: Geometry) -> None:
    cycle = report.cycle_report
    q = cycle.q
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(cycle.qp.dq))
    assert np.all(q >= g.q_min - 1e-12) and np.all(q <= g.q_max + 1e-12), np.rad2deg(q)
    assert np.all(np.abs(q - q_before) <= g.v_max * DT * (1 + 1e-9) + 1e-15)
    assert cycle.plant.port_distance <= 1e-9


def run(teleop: Teleoperator, cycles: int) -> list[TeleopReport]:
    reports = []
    for _ in range(cycles):
        q_before = teleop.sim.plant.q
        report = teleop.cycle()
        check_invariants(report, q_before, teleop.sim.geometry)
        reports.append(report)
    return reports


@pytest.fixture
def teleop() -> Teleoperator:
    return Teleoperator(Simulation(dt=DT))


# -- random and garbage commands ---------------------------------------------------------------

garbage_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1.0, -1.0, 1e300, -1e300, math.nan, math.inf]),
)
sane_floats = st.floats(-1.0, 1.0)
floats = st.one_of(sane_floats, garbage_floats)
vectors = st.lists(floats, min_size=0, max_size=4).map(tuple)
valid_jogs = st.builds(cmd.Jog, st.sampled_from([(1, 0), (0, -1), (1, 1), (-1,), (1,)]), st.just("hold"))
commands = st.one_of(
    valid_jogs,
    valid_jogs,
    valid_jogs,
    st.builds(cmd.SetMode, st.one_of(st.sampled_from(list(Mode)), st.sampled_from(["pan", "", "zoom-gaze"]))),
    st.builds(cmd.Jog, vectors, st.sampled_from(["hold", "release", "bogus"])),
    st.builds(
        cmd.GizmoTarget,
        st.tuples(floats, floats, floats).map(lambda p: (0.0 + p[0] * 0.05, 0.4 + p[1] * 0.05, -0.97 + p[2] * 0.05)),
        st.one_of(st.tuples(floats, floats, floats, floats), st.just((1.0, 0.0, 0.0, 0.0))),
        st.sampled_from(["start", "update", "end"]),
    ),
    st.builds(cmd.GizmoTarget, st.tuples(floats, floats, floats), st.tuples(floats, floats, floats, floats)),
    st.just(cmd.Stop()),
    st.just(cmd.Resume()),
    st.just(cmd.Resume()),
    st.just(cmd.Resume()),
    st.just(cmd.Home()),
    st.builds(cmd.SetSpeed, floats),
    st.builds(cmd.SetHorizon, st.booleans()),
    st.builds(cmd.StoreView, st.integers(-2, 5)),
    st.builds(cmd.GoToView, st.one_of(st.integers(-2, 5), st.floats(allow_nan=True))),
)
COUNTS = {"commands": 0, "cycles": 0}


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.large_base_example])
@given(st.lists(st.tuples(commands, st.integers(1, 60)), min_size=30, max_size=80))
def test_random_command_sequences_never_break_an_invariant(sequence) -> None:  # type: ignore[no-untyped-def]
    teleop = Teleoperator(Simulation(dt=DT))
    for command, cycles in sequence:
        refusal = teleop.submit(command)
        assert refusal is None or isinstance(refusal, str)
        run(teleop, cycles)
        COUNTS["commands"] += 1
        COUNTS["cycles"] += cycles


def test_bad_values_are_refused_with_a_reason(teleop: Teleoperator) -> None:
    q = teleop.sim.plant.q
    cases = [
        cmd.GizmoTarget((math.nan, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), "start"),
        cmd.GizmoTarget((0.0, 0.4, -0.97), (0.0, 0.0, 0.0, 0.0), "start"),
        cmd.GizmoTarget((0.0, 0.4, -0.97), (1e300, 1e300, 0.0, 0.0), "start"),
        cmd.Jog((math.inf, 0.0)),
        cmd.Jog((1.0,)),  # pan takes two entries
        cmd.Jog(("left", 0)),  # type: ignore[arg-type]
        cmd.Jog((-2.2e-313, 0.0)),  # no direction: its norm underflows to 0 (found by hypothesis)
        cmd.SetSpeed(math.nan),
        cmd.SetSpeed(7.0),
        cmd.SetMode("sideways"),  # type: ignore[arg-type]
        cmd.StoreView(9),
        cmd.GoToView(2),  # never stored
    ]
    for command in cases:
        refusal = teleop.submit(command)
        assert refusal, f"{command} was accepted"
    run(teleop, 20)
    np.testing.assert_array_equal(teleop.sim.plant.q, q)  # nothing moved, nothing corrupted
    assert teleop.speed_fraction == 0.5 and teleop.mode is Mode.TRANSLATE_GAZE


def test_a_release_ends_a_jog_whatever_its_direction_and_a_hold_without_one_is_told_so(teleop: Teleoperator) -> None:
    """A device releases with zeros (the page-cost bench did, and was told its pan jog "takes 2 direction
    entries, got (0.0, 0.0)", which it had): a release needs no direction; a hold without one says so."""
    assert "needs a direction" in (teleop.submit(cmd.Jog((0.0, 0.0), "hold")) or "")
    assert teleop.submit(cmd.Jog((1.0, 0.0), "hold")) is None
    assert run(teleop, 5)[-1].motion == "jog"
    assert teleop.submit(cmd.Jog((0.0, 0.0), "release")) is None
    reports = run(teleop, 500)  # a second at 500 Hz: the jog decelerates and ends
    assert reports[-1].motion == "idle" and reports[-1].refusal is None


def test_a_latched_stop_keeps_the_reason_that_stopped_the_arm_until_resume(teleop: Teleoperator) -> None:
    """Space stops the arm; the driving browser then leaves (the server stops for that too): the
    person must read why the arm stopped (CI found the leaving overwrite it). Resume clears it."""
    teleop.submit(cmd.Stop("Space from browser #2"))
    teleop.submit(cmd.Stop("the driving browser left"))
    assert run(teleop, 2)[-1].stopped == "Space from browser #2"
    teleop.submit(cmd.Resume())
    teleop.submit(cmd.Stop("the driving browser left"))
    assert run(teleop, 2)[-1].stopped == "the driving browser left"


def test_a_target_metres_away_is_clamped_to_the_gizmo_reach(teleop: Teleoperator) -> None:
    g0 = teleop.gaze_pose()
    far = g0[:3, 3] + 5.0 * g0[:3, 0]
    assert teleop.submit(cmd.GizmoTarget(tuple(far), (1.0, 0.0, 0.0, 0.0), "start")) is None
    assert np.linalg.norm(teleop.active.target[:3, 3] - g0[:3, 3]) <= teleop.limits.gizmo_reach + 1e-12
    for _ in range(10):
        teleop.submit(cmd.GizmoTarget(tuple(far), (1.0, 0.0, 0.0, 0.0), "update"))
        run(teleop, 50)


def test_changing_mode_mid_drag_ends_the_drag_until_a_new_one(teleop: Teleoperator) -> None:
    g0 = teleop.gaze_pose()
    target = tuple(g0[:3, 3] + 0.02 * g0[:3, 0])
    teleop.submit(cmd.GizmoTarget(target, (1.0, 0.0, 0.0, 0.0), "start"))
    run(teleop, 20)
    assert teleop.motion == "gizmo"
    teleop.submit(cmd.SetMode(Mode.ZOOM_GAZE))
    q = teleop.sim.plant.q
    refusal = teleop.submit(cmd.GizmoTarget(target, (1.0, 0.0, 0.0, 0.0), "update"))
    assert refusal and "drag again" in refusal
    run(teleop, 50)
    assert teleop.motion == "idle"
    np.testing.assert_allclose(teleop.sim.plant.q, q, atol=1e-9)


# -- faults ------------------------------------------------------------------------------------


def test_a_failed_qp_holds_still_reports_and_recovers(teleop: Teleoperator, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    real_solve = teleop.sim.controller.solve_tableau
    failures = {"left": 30}

    def failing_solve(*args, **kwargs):  # type: ignore[no-untyped-def]
        if failures["left"] > 0:
            failures["left"] -= 1
            return QPResult(np.zeros(7), "infeasible", 0.0, math.inf, "injected")
        return real_solve(*args, **kwargs)

    monkeypatch.setattr(teleop.sim.controller, "solve_tableau", failing_solve)
    teleop.submit(cmd.Jog((1, 0)))
    q = teleop.sim.plant.q
    reports = run(teleop, 30)
    np.testing.assert_array_equal(teleop.sim.plant.q, q)  # held still
    assert all(r.refusal and "QP infeasible" in r.refusal for r in reports)
    teleop.submit(cmd.Jog((1, 0)))
    run(teleop, 30)
    assert np.max(np.abs(teleop.sim.plant.q - q)) > 1e-4  # moving again once the QP solves


def test_a_refusing_passive_wrist_triggers_a_protective_stop(teleop: Teleoperator, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    plant = teleop.sim.plant
    real_step = plant.step
    monkeypatch.setattr(
        plant,
        "step",
        lambda dq: PlantStep(
            "passive_limit", plant.q, np.zeros(7), False, plant.port_distance(), plant.lambda_true, "x"
        ),
    )
    teleop.submit(cmd.Jog((0, 1)))
    reports = run(teleop, 3)
    assert "protective stop" in (reports[0].refusal or "")
    assert teleop.stopped and reports[-1].motion == "stopped"
    monkeypatch.setattr(plant, "step", real_step)
    assert "Resume" in (teleop.submit(cmd.Jog((0, 1))) or "")  # latched
    q = plant.q
    run(teleop, 30)
    np.testing.assert_array_equal(plant.q, q)
    teleop.submit(cmd.Resume())
    teleop.submit(cmd.Jog((0, 1)))
    run(teleop, 30)
    assert np.max(np.abs(plant.q - q)) > 1e-4


def test_dead_man_a_drag_without_updates_stops(teleop: Teleoperator) -> None:
    g0 = teleop.gaze_pose()
    teleop.submit(cmd.GizmoTarget(tuple(g0[:3, 3] + 0.05 * g0[:3, 0]), (1.0, 0.0, 0.0, 0.0), "start"))
    reports = run(teleop, int(teleop.limits.drag_timeout / DT) + 5)
    assert reports[-1].motion == "idle"
    assert any(r.refusal and "no gizmo update" in r.refusal for r in reports)


def test_a_loop_stall_causes_no_jump() -> None:
    teleop = Teleoperator(Simulation(dt=DT))
    stalled = {"done": False}
    reports: list[TeleopReport] = []

    def on_cycle(report: TeleopReport) -> None:
        reports.append(report)
        if report.cycle == 100 and not stalled["done"]:
            stalled["done"] = True
            time.sleep(0.050)  # the loop thread stalls for 50 ms mid-jog

    loop = ControlLoop(teleop, 1 / DT, on_cycle=on_cycle)
    loop.start()
    try:
        for _ in range(6):
            loop.submit(cmd.Jog((1, 0)))
            time.sleep(0.1)
    finally:
        loop.stop()
    assert stalled["done"] and loop.overruns >= 1
    q = np.array([r.cycle_report.q for r in reports])
    step = np.abs(np.diff(q, axis=0))
    limit = teleop.sim.geometry.v_max * DT * (1 + 1e-9)
    assert np.all(step <= limit), "a cycle moved further than one period allows"
    # No catch-up: the step after the stall is no larger than the steps before it.
    assert step[100:103].max() <= step[90:100].max() * 1.05 + 1e-12


def test_a_command_flood_cannot_stall_the_loop_or_drop_a_stop(teleop: Teleoperator) -> None:
    loop = ControlLoop(teleop, 1 / DT)
    for _ in range(1000):
        loop.submit(cmd.Jog((1, 0)))
    loop.submit(cmd.Stop())
    loop.run_cycles(1)
    assert teleop.stopped  # the Stop behind 1000 holds was applied in the same cycle
    dropped = []
    while not loop.refusals.empty():
        dropped.append(loop.refusals.get_nowait()[1])
    assert any(f"{1000 - MAX_COMMANDS_PER_CYCLE} dropped" in text for text in dropped)


# -- singularity -------------------------------------------------------------------------------


def near_singularity_teleop() -> Teleoperator:
    """A port placed so that panning moves the wrist towards the torso axis (ρ ≈ 166 mm)."""
    g = Geometry()
    q0 = g.q_home.copy()
    q0[1], q0[2] = np.deg2rad(60), np.deg2rad(-95)
    k = Robot(g).kinematics(q0)
    port = k.poses["r"][:3, 3] - 0.2 * k.poses["r"][:3, 2]
    teleop = Teleoperator(Simulation(dt=DT, port=port, q0=q0))
    teleop.speed_fraction = 1.0
    return teleop


def test_approaching_the_singularity_slows_smoothly_and_warns() -> None:
    teleop = near_singularity_teleop()
    g = teleop.sim.geometry
    rho, reports = [], []
    for i in range(2500):
        if i % 50 == 0:
            teleop.submit(cmd.Jog((0, 1)))  # held: towards the torso axis
        q_before = teleop.sim.plant.q
        report = teleop.cycle()
        check_invariants(report, q_before, g)
        reports.append(report)
        rho.append(abs(eq9_measure(report.cycle_report.q, g)))
    rho = np.array(rho)
    damper = SingularityDamper()
    assert rho.min() >= damper.stop  # never reaches it
    assert rho[0] - rho[-1] > 0.08  # it did approach
    speed = -np.diff(rho) / DT
    inside = rho[:-1] < damper.influence - 0.01
    allowed = damper.approach_speed * (rho[:-1] - damper.stop) / (damper.influence - damper.stop)
    assert np.all(speed[inside] <= allowed[inside] * 1.05 + 1e-4)  # the damper's bound, to linearisation
    assert speed[-100:].mean() < 0.2 * speed[inside].max()  # slowed to a crawl near the stop distance
    assert any(r.refusal and "singularity" in r.refusal for r in reports)
    assert any("torso axis" in b for r in reports[-10:] for b in r.blocked_by)


# -- control ownership -------------------------------------------------------------------------


def test_one_browser_drives_and_handover_is_reported() -> None:
    changes = []
    ownership = ControlOwnership(on_change=lambda old, new: changes.append((old, new)))
    ownership.connected(1)
    ownership.connected(2)
    assert ownership.may_drive(1) and not ownership.may_drive(2)
    assert ownership.request(2) is None and ownership.may_drive(2) and not ownership.may_drive(1)
    ownership.disconnected(1)  # a watcher leaving changes nothing
    ownership.disconnected(2)
    assert ownership.driver is None
    assert changes == [(None, 1), (1, 2), (2, None)]


def test_the_control_token_is_required_to_drive() -> None:
    ownership = ControlOwnership(token="s3cret")
    ownership.connected(1)
    assert ownership.driver is None  # nobody drives by default
    assert ownership.request(1, "guess") == "wrong control token"
    assert ownership.request(1) == "wrong control token"
    assert ownership.request(1, "s3cret") is None and ownership.may_drive(1)
    with pytest.raises(ValueError):
        ControlOwnership(token=" ")
