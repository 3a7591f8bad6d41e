"""No-go regions (issue 22): a sphere or a box the scope must not enter, by any motion, recorded in sessions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hisar import commands as cmd
from hisar.follow import follow_mode
from hisar.modes import Mode
from hisar.nogo import MAX_REGIONS
from hisar.proximity import SphereObstacle
from hisar.session import command_from_json, command_to_json
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator
from tests.clearance_check import true_scope

DT = 0.002
SCOPE_RADIUS = 0.005  # m: the scope's axis keeps this from a region (Geometry.scope_radius)
RADIUS = 0.008


def teleop() -> Teleoperator:
    # Without the tissue clearance, so that only the region holds the motions.
    return Teleoperator(Simulation(dt=DT, tissue_clearance=None))


def lens(t: Teleoperator) -> np.ndarray:
    return t.sim.robot.forward(t.sim.plant.q)["c"][:3, 3]


def jog(mode: Mode, direction: tuple[float, ...]):  # type: ignore[no-untyped-def]
    def command(i: int) -> list[cmd.Command]:
        return ([cmd.SetMode(mode), cmd.SetSpeed(1.0)] if i == 0 else []) + (
            [cmd.Jog(direction)] if i % 50 == 0 else []
        )

    return command


def follow(i: int) -> list[cmd.Command]:
    """The second instrument's tip moves 40 mm across the image in 2 s; Follow keeps it in view."""
    port, tip = np.array([0.12, 0.60, -0.854]), np.array([0.015, 0.56, -0.962])
    at = tip + min(1.0, i * DT / 2.0) * np.array([0.0, -0.06, 0.02])
    placed = [cmd.MoveInstrument(tuple(port), tuple(at))]  # type: ignore[arg-type]
    return placed + ([cmd.SetMode(follow_mode()), cmd.SetSpeed(1.0)] if i == 0 else [])


MOTIONS = {
    "pan": jog(Mode.TRANSLATE_GAZE, (1.0, 0.0)),
    "zoom": jog(Mode.ZOOM_GAZE, (1.0,)),
    "pivot": jog(Mode.PIVOT_GAZE, (0.0, 1.0)),
    "follow": follow,
}


def run(t: Teleoperator, commands, cycles: int, region: SphereObstacle | None = None) -> list[float]:  # type: ignore[no-untyped-def]
    """The scope's axis's distance from ``region``'s surface at every cycle (m)."""
    distances = []
    for i in range(cycles):
        for command in commands(i):
            assert t.submit(command) is None
        t.cycle()
        if region is not None:
            distances.append(region.nearest(*true_scope(t.sim)).distance)
    return distances


@pytest.mark.parametrize("motion", list(MOTIONS))
def test_a_no_go_sphere_is_never_entered(motion: str) -> None:
    """A sphere on the lens's path (found by the same motion without it) stops the motion at its edge."""
    free = teleop()
    path = []
    for i in range(1000):
        run(free, lambda k, i=i: MOTIONS[motion](i), 1)
        path.append(lens(free))
    travelled = np.linalg.norm(path[-1] - path[0])
    assert travelled > 0.02, f"{motion} moved the lens only {travelled * 1e3:.1f} mm"
    centre = path[int(np.argmin([abs(np.linalg.norm(p - path[0]) - 0.6 * travelled) for p in path]))]
    t = teleop()
    assert t.submit(cmd.AddNoGo("sphere", tuple(centre), (RADIUS,))) is None
    region = SphereObstacle("no-go sphere 1", tuple(centre), RADIUS, SCOPE_RADIUS)
    reports = []
    for i in range(1600):  # (further than without it: the last millimetres are slow)
        for command in MOTIONS[motion](i):
            t.submit(command)
        reports.append(t.cycle())
        d = region.nearest(*true_scope(t.sim)).distance
        assert d >= SCOPE_RADIUS, f"cycle {i}: the scope's axis {d * 1e3:.2f} mm from the sphere"
    assert "holding: no-go sphere 1 reached (5 mm)" in [r.refusal for r in reports]  # it reached the edge
    if motion == "zoom":  # straight at it: it stops there and holds (a pivot may go round it, slowly)
        assert d == pytest.approx(SCOPE_RADIUS + 0.5e-3, abs=0.2e-3)
        assert reports[-1].blocked_by == ("holding: no-go sphere 1 reached (5 mm)",)


