"""Study metrics (hisar.metrics, hisar-metrics): segments, paths, the target in view, jerk."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hisar import commands as cmd
from hisar.assets import assets_dir
from hisar.metrics import MetricsCollector, _jerk, session_metrics
from hisar.metrics_cli import main, run_metrics
from hisar.replay import run_offline
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator
from tests.test_sessions import record_script

SCRIPTS = assets_dir() / "scripts"


@pytest.fixture(scope="module")
def pan_square() -> dict:
    return run_metrics(SCRIPTS / "pan-square.script")


def test_a_script_s_segments_are_its_operator_actions(pan_square: dict) -> None:
    labels = [s["label"] for s in pan_square["segments"]]
    assert len(labels) == 5 and labels[-1] == "Home"
    # mode, speed and the first jog come in one go: one segment; then up, left, down
    assert labels[0].startswith("mode translate-gaze") and labels[0].endswith("jog (1.0, 0.0)")
    assert labels[1:4] == ["jog (0.0, 1.0)", "jog (-1.0, 0.0)", "jog (0.0, -1.0)"]
    whole = pan_square["whole"]
    assert whole["actions"] == 7 and whole["mode_switches"] == 0
    assert whole["commands"] == sum(s["commands"] for s in pan_square["segments"])
    assert whole["duration_s"] == pytest.approx(sum(s["duration_s"] for s in pan_square["segments"]))


def test_the_square_s_four_sides_are_equally_long_and_add_up(pan_square: dict) -> None:
    sides = [s["gaze_path_m"] for s in pan_square["segments"][:4]]
    assert min(sides) > 0.01 and max(sides) - min(sides) < 0.01 * max(sides)
    # path lengths add up: the whole is the segments' sum (within one cycle's step at each boundary)
    assert pan_square["whole"]["gaze_path_m"] == pytest.approx(
        sum(s["gaze_path_m"] for s in pan_square["segments"]), abs=1e-4
    )
    assert pan_square["whole"]["port_distance_max_m"] < 1e-9  # the ideal port: the axis through it


def test_jerk_of_a_cubic_is_its_third_derivative() -> None:
    t = np.arange(0, 1, 0.02)
    positions = np.stack([t**3, 0 * t, 2 * t**3], axis=1)  # jerk (6, 0, 12): |j| = 6√5
    assert _jerk(positions, 0.02) == pytest.approx(np.full(len(t) - 3, 6 * math.sqrt(5)))
    assert _jerk(positions[:, :1] * 0 + t[:, None], 0.02) == pytest.approx(0, abs=1e-6)  # constant speed


def test_a_clicked_point_is_the_target_and_is_centred(tmp_path: Path) -> None:
    teleop = Teleoperator(Simulation(dt=0.002))
    g = teleop.gaze_pose()
    point = g[:3, 3] + g[:3, :3] @ np.array([0.012, -0.008, 0.0])  # 14 mm off the centre, in the gaze plane
    collector = MetricsCollector(500.0, teleop.sim.geometry.angle_of_view, teleop.sim.plant.port, teleop.mode.value)

    class Click:
        finished = False

        def commands(self, cycle: int, teleop: Teleoperator) -> list[cmd.Command]:
            commands = [cmd.CentreOn(tuple(point.tolist()))] if cycle == 0 else []
            collector.commands(cycle, commands)
            return commands

    run_offline(teleop, Click(), 1500, collector)
    whole = session_metrics(collector)["whole"]
    first = math.degrees(collector.centring[0])
    assert first > 5  # it began off centre (14 mm at 70 mm: ~11°)
    assert whole["target_in_view_fraction"] == 1.0 and whole["actions"] == 1
    assert whole["centring_error_deg_final"] < 0.5 < whole["centring_error_deg_mean"] < first


def test_follow_s_target_is_the_instrument_and_stays_in_view() -> None:
    whole = run_metrics(SCRIPTS / "follow-instrument.script")["whole"]
    assert whole["target_s"] == pytest.approx(whole["duration_s"], abs=0.01)  # from "mode follow", cycle 1
    assert whole["target_in_view_fraction"] > 0.99 and whole["centring_error_deg_mean"] < 15
    assert whole["actions"] == 2  # "mode follow" and "speed 100": the camera moves by itself


def test_a_recorded_session_measures_as_the_run_that_recorded_it(tmp_path: Path) -> None:
    script = "mode zoom\nspeed 40\njog in 1.0\nmode pan\njog right 0.5\n"
    path = tmp_path / "session.jsonl"
    record_script(path, script, 1200)
    result = run_metrics(path)
    assert [s["label"].split(" + ")[0] for s in result["segments"]] == ["mode zoom-gaze", "mode translate-gaze"]
    assert result["whole"]["mode_switches"] == 2  # from pan (the start) to zoom, then back
    assert result["whole"]["duration_s"] == pytest.approx(1200 / 500)


def test_the_cli_writes_json_and_a_plot_and_refuses_a_bad_file(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out, png = tmp_path / "m.json", tmp_path / "m.png"
    assert main([str(SCRIPTS / "zoom-in-out.script"), "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    assert data["whole"]["mode_switches"] == 1 and len(data["segments"]) >= 3
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| whole run |" in capsys.readouterr().out
    bad = tmp_path / "bad.jsonl"
    bad.write_text("not json\n")
    assert main([str(bad)]) == 2
    assert "bad.jsonl" in capsys.readouterr().err
