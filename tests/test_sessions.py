"""Recorded sessions, replay, scripts and exports."""

from __future__ import annotations

import csv
import functools
import http.server
import json
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from app import cli
from app.loop.control_loop import ControlLoop
from hisar import commands as cmd
from hisar.assets import assets_dir
from hisar.replay import replay_headless
from hisar.script import ScriptError, ScriptRunner, load_script, parse_script
from hisar.session import SessionFormatError, read_session
from hisar.simulation import Simulation
from hisar.tasks import Mode
from hisar.teleop import Teleoperator
from tests.waiting import FIRST_CONTENT_S, SETTLE_S, until

FIRST_CONTENT_MS = int(FIRST_CONTENT_S * 1000)

RATE = 500.0
SCRIPTS = sorted((assets_dir() / "scripts").glob("*.script"))


def record_script(path: Path, script: str, cycles: int, warmup: int = 0) -> ControlLoop:
    """Run a script on a loop (without its thread) and record it, starting after ``warmup`` cycles."""
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    if warmup:  # some motion before the recording starts: its state must be captured in the header
        for _ in range(warmup // 50):
            loop.submit(cmd.Jog((1, 1)))
            loop.run_cycles(50)
    loop.source = ScriptRunner(parse_script(script), RATE)
    loop.record(path)
    loop.run_cycles(cycles)
    loop.stop()
    return loop


SCRIPT = """
mode pan
jog right 0.8
gizmo 0 8 0 0 0 0 0.5
mode pivot
jog up 0.6
mode zoom
jog in 0.5
"""


def test_a_replay_reproduces_the_recorded_states_bit_for_bit(tmp_path: Path) -> None:
    path = tmp_path / "session.jsonl"
    record_script(path, SCRIPT, 2500)
    session = read_session(path)
    assert session.end_cycle == 2499 and len(session.checkpoints) == 5 and len(session.commands) > 20
    result = replay_headless(session)
    assert result.identical, result.mismatches
    assert result.checkpoints_compared == 5


def test_a_recording_started_mid_session_replays_exactly(tmp_path: Path) -> None:
    path = tmp_path / "late.jsonl"
    record_script(path, SCRIPT, 2000, warmup=400)
    result = replay_headless(read_session(path))
    assert result.identical, result.mismatches


def test_a_different_command_changes_the_replay(tmp_path: Path) -> None:
    """The comparison can fail: tamper with one command and the states differ."""
    path = tmp_path / "session.jsonl"
    record_script(path, SCRIPT, 1500)
    lines = path.read_text().splitlines()
    index = next(i for i, line in enumerate(lines) if '"Jog"' in line and '"hold"' in line)
    lines[index] = lines[index].replace("[1, 0]", "[0, 1]")
    path.write_text("\n".join(lines) + "\n")
    result = replay_headless(read_session(path))
    assert not result.identical and result.mismatches


def test_a_version_1_file_replays_as_it_did(tmp_path: Path) -> None:
    """Version 2 only added a command (HoldLost): a file that says version 1 reads and replays the same."""
    path = tmp_path / "v1.jsonl"
    record_script(path, SCRIPT, 1500)
    lines = path.read_text().splitlines()
    assert '"version": 2' in lines[0]
    lines[0] = lines[0].replace('"version": 2', '"version": 1')
    path.write_text("\n".join(lines) + "\n")
    assert replay_headless(read_session(path)).identical


def test_a_truncated_file_is_still_readable(tmp_path: Path) -> None:
    path = tmp_path / "crash.jsonl"
    record_script(path, SCRIPT, 1500)
    text = path.read_text()
    path.write_text(text[: text.rindex("checkpoint") + 20])  # cut mid-line, as a crash would
    session = read_session(path)
    assert session.end_cycle is None and session.checkpoints
    assert replay_headless(session).identical


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda lines: lines.__setitem__(3, "{not json"), ":4: not valid JSON"),
        (lambda lines: lines.__setitem__(0, lines[0].replace('"version": 2', '"version": 7')), ":1: session format"),
        (
            lambda lines: lines.__setitem__(2, '{"type": "command", "cycle": 3, "command": {"kind": "Fly"}}'),
            ":3: unknown",
        ),
        (lambda lines: lines.__setitem__(0, '{"type": "command"}'), ":1: the first line must be the header"),
    ],
    ids=["corrupt-line", "other-version", "unknown-command", "no-header"],
)
def test_a_damaged_file_gets_a_message_naming_the_line(tmp_path: Path, damage, message: str, capsys) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "damaged.jsonl"
    record_script(path, SCRIPT, 1000)
    lines = path.read_text().splitlines()
    damage(lines)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(SessionFormatError, match=message.replace("(", r"\(")):
        read_session(path)
    assert cli.main(["--headless", "--replay", str(path)]) == 2  # a message, not a traceback
    err = capsys.readouterr().err
    assert str(path) in err and "Traceback" not in err


