"""The redundant arm at work: the torso-crossing script on both arms, the clearance term, the CLI contract."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from app import cli
from app.loop.control_loop import ControlLoop
from hisar.control.constraints import FULCRUM_EPSILON, SingularityDamper
from hisar.control.context import ControlContext
from hisar.control.objectives import TorsoAxisClearance
from hisar.experiments.torso_crossing import RATE_HZ, run_crossing
from hisar.geometry import Geometry
from hisar.replay import replay_headless, scripted_simulation
from hisar.robot import Robot
from hisar.script import ScriptError, ScriptRunner, ScriptSetup, parse_script
from hisar.session import read_session
from hisar.singularity import eq9_redundant, wrist_in_linkage_frame
from hisar.teleop import Teleoperator

G8 = Geometry.for_arm("hisar8")
STOP = SingularityDamper().stop


@functools.cache
def crossing(arm: str):  # type: ignore[no-untyped-def]
    return run_crossing(arm)


@pytest.mark.parametrize("arm", ["hisar7", "hisar8"])
def test_the_fulcrum_constraint_and_joint_limits_hold_every_cycle(arm: str) -> None:
    monitor = crossing(arm).monitor
    assert monitor.broken == [] and monitor.qp_failures == 0
    assert monitor.max_fulcrum_xy_commanded_m <= FULCRUM_EPSILON  # Eq. (6) on every cycle's step
    assert monitor.max_port_distance_m <= 1e-9  # the true port stays on the instrument axis
    assert monitor.max_joint_limit_excess_rad == 0.0 and monitor.velocity_violations == 0


def test_the_7_axis_arm_is_slowed_to_a_stop_by_the_damper_near_the_axis() -> None:
    run = crossing("hisar7")
    distance, wrist = np.array(run.distance), run.wrist_path
    assert distance[0] > SingularityDamper().influence  # it starts outside the damper's reach
    assert distance.min() >= STOP and distance[-1] < STOP + 0.005  # stopped just short of the axis
    # Slowed, not cut off: the approach speed falls as the stop distance nears (the damper's law).
    speed = -np.diff(distance) * RATE_HZ
    at = [int(np.argmin(np.abs(distance - d))) for d in (0.14, 0.10, 0.07)]
    assert speed[at[0]] > speed[at[1]] > speed[at[2]] > 0
    assert np.all(np.abs(wrist[:, 0]) < 1e-9) and np.all(wrist[:, 1] > 0)  # in its plane, never across
    assert run.monitor.final_gaze_error_m() > 0.1  # the rest of the commanded pan was not delivered


def test_the_8_axis_arm_takes_the_wrist_around_the_axis_at_least_60_mm_away() -> None:
    run, stuck = crossing("hisar8"), crossing("hisar7")
    distance, wrist = np.array(run.distance), run.wrist_path
    assert distance.min() >= STOP  # never inside the damper's stop distance
    assert wrist[0, 1] > 0.15 and wrist[-1, 1] < -0.1  # from one side of the torso axis to the other
    assert np.abs(wrist[:, 0]).max() > STOP  # around, out of the linkage's start plane
    assert run.monitor.final_gaze_error_m() < 0.5 * stuck.monitor.final_gaze_error_m()


def _rows(term: TorsoAxisClearance, ctx: ControlContext) -> tuple[np.ndarray, np.ndarray]:
    """The term's row as the tableau would hold it; none if it is inactive."""
    E, f = np.zeros((1, len(ctx.q))), np.zeros(1)
    return (E, f) if term.fill(ctx, E, f) else (E[:0], f[:0])


def _context(q: np.ndarray, geometry: Geometry, robot: Robot) -> ControlContext:
    return ControlContext(robot.kinematics(q), 0.2, 0.002, geometry, previous_dq=np.zeros(len(q)))