def test_cleared_the_motion_goes_through() -> None:
    t = teleop()
    centre = lens(t) + 0.035 * t.sim.robot.forward(t.sim.plant.q)["c"][:3, 2]  # 35 mm ahead
    assert t.submit(cmd.AddNoGo("sphere", tuple(centre), (RADIUS,))) is None
    region = SphereObstacle("", tuple(centre), RADIUS, SCOPE_RADIUS)
    held = run(t, MOTIONS["zoom"], 800, region)
    assert min(held) >= SCOPE_RADIUS
    assert t.submit(cmd.ClearNoGo()) is None and t.sim.keep_clear.regions == ()
    passed = run(t, lambda i: MOTIONS["zoom"](i + 1), 800, region)
    assert min(passed) < 0.002


def test_a_no_go_box_is_never_entered() -> None:
    t = teleop()
    c = t.sim.robot.forward(t.sim.plant.q)["c"]
    centre = c[:3, 3] + 0.04 * c[:3, 2]
    assert t.submit(cmd.AddNoGo("box", tuple(centre), (0.01, 0.01, 0.01))) is None
    for i in range(1500):
        for command in MOTIONS["zoom"](i):
            t.submit(command)
        t.cycle()
        _, tip = true_scope(t.sim)
        outside = np.asarray(tip) - np.clip(tip, centre - 0.01, centre + 0.01)  # the lens from the box
        assert np.linalg.norm(outside) >= SCOPE_RADIUS, f"cycle {i}"
    assert np.linalg.norm(outside) == pytest.approx(SCOPE_RADIUS + 0.5e-3, abs=0.2e-3)
    report = t.cycle()
    assert report.blocked_by == ("holding: no-go box 1 reached (5 mm)",)
    assert report.tissue.status == "holding: no-go box 1 reached (5 mm)" and report.tissue.distance is None


@pytest.mark.parametrize(
    "command,why",
    [
        (cmd.AddNoGo("cube", (0.0, 0.4, -0.95), (0.01,)), "a sphere or a box"),
        (cmd.AddNoGo("sphere", (math.nan, 0.4, -0.95), (0.01,)), "three finite numbers"),
        (cmd.AddNoGo("sphere", (0.0, 0.4, -0.95), (0.0005,)), "between 1 and 250 mm"),
        (cmd.AddNoGo("sphere", (0.0, 0.4, -0.95), (1.0,)), "between 1 and 250 mm"),
        (cmd.AddNoGo("box", (0.0, 0.4, -0.95), (0.01,)), "three half extents"),
        (cmd.AddNoGo("sphere", ("x", 0.4, -0.95), (0.01,)), "malformed"),  # type: ignore[arg-type]
        (cmd.ClearNoGo(3), "there is no no-go region 3"),
    ],
)
def test_bad_regions_are_refused_and_change_nothing(command: cmd.Command, why: str) -> None:
    t = teleop()
    refusal = t.submit(command)
    assert refusal is not None and why in refusal
    assert t.sim.keep_clear.regions == () and t.sim.keep_clear.clearance.obstacles == ()


def test_a_region_around_the_scope_or_too_many_are_refused() -> None:
    t = teleop()
    assert "move it away first" in t.submit(cmd.AddNoGo("sphere", tuple(lens(t)), (0.01,)))  # type: ignore[operator]
    for k in range(MAX_REGIONS):
        assert t.submit(cmd.AddNoGo("sphere", (0.3, 0.0, -1.0 + 0.03 * k), (0.01,))) is None
    assert "at most 8" in t.submit(cmd.AddNoGo("sphere", (-0.3, 0.0, -1.0), (0.01,)))  # type: ignore[operator]
    assert t.submit(cmd.ClearNoGo(2)) is None and len(t.sim.keep_clear.regions) == MAX_REGIONS - 1


