"""Follow the instrument (hisar.follow): the tip's image geometry, the visual-servo law, and whole runs
whose every cycle keeps the fulcrum constraint, the joint limits and the instrument in view."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from hisar import commands as cmd
from hisar.assets import assets_dir
from hisar.control.constraints import FULCRUM_EPSILON
from hisar.follow import (
    CENTRAL_THIRD,
    FOLLOW,
    FollowLaw,
    FollowParams,
    Instrument,
    follow_mode,
    horizon_angle,
    tip_in_image,
)
from hisar.geometry import Geometry
from hisar.modes import BUILT_IN, Mode, by_script_name
from hisar.monitor import InvariantMonitor
from hisar.replay import run_offline, scripted_simulation
from hisar.script import ScriptError, ScriptRunner, ScriptSetup, load_script, parse_script
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator, TeleopReport
from hisar.transforms import make_pose, rot, rotation_from_quat_wxyz
from tests.waiting import SETTLE_S

RATE = 500.0
SCRIPT = assets_dir() / "scripts" / "follow-instrument.script"
AOV = Geometry().angle_of_view
# The shipped script's set-up: the scope's trocar and the second instrument.
SETUP_LINES = [
    line for line in SCRIPT.read_text(encoding="utf-8").splitlines() if line.startswith(("port", "instrument"))
]


def shipped_instrument() -> Instrument:
    """The shipped script's instrument (parsing registers Follow: within a test, which conftest undoes)."""
    instrument = ScriptSetup.of(parse_script("\n".join(SETUP_LINES))).instrument
    assert instrument is not None
    return instrument


def point_at(c_pose: np.ndarray, angle: float, azimuth: float, distance: float) -> np.ndarray:
    """A point in {b} seen ``angle`` off the optical axis of c_pose, at ``distance`` from the lens."""
    d_c = np.array([math.sin(angle) * math.cos(azimuth), math.sin(angle) * math.sin(azimuth), math.cos(angle)])
    return c_pose[:3, 3] + c_pose[:3, :3] @ (distance * d_c)


def test_the_image_radius_is_one_at_the_edge_of_the_view_cone_and_a_third_at_the_central_third(robot, geometry):
    c = robot.kinematics(geometry.q_home).poses["c"]
    edge = tip_in_image(c, point_at(c, AOV / 2, 0.7, 0.05), AOV)
    assert edge.angle == pytest.approx(math.radians(35)) and edge.radius == pytest.approx(1.0)
    third = math.atan(math.tan(AOV / 2) / 3)  # a third of the image's radius on the image plane
    inner = tip_in_image(c, point_at(c, third, -2.0, 0.08), AOV)
    assert inner.radius == pytest.approx(CENTRAL_THIRD) and inner.depth == pytest.approx(0.08 * math.cos(third))
    assert tip_in_image(c, point_at(c, third * 1.01, 1.0, 0.08), AOV).in_central_third() is False
    assert tip_in_image(c, point_at(c, AOV / 2 * 1.01, 1.0, 0.08), AOV).in_view() is False
    behind = tip_in_image(c, point_at(c, math.radians(120), 0.0, 0.05), AOV)
    assert behind.radius == math.inf and not behind.in_view()


