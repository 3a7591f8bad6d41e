"""The port model switched live (issue 13, item 1): a command between cycles, physically continuous, recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.loop.control_loop import ControlLoop
from hisar import commands as cmd
from hisar.monitor import InvariantMonitor
from hisar.port import WALL_NORMAL, CompliantPort, IdealPort, PortOptions
from hisar.replay import replay_headless
from hisar.session import read_session
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator

RATE = 500.0
PAN = (1.0, 0.0)  # a pan jog to the image's right: it swings the scope about the port


def _jogging(teleop: Teleoperator, cycles: int, monitor: InvariantMonitor) -> list:  # type: ignore[type-arg]
    reports = []
    for _ in range(cycles):
        teleop.submit(cmd.Jog(PAN))
        report = teleop.cycle()
        monitor(report)
        reports.append(report)
    return reports


def test_switching_the_port_mid_jog_moves_nothing_and_the_axis_stays_through_the_pivot():
    """ideal → compliant → ideal while panning: no joint jumps, Eq. 6 and the port distance hold
    every cycle; the wall starts unloaded at the pivot, and the ideal port it leaves is where it was."""
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    plant = teleop.sim.plant
    monitor = InvariantMonitor()
    rest = plant.port.copy()
    before = _jogging(teleop, 400, monitor)

    pivot = plant.pivot.copy()
    assert teleop.submit(cmd.SetPortModel("compliant")) is None
    assert isinstance(plant.port_model, CompliantPort)
    np.testing.assert_array_equal(plant.pivot, pivot)  # the wall starts where the pivot was ...
    assert not np.any(plant.port_model.force)  # ... at rest: no force, no play used
    dragged = _jogging(teleop, 600, monitor)
    assert dragged[0].cycle_report.plant.port_model == "compliant"

    wall_pivot = plant.pivot.copy()
    offset = wall_pivot - pivot
    assert np.linalg.norm(offset) >= 1e-3  # the wall gave (sideways by its play, and in)
    assert float(offset @ WALL_NORMAL) < 0
    assert teleop.submit(cmd.SetPortModel("ideal")) is None
    assert isinstance(plant.port_model, IdealPort)
    np.testing.assert_array_equal(plant.pivot, wall_pivot)  # switching back snaps nothing: fixed where it was
    np.testing.assert_array_equal(plant.port, wall_pivot)
    after = _jogging(teleop, 400, monitor)
    for report in after:
        np.testing.assert_array_equal(report.cycle_report.plant.pivot, wall_pivot)  # a fixed point again
    assert np.linalg.norm(plant.port - rest) >= 1e-3

    assert not monitor.broken, monitor.broken  # Eq. 6 on J_f Δq, the port distance, velocity limits
    reports = [*before, *dragged, *after]
    steps = np.array([np.abs(r.cycle_report.plant.applied_dq) for r in reports])
    passive = list(teleop.sim.geometry.passive_joints)
    # Back to ideal: the wrist goes on as it went, no step larger than its neighbours'.
    k = len(before) + len(dragged)
    assert np.all(steps[k - 5 : k + 20, passive].max(axis=0) <= 1.05 * steps[k - 50 : k - 5, passive].max(axis=0))
    # Into the wall: the passive wrist moves faster while the wall takes the push at full jog speed
    # (its pivot sinks 10 mm over its 1 mm of play), within its velocity limits, as in any compliant
    # session (the next test: the switch adds nothing of its own).
    k = len(before)
    assert np.all(steps[k : k + 100, passive] <= teleop.sim.geometry.v_max[passive] / RATE)
    for report in reports[k - 1 : k + 1]:  # the instrument through the pivot on both sides of the switch
        assert report.cycle_report.plant.port_distance <= 1e-9


def test_a_switched_plant_is_a_plant_started_there_with_the_wall_at_rest(robot):  # type: ignore[no-untyped-def]
    """The switch adds nothing of its own: after it the plant steps exactly as one built, compliant,
    at its joints and with the rest port at its pivot."""
    from hisar.plant import Plant

    switched = Teleoperator(Simulation(dt=1 / RATE)).sim.plant
    g = switched.geometry
    commands = [
        np.where(g.arm_spec.passive_mask() > 0, 0.0, 0.8 * g.v_max / RATE * np.sin(k / 40 + np.arange(7)))
        for k in range(300)
    ]
    for dq in commands[:100]:
        assert switched.step(dq).status == "ok"
    switched.switch_port("compliant")
    started = Plant(robot, 1 / RATE, port=switched.pivot, q0=switched.q, port_options=PortOptions("compliant"))
    np.testing.assert_allclose(started.q, switched.q, rtol=0, atol=1e-12)
    ideal = Plant(robot, 1 / RATE, port=switched.pivot, q0=switched.q)
    for dq in commands[100:]:
        a, b, c = switched.step(dq), started.step(dq), ideal.step(dq)
        np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-10)
        np.testing.assert_allclose(a.pivot, b.pivot, rtol=0, atol=1e-10)
    assert np.linalg.norm(a.pivot - c.pivot) >= 1e-3  # and the wall did take the push (the ideal port did not)


def test_a_port_switch_is_refused_by_name_and_a_repeat_changes_nothing():
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    assert "port model must be one of" in (teleop.submit(cmd.SetPortModel("rubber")) or "")
    port_model = teleop.sim.plant.port_model
    assert teleop.submit(cmd.SetPortModel("ideal")) is None
    assert teleop.sim.plant.port_model is port_model


def test_a_session_with_a_port_switch_replays_bit_for_bit(tmp_path: Path):
    """The switch is a command: recorded at its cycle, and a replay drags the same wall."""
    path = tmp_path / "switch.jsonl"
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    loop.record(path)
    for k in range(30):
        if k == 8:
            loop.submit(cmd.SetPortModel("compliant"))
        if k == 22:
            loop.submit(cmd.SetPortModel("ideal"))
        loop.submit(cmd.Jog(PAN if k < 15 else (0.0, 1.0)))
        loop.run_cycles(50)
    loop.stop()
    session = read_session(path)
    assert [c.model for _, c in session.commands if isinstance(c, cmd.SetPortModel)] == ["compliant", "ideal"]
    result = replay_headless(session)
    assert result.identical, result.mismatches
    # Without the switch the states differ: the compliant wall did change the run.
    lines = [line for line in path.read_text().splitlines() if "SetPortModel" not in line]
    path.write_text("\n".join(lines) + "\n")
    assert not replay_headless(read_session(path)).identical


@pytest.mark.parametrize("model", ["compliant", "ideal"])
def test_the_cycle_reports_the_model_in_force(model: str):
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    teleop.submit(cmd.SetPortModel(model))
    assert teleop.cycle().cycle_report.plant.port_model == model
