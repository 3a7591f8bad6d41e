"""The input seam: who may send what, and the analog velocity it carries to the teleoperator."""

from __future__ import annotations

import numpy as np
import pytest

from app.edge.ownership import ControlOwnership
from app.input.seam import InputSeam
from app.loop.control_loop import ControlLoop
from hisar import commands as cmd
from hisar.simulation import Simulation
from hisar.tasks import Mode
from hisar.teleop import Teleoperator
from hisar.transforms import pose_displacement

RATE = 500.0


def seam_and_loop(replay: bool = False) -> tuple[InputSeam, ControlLoop, list[tuple[int, str]]]:
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    ownership = ControlOwnership()
    ownership.connected(1)  # browser #1 drives; #2 watches
    told: list[tuple[int, str]] = []
    return InputSeam(loop, ownership, lambda who, title, _: told.append((who, title)), replay=replay), loop, told


def test_only_the_driver_moves_the_robot_and_anyone_may_stop_or_release() -> None:
    seam, loop, told = seam_and_loop()
    assert not seam.submit(2, cmd.Jog((1, 0), "hold"))
    assert told == [(2, "You are watching")]
    assert seam.submit(2, cmd.Jog((1, 0), "release"))  # a release only ever ends motion
    assert seam.submit(1, cmd.Jog((1, 0), "hold"))
    loop.run_cycles(50)
    assert loop.latest.motion == "jog"
    assert seam.submit(2, cmd.Stop("watcher's Stop"))  # on the shared signals, ahead of any command
    loop.submit(cmd.Jog((1, 0), "hold"))
    loop.run_cycles(1)
    assert loop.latest.motion == "stopped" and loop.latest.stopped == "watcher's Stop"


def test_a_replay_takes_no_command_but_stop() -> None:
    seam, loop, told = seam_and_loop(replay=True)
    assert not seam.submit(1, cmd.Jog((1, 0), "hold")) and told == [(1, "This is a replay")]
    assert loop.commands.empty()


def gaze_travel(direction: tuple[float, ...], seconds: float) -> float:
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    before = loop.teleop.gaze_pose()
    for _ in range(int(seconds * 10)):  # holds at 10 Hz, as the GUI sends them
        loop.submit(cmd.Jog(direction, "hold"))
        loop.run_cycles(int(RATE / 10))
    return float(np.linalg.norm(pose_displacement(before, loop.teleop.gaze_pose())[:3]))


def test_an_analog_deflection_scales_the_jog_speed() -> None:
    full, half, quarter = gaze_travel((1, 0), 1.0), gaze_travel((0.5, 0), 1.0), gaze_travel((0, -0.25), 1.0)
    speed = Mode.TRANSLATE_GAZE.spec.max_speed * 0.5  # at the default speed setting
    assert 0.8 * speed < full < speed  # (the ramp at the start)
    assert abs(half / full - 0.5) < 0.05 and abs(quarter / full - 0.25) < 0.05


def test_a_stick_that_turns_a_little_keeps_the_motion_going() -> None:
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    angles = np.deg2rad(np.arange(0, 90, 5))  # a stick swept from right to up, 5° per message
    speeds = []
    for angle in angles:
        loop.submit(cmd.Jog((float(np.cos(angle)), float(np.sin(angle))), "hold"))
        loop.run_cycles(int(RATE / 10))
        speeds.append(loop.teleop.active.speed)
    assert min(speeds[3:]) == pytest.approx(max(speeds[3:]), rel=1e-9) and min(speeds) > 0  # no restart, no ramp