def test_the_law_rests_in_its_dead_zone_and_steers_towards_the_tip_beyond_it(robot, geometry):
    c = robot.kinematics(geometry.q_home).poses["c"]
    dt, speed = 1 / RATE, FOLLOW.max_speed
    law = FollowLaw()
    rest = tip_in_image(c, point_at(c, math.atan(0.2 * math.tan(AOV / 2)), 1.0, 0.07), AOV)  # ρ = 0.2
    assert not np.any(law.step(rest, dt, speed)) and not law.moving
    # Beyond the dead zone: to the image's right and down ({c} +x, +y), i.e. {g} +x, −y.
    far = tip_in_image(c, point_at(c, math.atan(0.3 * math.tan(AOV / 2)), math.radians(30), 0.07), AOV)
    steps = np.array([law.step(far, dt, speed) for _ in range(round(1.0 * RATE))])
    assert law.moving and np.all(steps[:, 3:] == 0) and np.all(steps[:, 2] == 0)  # in depth: no zoom
    first = steps[0, :3]
    assert np.linalg.norm(first) <= speed / FollowParams().ramp_time * dt * dt * (1 + 1e-12)  # the ramp
    assert np.max(np.linalg.norm(steps[:, :3], axis=1)) <= speed * dt * (1 + 1e-12)  # the speed limit
    direction = steps[-1, :2] / np.linalg.norm(steps[-1, :2])
    np.testing.assert_allclose(direction, [math.cos(math.radians(30)), -math.sin(math.radians(30))], atol=1e-12)
    # Back inside the stop radius, it ramps down to rest.
    centred = tip_in_image(c, point_at(c, 0.01, 0.0, 0.07), AOV)
    for _ in range(round(0.5 * RATE)):
        law.step(centred, dt, speed)
    assert not law.moving


@pytest.mark.parametrize(("depth", "sign"), [(0.12, -1.0), (0.03, 1.0)])
def test_a_tip_out_of_the_depth_bounds_is_zoomed_to(robot, geometry, depth, sign):
    """Too far: the camera moves forward, the gaze frame along its −z (Appendix I); too near: back."""
    c = robot.kinematics(geometry.q_home).poses["c"]
    law = FollowLaw()
    view = tip_in_image(c, point_at(c, 0.0, 0.0, depth), AOV)
    step = [law.step(view, 1 / RATE, FOLLOW.max_speed) for _ in range(50)][-1]
    assert np.all(step[:2] == 0) and np.sign(step[2]) == sign


def test_the_commanded_displacement_brings_the_tip_towards_the_image_centre(robot, geometry, rng):
    """Finite differences on the real kinematics: displace {g} (and {c} rigidly with it) by the law's
    step, as the task asks; the tip's image radius falls at the rate the first order predicts."""
    c = robot.kinematics(geometry.q_home).poses["c"]
    c_T_g = geometry.c_T_g
    for _ in range(10):
        angle = math.atan(rng.uniform(0.3, 0.9) * math.tan(AOV / 2))  # beyond the dead zone
        tip = point_at(c, angle, rng.uniform(-np.pi, np.pi), rng.uniform(0.05, 0.09))
        view = tip_in_image(c, tip, AOV)
        law = FollowLaw(velocity=np.zeros(3))
        step = np.zeros(6)
        for _ in range(100):  # past the ramp
            step = law.step(view, 1 / RATE, FOLLOW.max_speed)
        g_after = c @ c_T_g @ make_pose(np.eye(3), step[:3])
        after = tip_in_image(g_after @ np.linalg.inv(c_T_g), tip, AOV)
        assert after.radius < view.radius
        # Laterally the camera moves across the line to the tip: the angle falls by ‖step‖·cos/distance.
        distance = float(np.linalg.norm(view.p_c))
        lateral = np.linalg.norm(step[:2])
        assert view.angle - after.angle == pytest.approx(lateral * math.cos(view.angle) / distance, rel=0.02)


def test_follow_is_registered_on_demand_and_the_four_modes_are_untouched():
    assert by_script_name("follow") is None and list(Mode) == list(BUILT_IN)
    with pytest.raises(ScriptError, match="mode takes one of pan, zoom, rotate, pivot"):
        parse_script("mode follow\n")
    with pytest.raises(ScriptError, match="an instrument line sets it up first"):
        parse_script("tool 10 0 0 1\n")
    steps = parse_script("instrument 120 485 -842 15 415 -962\nmode follow\ntool 10 0 0 1\n")
    mode = follow_mode()
    assert follow_mode() is mode and mode.spec is FOLLOW and [s.verb for s in steps] == ["instrument", "mode", "tool"]
    assert list(Mode) == [*BUILT_IN, mode]