def test_script_errors_name_the_line() -> None:
    with pytest.raises(ScriptError, match=r"<script>:3: in translate-gaze, jog takes a direction"):
        parse_script("mode pan\n\njog sideways 1\n")
    with pytest.raises(ScriptError, match=r":1: unknown step 'fly'"):
        parse_script("fly 3")
    with pytest.raises(ScriptError, match=r":2: speed is a percentage"):
        parse_script("# comment\nspeed 300")


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_every_shipped_script_passes_as_a_headless_smoke_run(script: Path, tmp_path: Path) -> None:
    summary_path = tmp_path / "summary.json"
    code = cli.main(["--headless", "--script", str(script), "--summary", str(summary_path)])
    summary = json.loads(summary_path.read_text())
    assert code == 0, summary["invariants_broken"]
    for key in (
        "steps",
        "rate_hz",
        "overruns",
        "cycle_us_median",
        "cycle_us_p99",
        "qp_failures",
        "max_port_distance_m",
        "max_fulcrum_xy_step_m",
        "max_joint_limit_excess_rad",
        "final_lambda_error_m",
    ):
        assert key in summary
    assert summary["steps"] > 500 and summary["qp_failures"] == 0
    assert summary["max_port_distance_m"] <= 1e-9 and summary["max_joint_limit_excess_rad"] == 0
    tissue = summary["min_tissue_distance_m"]  # (issue 22; None for a run without a tissue clearance)
    assert tissue is None or tissue >= 0.010
    if script.stem == "clearance":  # its zoom reaches the clearance
        assert tissue == pytest.approx(0.0105, abs=2e-4)


def test_every_shipped_script_parses() -> None:
    assert len(SCRIPTS) >= 4
    for script in SCRIPTS:
        assert load_script(script)


def test_a_script_exports_to_csv_and_a_plot(tmp_path: Path) -> None:
    script = tmp_path / "short.script"
    script.write_text("mode pan\njog right 0.5\nmode zoom\njog in 0.3\n")
    out, png = tmp_path / "run.csv", tmp_path / "run.png"
    assert cli.main(["--script", str(script), "--export-csv", str(out), "--plot", str(png)]) == 0
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) > 40 and rows[0].keys() >= {"t", "q1", "gaze_x", "desired_x", "lambda_hat", "qp_status"}
    x = np.array([float(r["gaze_x"]) for r in rows])
    assert np.ptp(x) > 0.003  # the pan moved the gaze
    assert {r["qp_status"] for r in rows} == {"ok"}
    assert png.stat().st_size > 10_000


def test_modes_in_a_script_reach_the_teleoperator() -> None:
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    runner = ScriptRunner(parse_script("mode rotate\njog left 0.2\nmode pivot"), RATE)
    seen = set()
    for cycle in range(400):
        for command in runner.commands(cycle, teleop):
            teleop.submit(command)
        teleop.cycle()
        seen.add(teleop.mode)
    assert runner.finished and seen >= {Mode.ROTATE_VIEW, Mode.PIVOT_GAZE}