def test_the_clearance_term_is_silent_on_the_7_axis_arm_and_a_push_off_the_axis_on_the_8_axis_one(robot) -> None:
    term = TorsoAxisClearance(weight=1.0)
    q7 = robot.geometry.q_home.copy()
    q7[2] = -2.2  # fold the forearm back: the wrist comes near the axis
    E, f = _rows(term, _context(q7, robot.geometry, robot))
    assert E.shape == (0, 7) and f.shape == (0,)
    robot8 = Robot(G8)
    q8 = np.insert(q7, 2, 0.0)
    x, y, _, _ = wrist_in_linkage_frame(q8, G8)
    assert x == 0.0 and math.hypot(x, y) < term.influence
    E, f = _rows(term, _context(q8, G8, robot8))
    assert E.shape == (1, 8) and f[0] > 0

    # The row is the gradient of the distance from the line side_offset across the plane, in mm:
    # on the plane it has a θu part (the swing), which the true distance's gradient lacks.
    def biased(q: np.ndarray) -> float:
        x, y, _, _ = wrist_in_linkage_frame(q, G8)
        return math.hypot(x + term.side_offset, y)

    step = 1e-7
    numeric = np.array([(biased(q8 + step * e) - biased(q8 - step * e)) / (2 * step) for e in np.eye(8)])
    np.testing.assert_allclose(E[0] * 1e-3, numeric, atol=1e-7)
    assert eq9_redundant(q8, G8)[1][2] == 0.0 and abs(E[0, 2]) * 1e-3 > 0.01  # m/rad of swing
    far = G8.q_home  # 446 mm from the axis: outside the influence, no row
    assert _rows(term, _context(far, G8, robot8))[0].shape == (0, 8)


def test_script_setup_lines() -> None:
    steps = parse_script("port 10 -120 -760\nstart 5 40 -60\nmode pan\njog up 0.1\n")
    setup = ScriptSetup.of(steps)
    np.testing.assert_allclose(setup.port, [0.010, -0.120, -0.760])
    for geometry in (Geometry(), G8):
        q0 = setup.q0(geometry)
        names = geometry.joint_names
        assert np.allclose(np.rad2deg(q0[[names.index(n) for n in ("torso", "shoulder", "elbow")]]), [5, 40, -60])
        sim = scripted_simulation(steps, geometry, 0.002, "daqp")
        np.testing.assert_array_equal(sim.plant.port, setup.port)
        assert sim.plant.port_distance() < 1e-12
    assert ScriptSetup.of(parse_script("mode pan")).q0(G8) is None
    with pytest.raises(ScriptError, match=":2: port sets up the run"):
        parse_script("mode pan\nport 0 0 -800")
    with pytest.raises(ScriptError, match=":2: start is given twice"):
        parse_script("start 0 40 -60\nstart 0 40 -60")
    with pytest.raises(ScriptError, match="start takes 3 number"):
        parse_script("start 0 40")


def test_an_8_axis_session_replays_bit_for_bit(tmp_path: Path) -> None:
    steps = parse_script("port 0 -120 -760\nstart 0 40 -60\nmode pan\njog up 1.5\nmode zoom\njog in 0.3\n")
    loop = ControlLoop(Teleoperator(scripted_simulation(steps, G8, 1 / RATE_HZ, "daqp")), RATE_HZ)
    loop.source = ScriptRunner(steps, RATE_HZ)
    path = tmp_path / "arm8.jsonl"
    loop.record(path)
    loop.run_cycles(1500)
    loop.stop()
    session = read_session(path)
    assert session.header.geometry == G8 and len(session.checkpoints[0][1]) == 8
    result = replay_headless(session)
    assert result.identical and result.checkpoints_compared >= 2


@pytest.mark.parametrize("arm", ["hisar7", "hisar8"])
def test_the_headless_summary_reports_the_singularity_distance_and_gaze_error(arm: str, tmp_path: Path) -> None:
    script = tmp_path / "short.script"
    script.write_text("port 0 -120 -760\nstart 0 40 -60\nmode pan\nspeed 100\njog up 0.6\n")
    out = tmp_path / "summary.json"
    code = cli.main(["--arm", arm, "--headless", "--script", str(script), "--summary", str(out)])
    summary = json.loads(out.read_text())
    assert code == 0, summary["invariants_broken"]
    start = Robot(Geometry.for_arm(arm)).forward(
        ScriptSetup.of(parse_script(script.read_text())).q0(Geometry.for_arm(arm))
    )
    assert 0.05 < summary["min_singularity_distance_m"] <= math.hypot(*start["wrist"][:2, 3]) + 0.01
    assert 0.0 <= summary["final_gaze_error_m"] < 0.05  # a short pan, tracked