def test_regions_are_plain_data_in_session_files_and_settings() -> None:
    command = cmd.AddNoGo("box", (0.01, 0.42, -0.97), (0.01, 0.02, 0.005))
    assert command_from_json(command_to_json(command)) == command
    assert command_from_json(command_to_json(cmd.ClearNoGo(1))) == cmd.ClearNoGo(1)
    t = teleop()
    t.submit(command)
    settings = t.settings()
    assert settings["clearance"] == {
        "anatomy": "default",
        "tissue_clearance": None,
        "no_go": [{"shape": "box", "centre": [0.01, 0.42, -0.97], "size": [0.01, 0.02, 0.005]}],
    }
    other = Teleoperator(Simulation(dt=DT))
    other.apply_settings(settings)
    assert other.sim.keep_clear.regions == t.sim.keep_clear.regions and other.sim.keep_clear.tissue_clearance is None
    before = dict(settings)
    del before["clearance"]  # a session recorded before issue 22: nothing kept clear, as it ran
    other.apply_settings(before)
    assert other.sim.keep_clear.clearance.obstacles == ()


def test_a_recorded_session_with_regions_near_tissue_replays_bit_for_bit(tmp_path: Path) -> None:
    from app.loop.control_loop import ControlLoop
    from hisar.replay import replay_headless
    from hisar.script import ScriptRunner, parse_script
    from hisar.session import read_session

    script = """
    mode zoom
    speed 100
    jog in 1.0
    nogo sphere 0 440 -975 12
    jog in 2.5
    mode pan
    jog right 0.8
    nogo clear
    jog left 0.5
    """
    loop = ControlLoop(Teleoperator(Simulation(dt=DT)), 1 / DT)
    for _ in range(4):  # some motion before the recording: the clearance's memory of it must not matter
        loop.submit(cmd.Jog((1, 1)))
        loop.run_cycles(50)
    loop.source = ScriptRunner(parse_script(script), 1 / DT)
    path = tmp_path / "session.jsonl"
    loop.record(path)
    loop.run_cycles(3500)
    loop.stop()
    session = read_session(path)
    kinds = [type(c).__name__ for _, c in session.commands]
    assert "AddNoGo" in kinds and "ClearNoGo" in kinds
    held = []
    result = replay_headless(session, on_cycle=lambda r: held.append(r.blocked_by))
    assert result.identical, result.mismatches
    assert any(b and b[0].startswith("holding:") for b in held)  # (it did hold at something)


def test_home_and_a_stored_view_stop_at_a_region_on_their_way_with_a_refusal() -> None:
    """Home from a panned-away pose, with a sphere where the lens passes on the way back (found by a
    trial without it): it stops at the sphere's edge and says so; a stored view likewise."""
    for goal in (cmd.Home(), cmd.GoToView(1)):
        trial = teleop()
        trial.submit(cmd.StoreView(1))
        run(trial, MOTIONS["pan"], 600)
        away = trial.sim.plant.q
        path = []
        trial.submit(goal)
        while trial.motion != "idle":
            trial.cycle()
            path.append(lens(trial))
        assert np.linalg.norm(path[-1] - path[0]) > 0.02
        centre = path[len(path) // 2]
        t = teleop()
        t.submit(cmd.StoreView(1))
        run(t, MOTIONS["pan"], 600)
        assert np.array_equal(t.sim.plant.q, away)  # (the same start as the trial's)
        assert t.submit(cmd.AddNoGo("sphere", tuple(centre), (RADIUS,))) is None
        region = SphereObstacle("", tuple(centre), RADIUS, SCOPE_RADIUS)
        assert t.submit(goal) is None
        said = []
        for _ in range(3000):
            report = t.cycle()
            assert region.nearest(*true_scope(t.sim)).distance >= SCOPE_RADIUS
            said += [report.refusal] if report.refusal else []
            if report.motion == "idle":
                break
        name = "home" if isinstance(goal, cmd.Home) else "view 1"
        assert said == [f"{name} stopped: no-go sphere 1 reached (5 mm)"]