@pytest.mark.browser
def test_a_viser_export_plays_back_from_a_static_server(tmp_path: Path, request) -> None:  # type: ignore[no-untyped-def]
    """No Python behind the page: viser's own client plays the file from a plain HTTP server."""
    import viser

    browser = request.getfixturevalue("browser")
    out = tmp_path / "recording.viser"
    script = assets_dir() / "scripts" / "pan-square.script"
    assert cli.main(["--script", str(script), "--export-viser", str(out)]) == 0
    size = out.stat().st_size
    assert 10_000 < size < 20_000_000
    shutil.copy(Path(viser.__file__).parent / "client" / "build" / "index.html", tmp_path / "index.html")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    context = browser.new_context(viewport={"width": 1000, "height": 700})
    try:
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{httpd.server_address[1]}/index.html?playbackPath=recording.viser")
        page.wait_for_selector("canvas", timeout=FIRST_CONTENT_MS)
        from PIL import Image

        shot = tmp_path / "playback.png"
        deadline = time.monotonic() + FIRST_CONTENT_S
        while True:  # the client fetches and decodes the file, then starts playing
            time.sleep(2.0)
            # A page that plays draws without a pause; in software beside a busy core one screenshot
            # took over 30 s (a CI run's red, playwright's default limit).
            page.screenshot(path=str(shot), timeout=FIRST_CONTENT_MS)
            image = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
            if image.std() > 20 and len(np.unique(image.reshape(-1, 3) // 16, axis=0)) > 50:
                break
            assert time.monotonic() < deadline, "the .viser playback never showed the scene"
    finally:
        context.close()  # (a page left playing starves the next test's in the shared browser)
        httpd.shutdown()


@pytest.mark.browser
def test_a_replay_in_the_browser_has_a_timeline(tmp_path: Path, request) -> None:  # type: ignore[no-untyped-def]
    import argparse

    from app.runs import recipe_for
    from app.server import DemoConfig, DemoServer, serve_loop
    from tests.test_browser import PAGE_QUERY

    browser = request.getfixturevalue("browser")
    path = tmp_path / "session.jsonl"
    # 45 s: still playing after a click that took 18 s in software rendering on a loaded 2-core VM (measured)
    record_script(path, SCRIPT + "wait 40\n", 22500)
    args = argparse.Namespace(replay=str(path), script=None, record=None, headless=False, duration=None)
    config = DemoConfig(port=0, watchdog_stop_s=1.0)  # (a page test: see test_browser.PAGE_TEST_WATCHDOG_S)
    demo = DemoServer(config, loop=serve_loop(recipe_for(args, config), config), replay=True)  # as hisar-demo --replay
    demo.start()
    context = browser.new_context(viewport={"width": 1400, "height": 850})
    try:
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{demo.port}/{PAGE_QUERY}")
        # A page's first content may take tens of seconds in software rendering (see test_browser.py).
        page.wait_for_selector("svg.tabler-icon-cloud-check", timeout=FIRST_CONTENT_MS)
        page.get_by_text("Replay paused").first.wait_for(timeout=60_000)  # it waits for the viewer
        assert demo.loop.latest.cycle == 0  # the first cycle, shown
        # The first browser controls the replay's timeline; the robot's controls stay disabled.
        assert page.get_by_text("You control the replay").count() >= 1
        assert page.get_by_role("button", name="→ Right").first.is_disabled()
        page.get_by_role("button", name="Play", exact=True).click()
        page.get_by_text("Replay playing").first.wait_for(timeout=SETTLE_S * 1000)
        page.get_by_role("button", name="Pause", exact=True).click()
        page.get_by_text("Replay paused").first.wait_for(timeout=SETTLE_S * 1000)

        # The page shows the pause at once; the loop (its own process) and its reports follow.
        def still() -> bool:  # no new cycle for 0.3 s
            cycle = demo.loop.latest.cycle
            time.sleep(0.3)
            return demo.loop.latest.cycle == cycle

        until(still, "the replay ran on after Pause")
        paused_at = demo.loop.latest.cycle
        time.sleep(0.5)
        assert demo.loop.paused and demo.loop.latest.cycle == paused_at
        page.get_by_role("button", name="Play", exact=True).click()
        demo.loop.speed = 4.0
        page.get_by_text("Replay finished").first.wait_for(timeout=60_000)
        assert demo.loop.source_finished
    finally:
        context.close()
        demo.stop()


def test_recording_to_an_unwritable_place_is_refused_and_the_loop_goes_on(tmp_path: Path) -> None:
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    loop.record(tmp_path / "no-such-dir" / "session.jsonl")
    loop.submit(cmd.Jog((1, 0)))
    loop.run_cycles(50)
    assert loop.recording is None and loop.cycles == 50
    reasons = []
    while not loop.refusals.empty():
        reasons.append(loop.refusals.get_nowait()[1])
    assert any("cannot record" in r for r in reasons)
    assert np.any(loop.teleop.sim.plant.q != loop.teleop.home_q)  # still driving


def test_a_control_process_replays_at_the_recording_s_rate(tmp_path: Path) -> None:
    from app.loop.control_process import ControlProcess
    from app.loop.recipe import LoopRecipe

    path = tmp_path / "slow.jsonl"
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / 250.0)), 250.0)
    loop.source = ScriptRunner(parse_script(SCRIPT), 250.0)
    loop.record(path)
    loop.run_cycles(300)
    loop.stop()
    replay = ControlProcess(LoopRecipe(rate_hz=RATE, replay=str(path)))  # the server's default rate
    replay.prepare_replay()
    replay.start()
    try:
        assert replay.rate_hz == 250.0 and replay.period == 1 / 250.0
        assert replay.replay_length == read_session(path).last_cycle
    finally:
        replay.stop()