def test_an_instrument_is_plain_data_and_refuses_nonsense():
    instrument = shipped_instrument()
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    assert teleop.submit(cmd.MoveInstrument((0, 0, 0), (0, 0, 0.001))) is not None  # no axis
    assert teleop.submit(cmd.MoveInstrument((0, 0, math.nan), (0, 0, 1))) is not None
    assert teleop.submit(cmd.MoveInstrument((0, 0, 0), (0, 0, 50))) is not None  # far away
    assert teleop.instrument is None
    assert teleop.submit(cmd.MoveInstrument(instrument.port, instrument.tip)) is None
    assert teleop.instrument == instrument
    np.testing.assert_allclose(np.linalg.norm(instrument.direction), 1.0)
    settings = json.loads(json.dumps(teleop.settings()))
    other = Teleoperator(Simulation(dt=1 / RATE))
    other.apply_settings(settings)
    assert other.instrument == instrument


class CycleChecks:
    """Every cycle: Eq. 6 on the QP's step, the true port on the axis, joints within limits, the
    horizon level while following; collects the tip's image radius and depth."""

    def __init__(self) -> None:
        self.monitor = InvariantMonitor()
        self.radius: list[float] = []
        self.depth: list[float] = []
        self.horizon: list[float] = []
        self.following = 0

    def __call__(self, report: TeleopReport) -> None:
        self.monitor(report)
        cycle = report.cycle_report
        assert cycle.qp.ok, cycle.qp.detail
        J_f = cycle.kinematics.fulcrum_jacobian(cycle.context.lambda_hat)
        assert np.linalg.norm(J_f[:2] @ cycle.qp.dq) <= FULCRUM_EPSILON * (1 + 1e-9)  # Eq. (6)
        assert cycle.plant.port_distance <= 1e-9
        g = cycle.context.geometry
        assert np.all(cycle.q >= g.q_min) and np.all(cycle.q <= g.q_max)
        assert np.all(np.abs(cycle.q - cycle.kinematics.q) <= g.v_max / RATE * (1 + 1e-9))
        if report.instrument_view is not None:
            self.radius.append(report.instrument_view.radius)
            self.depth.append(report.instrument_view.depth)
        if report.motion == "follow":
            self.following += 1
            self.horizon.append(horizon_angle(cycle.kinematics_after.poses["c"]))


def run_script(text_or_path: str | Path, checks: CycleChecks) -> Teleoperator:
    steps = load_script(text_or_path) if isinstance(text_or_path, Path) else parse_script(text_or_path)
    teleop = Teleoperator(scripted_simulation(steps, Geometry(), 1 / RATE, "daqp"))
    runner = ScriptRunner(steps, RATE)
    run_offline(teleop, runner, round(120 * RATE), checks)
    assert runner.finished
    return teleop


@pytest.mark.slow
def test_the_shipped_follow_script_keeps_the_tip_in_view_every_cycle():
    checks = CycleChecks()
    teleop = run_script(SCRIPT, checks)
    monitor = checks.monitor
    assert monitor.broken == [] and monitor.qp_failures == 0
    assert checks.following > 0.5 * monitor.steps  # it is the law that moved the camera
    assert monitor.instrument_in_view_fraction() >= 0.99  # the target (AutoCam: 99.84 %)
    assert monitor.instrument_in_view_fraction() == np.mean(np.array(checks.radius) <= 1.0)
    assert monitor.instrument_in_central_third_fraction() >= 0.95
    assert 0.05 < monitor.camera_path_m < 1.0
    assert np.max(np.abs(checks.horizon)) < math.radians(0.1)  # the horizon kept level
    # At the end, at rest: the tip in the dead zone and its distance within the bounds.
    params = FollowParams()
    assert checks.radius[-1] <= params.start_radius and teleop.motion == "idle"
    assert params.depth_min <= checks.depth[-1] <= params.depth_max


@pytest.mark.slow
def test_a_randomized_instrument_path_keeps_every_invariant(rng):
    """Waypoints drawn over the organs below the scope, at up to 35 mm/s; the same checks every cycle."""
    lines = [*SETUP_LINES, "mode follow", "speed 100"]
    tip = np.array(shipped_instrument().tip)
    centre = tip.copy()
    for _ in range(8):
        target = centre + rng.uniform([-0.05, -0.05, -0.01], [0.05, 0.05, 0.03])
        move = target - tip
        seconds = max(0.3, float(np.linalg.norm(move)) / rng.uniform(0.015, 0.035))
        lines.append(f"tool {move[0] * 1e3:.3f} {move[1] * 1e3:.3f} {move[2] * 1e3:.3f} {seconds:.2f}")
        lines.append(f"wait {rng.uniform(0, 0.6):.2f}")
        tip = tip + np.round(move * 1e3, 3) * 1e-3
    checks = CycleChecks()
    run_script("\n".join(lines) + "\nwait 1.5\n", checks)
    assert checks.monitor.broken == []
    assert checks.monitor.instrument_in_view_fraction() >= 0.99
    assert checks.following > 0


def test_the_headless_summary_prints_the_two_new_keys(tmp_path: Path, capsys):
    from app import cli

    out = tmp_path / "summary.json"
    script = tmp_path / "short-follow.script"
    script.write_text("\n".join([*SETUP_LINES, "mode follow", "speed 100", "tool 40 0 0 1.0", "wait 1.0\n"]))
    assert cli.main(["--headless", "--script", str(script), "--summary", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    summary = json.loads(out.read_text())
    assert printed == summary
    assert 0.99 <= summary["instrument_in_view_fraction"] <= 1.0
    assert 0.0 < summary["instrument_in_central_third_fraction"] <= 1.0
    assert summary["camera_path_m"] > 0.005 and summary["invariants_broken"] == []


def test_a_run_without_an_instrument_has_no_fraction_and_a_still_camera(tmp_path: Path, capsys):
    from app import cli

    out = tmp_path / "summary.json"
    assert cli.main(["--headless", "--duration", "0.3", "--summary", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["instrument_in_view_fraction"] is None and summary["camera_path_m"] == 0.0


def test_an_instrument_axis_through_its_port_and_the_horizon_angle():
    inst = Instrument((0.0, 0.0, 0.0), (0.0, 0.0, -0.2))
    np.testing.assert_array_equal(inst.direction, [0.0, 0.0, -1.0])
    # A camera looking 30° off the vertical, upright; rolled about its optical axis by ψ, φ = ±ψ.
    level = rot("x", np.pi + math.radians(30))
    assert horizon_angle(level) == pytest.approx(0.0, abs=1e-15)
    for psi in (0.3, -1.0, 2.5):
        assert abs(horizon_angle(level @ rot("z", psi))) == pytest.approx(abs(psi))


def test_the_demo_draws_the_instrument_and_offers_the_follow_mode() -> None:
    """The server with the follow script (its control loop on a thread): the mode list comes from the
    registry, and the scene's shaft ends at the tip the loop reports, pointing back through its port."""
    from app.loop.recipe import LoopRecipe
    from app.panel.labels import MODE_LABELS
    from app.server import DemoConfig, DemoServer, serve_loop
    from bench.wsclient import browser_in_background

    config = DemoConfig(port=0, control_process=False, record_dir=None)
    demo = DemoServer(config, loop=serve_loop(LoopRecipe(rate_hz=RATE, script=str(SCRIPT)), config))
    assert MODE_LABELS[by_script_name("follow")] == FOLLOW.name and len(MODE_LABELS) == 5
    demo.start()
    try:
        with browser_in_background(f"ws://127.0.0.1:{demo.port}"):  # (the arm is drawn per browser)
            deadline = time.monotonic() + SETTLE_S
            while time.monotonic() < deadline:
                report = demo.loop.latest
                controls = next(iter(demo.clients.values()), None)  # (its panel shows before it is listed)
                view = controls.arm.instrument_view if controls is not None else None
                drawn = view is not None and view._sent is not None and view.frame.visible
                if report is not None and report.motion == "follow" and drawn:
                    break
                time.sleep(0.05)
            else:
                raise AssertionError("the instrument was never drawn while following")
            assert view is not None
            for _ in range(100):  # the publisher thread moves it: read one update's values, unchanged around them
                instrument = view._sent
                position, wxyz = np.array(view.frame.position), np.array(view.frame.wxyz)
                if view._sent is instrument:
                    break
                time.sleep(0.01)
            assert instrument is not None and instrument.port == shipped_instrument().port
            np.testing.assert_allclose(position, instrument.tip)
            R = rotation_from_quat_wxyz(wxyz)
            np.testing.assert_allclose(R[:, 2], -instrument.direction, atol=1e-9)  # back along the shaft
    finally:
        demo.stop()


@pytest.mark.slow
def test_the_follow_experiment_prints_both_runs_and_plots(tmp_path: Path, capsys):
    from hisar.experiments import follow as experiment

    png = tmp_path / "follow.png"
    assert experiment.main(["--out", str(tmp_path), "--plot", str(png)]) == 0
    lines = capsys.readouterr().out.splitlines()
    follow, still = (json.loads(line) for line in lines[:2])
    assert follow["run"] == "follow" and still["run"] == "still camera"
    # The same instrument path: followed, it stays in view; with a still camera it leaves the image.
    assert follow["instrument_in_view_fraction"] >= 0.99 > still["instrument_in_view_fraction"]
    assert still["camera_path_m"] == 0.0 < follow["camera_path_m"]
    assert follow["invariants_broken"] == [] and "AutoCam reports 99.84 %" in lines[2]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = np.loadtxt(tmp_path / "follow-follow.csv", delimiter=",", skiprows=1)
    assert rows.shape[1] == 6
    np.testing.assert_allclose(rows[:, 3], np.hypot(rows[:, 1], rows[:, 2]), rtol=1e-6)  # ρ from (x, y)


def test_a_follow_session_replays_bit_for_bit_in_a_registry_without_follow(tmp_path: Path):
    """Recorded mid-run (Follow on, the instrument placed before the header), replayed after the mode
    was unregistered, as in a fresh process: the header and the commands bring it back."""
    from app.loop.control_loop import ControlLoop
    from hisar.modes import unregister
    from hisar.replay import replay_headless
    from hisar.session import read_session

    steps = parse_script("\n".join([*SETUP_LINES, "mode follow", "speed 100", "tool 40 -20 0 1.0", "wait 0.5"]))
    loop = ControlLoop(Teleoperator(scripted_simulation(steps, Geometry(), 1 / RATE, "daqp")), RATE)
    loop.source = ScriptRunner(steps, RATE)
    loop.run_cycles(200)  # following already when the recording starts
    assert loop.teleop.motion == "follow"
    path = tmp_path / "follow.jsonl"
    loop.record(path)
    loop.run_cycles(1000)
    loop.stop()
    unregister(FOLLOW.name)
    session = read_session(path)
    result = replay_headless(session)
    assert result.identical and result.checkpoints_compared >= 2, result.mismatches
    assert any(isinstance(c, cmd.MoveInstrument) for _, c in session.commands)


def test_the_driver_drags_the_instrument_tip_over_the_websocket_and_the_camera_follows(tmp_path: Path) -> None:
    """viser's transform-controls messages on the tip's gizmo, from a raw client (bench.wsclient)."""
    import asyncio
    import concurrent.futures

    from app.input.instrument_gizmo import GIZMO_NAME
    from app.loop.recipe import LoopRecipe
    from app.server import DemoConfig, DemoServer, serve_loop
    from bench.wsclient import RawClient

    script = tmp_path / "still.script"
    script.write_text("\n".join([*SETUP_LINES, "mode follow", "speed 100", "wait 60\n"]), encoding="utf-8")
    config = DemoConfig(port=0, control_process=False, record_dir=None)
    demo = DemoServer(config, loop=serve_loop(LoopRecipe(rate_hz=RATE, script=str(script)), config))
    demo.start()
    start_tip = np.array(shipped_instrument().tip)
    offset = np.array([0.03, -0.02, 0.0])
    try:

        async def drag() -> None:
            client = RawClient(f"ws://127.0.0.1:{demo.port}", "driver")
            await client.connect()
            receiver = asyncio.create_task(client.receive())
            deadline = time.monotonic() + SETTLE_S
            while GIZMO_NAME not in client.owners or demo.loop.latest is None or demo.loop.latest.instrument is None:
                assert time.monotonic() < deadline, "no instrument gizmo"
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)  # the publisher has shown it to the driver
            owner = client.owners[GIZMO_NAME]
            await client.send({"type": "TransformControlsDragStartMessage", "name": GIZMO_NAME, "owner": owner})
            for k in range(1, 31):  # 1 s of mouse moves at 30 Hz
                tip = start_tip + offset * k / 30
                message = {"type": "TransformControlsUpdateMessage", "name": GIZMO_NAME, "owner": owner}
                await client.send({**message, "wxyz": (1.0, 0.0, 0.0, 0.0), "position": tuple(tip.tolist())})
                await asyncio.sleep(1 / 30)
            await client.send({"type": "TransformControlsDragEndMessage", "name": GIZMO_NAME, "owner": owner})
            deadline = time.monotonic() + SETTLE_S  # the camera catches up (at the loop's rate, on a busy machine)
            while demo.loop.latest.motion != "idle" or time.monotonic() < deadline - SETTLE_S + 1:
                assert time.monotonic() < deadline, "Follow never came to rest after the drag"
                await asyncio.sleep(0.05)
            receiver.cancel()
            await client.close()

        camera_before = demo.loop.latest.cycle_report.kinematics_after.poses["c"][:3, 3].copy()
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            pool.submit(asyncio.run, drag()).result()
        report = demo.loop.latest
        np.testing.assert_allclose(report.instrument.tip, start_tip + offset, atol=1e-9)
        assert report.instrument.port == shipped_instrument().port  # the shaft turned about its port
        camera_after = report.cycle_report.kinematics_after.poses["c"][:3, 3]
        assert np.linalg.norm(camera_after - camera_before) > 0.005  # Follow moved the scope after the tip
        assert report.instrument_view.radius <= FollowParams().start_radius  # and the tip is back in the dead zone
        assert demo.loop.monitor.broken == []
    finally:
        demo.stop()


def test_stop_halts_following_within_a_cycle_and_resume_goes_on():
    steps = parse_script("\n".join(SETUP_LINES))
    teleop = Teleoperator(scripted_simulation(steps, Geometry(), 1 / RATE, "daqp"))
    for command in ScriptRunner(steps, RATE).commands(0, teleop):
        teleop.submit(command)
    teleop.submit(cmd.SetMode(follow_mode()))
    assert teleop.instrument is not None
    moved = cmd.MoveInstrument(teleop.instrument.port, tuple(np.add(teleop.instrument.tip, (0.04, 0, 0)).tolist()))
    assert teleop.submit(moved) is None  # out of the dead zone: it follows
    for _ in range(100):
        report = teleop.cycle()
    assert report.motion == "follow" and np.any(report.cycle_report.qp.dq)
    teleop.submit(cmd.Stop("test"))
    report = teleop.cycle()
    assert report.motion == "stopped" and not np.any(report.cycle_report.qp.dq)  # Δq = 0 exactly
    teleop.submit(cmd.Resume())
    for _ in range(50):
        report = teleop.cycle()
    assert report.motion == "follow" and np.any(report.cycle_report.qp.dq)
